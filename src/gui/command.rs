//! Every action of the window as a value. Panels, menus and keyboard shortcuts only queue
//! commands; the app applies the queue once per frame, after the UI is drawn, so that each
//! action (a click or its shortcut) goes one way and the UI code never edits the document,
//! the selection or the jobs directly.

use std::path::PathBuf;

use glam::DVec3;

use crate::refine::RefineMethod;

/// One action.
#[derive(Debug, Clone, PartialEq)]
pub enum Command {
    /// Open a sequence folder, replacing the open one.
    Open(PathBuf),
    /// Ask for a folder with the native dialog, then open it; where none can be shown,
    /// ask for a typed path.
    PickAndOpen,
    /// Ask for a typed path to a sequence folder.
    ShowOpenPrompt,
    /// Close the typed-path prompt.
    CloseOpenPrompt,
    /// Save a class typed in for this annotation to the user's classes folder.
    SaveClass(String),
    /// Hide the message of a failed open.
    DismissOpenError,
    /// Make a reconstruction for the sequence in this folder (it has none), then open it.
    Reconstruct(PathBuf),
    /// Stop the reconstruction in progress.
    CancelReconstruct,
    /// Close the window.
    Quit,
    /// Undo the last edit.
    Undo,
    /// Redo the last undone edit.
    Redo,
    /// Show a tab.
    ShowTab(Tab),
    /// Show a frame in the frame view.
    SetFrame(usize),
    /// Show the next frame.
    NextFrame,
    /// Show the previous frame.
    PreviousFrame,
    /// Move this many frames on (negative: back), stopping at the first and last.
    StepFrames(i64),
    /// Start or pause playback.
    TogglePlay,
    /// The refinement the frame view shows.
    SetFrameMethod(RefineMethod),
    /// Put the 3D view back to its home view.
    ResetView,
    /// Look at the scene from the camera of the frame shown in the frame view.
    ViewFromFrameCamera,
    /// Draw the classes' skeletons and the keypoints' names in both views, or not.
    ShowSkeleton(bool),
    /// A click in the 3D view met no surface: say so.
    ClickMissed,
    /// Make an object the one keypoints are placed on.
    SelectObject(usize),
    /// Select a placed keypoint of an object.
    SelectKeypoint {
        /// The object.
        object: usize,
        /// Index in its keypoint list.
        keypoint: usize,
    },
    /// Place this keypoint next, out of the schema's order.
    ArmKeypoint(String),
    /// Place the next keypoint on the surface.
    PlaceKeypoint {
        /// Where, world frame, metres.
        position_m: DVec3,
        /// The surface normal there.
        normal: DVec3,
        /// Snap to the nearest corner, edge or vertex first (Shift held).
        snap: bool,
    },
    /// Move a keypoint while it is dragged (one undo step per drag).
    DragKeypoint {
        /// The object.
        object: usize,
        /// Index in its keypoint list.
        keypoint: usize,
        /// Where, world frame, metres.
        position_m: DVec3,
        /// The surface normal there.
        normal: DVec3,
    },
    /// A drag ended.
    EndDrag,
    /// Rename a placed keypoint.
    RenameKeypoint {
        /// The object.
        object: usize,
        /// Index in its keypoint list.
        keypoint: usize,
        /// The new name.
        name: String,
    },
    /// Delete the selected keypoint.
    DeleteSelected,
    /// Remove an object with its keypoints.
    RemoveObject(usize),
    /// Add an object of a class (with the names typed for a new class).
    AddObject {
        /// The class.
        class: String,
        /// Keypoint names of a class typed in.
        keypoint_names: Option<Vec<String>>,
    },
    /// Mark the sequence skipped (with a reason), or not skipped.
    SetSkipped {
        /// Skipped or not.
        skip: bool,
        /// Why, when skipped.
        reason: Option<String>,
    },
    /// Change the reason of a skipped sequence.
    SetSkipReason(Option<String>),
    /// Start the export of the open sequence.
    StartExport {
        /// Refinement.
        method: RefineMethod,
        /// Replace existing labels.
        force: bool,
        /// The folder the sequence's labels go into (as `<out>/<sequence folder name>`);
        /// `None`: `<sequence>/labels`.
        out: Option<std::path::PathBuf>,
        /// Export even though objects lack keypoints (the user was told which).
        anyway: bool,
    },
    /// Cancel the export running.
    CancelExport,
    /// Forget the warning about keypoints missing, without exporting.
    DismissExportWarning,
    /// Open the project's sequence of this index.
    OpenProjectSequence(usize),
    /// Open the project's next (or previous) sequence with keypoints still to place.
    NextUnfinished {
        /// Next, not previous.
        forward: bool,
    },
    /// Label every complete sequence of the project that needs labels, in one run: once
    /// asked, the panel says what will be labelled, replaced and left out, and waits for
    /// the confirmed command.
    ExportAll {
        /// The user agreed to what the panel said.
        confirmed: bool,
    },
    /// Do not export all after all.
    DismissExportAll,
    /// Stop the export of all.
    CancelProjectExport,
    /// Hide the project list and forget the project (the open sequence stays).
    CloseProject,
    /// Run ICP over all frames in the background.
    StartDrift,
    /// Review the sequence against a reference file.
    StartReview(PathBuf),
    /// Look for the object annotated in another recording (this folder) in this
    /// reconstruction.
    StartTransfer(PathBuf),
    /// Show the other recording's surface over the 3D view where the transfer's placement
    /// puts it, or not.
    ShowTransferSurface(bool),
    /// Start placing the transferred object by points clicked on both surfaces.
    StartPointFix,
    /// A point clicked for the placement by hand: on this recording's surface.
    AddFixPoint(glam::DVec3),
    /// Take back the last point clicked for the placement by hand.
    UndoFixPoint,
    /// Place the transferred object by the clicked point pairs, then ICP, and use it.
    AlignByPoints,
    /// Leave the placement by hand without placing.
    CancelPointFix,
    /// Put the object found by the transfer into the annotation at this placement (best
    /// first), replacing what an earlier use of the transfer put there.
    UsePlacement(usize),
    /// Open a frame from the review with its reference keypoints drawn.
    OpenReviewFrame {
        /// The frame.
        frame: usize,
        /// The reference's keypoints: name and pixel.
        reference: crate::gui::frame_view::NamedPixels,
    },
}

/// Commands queued during one frame.
#[derive(Debug, Default)]
pub struct Commands(Vec<Command>);

impl Commands {
    /// Queues a command.
    pub fn push(&mut self, command: Command) {
        self.0.push(command);
    }

    /// Takes the queue, in the order the commands came.
    pub fn take(&mut self) -> Vec<Command> {
        std::mem::take(&mut self.0)
    }
}

/// The main tabs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Tab {
    /// The reconstruction, where keypoints are placed.
    Scene,
    /// One recorded frame with its labels.
    Frame,
    /// Comparison with reference labels.
    Review,
}
