//! The system's file dialogs (rfd), and telling a dialog the user cancelled from one that
//! could not be shown: without a desktop portal rfd answers "nothing chosen" at once, and
//! the window then says so and points to the typed path instead of doing nothing.

use std::path::PathBuf;
use std::time::{Duration, Instant};

/// A dialog answering "nothing chosen" faster than this was never on screen.
const FASTEST_HUMAN_ANSWER: Duration = Duration::from_millis(250);

/// What the window says when no file dialog could be shown.
pub const NO_DIALOG: &str = "No file dialog could be shown (is a desktop portal, such as \
                             xdg-desktop-portal, running?): type the path instead";

/// What a dialog gave.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Picked {
    /// A path was chosen.
    Path(PathBuf),
    /// The user closed the dialog without choosing.
    Cancelled,
    /// No dialog could be shown (or native dialogs are switched off).
    Unavailable,
}

/// What to ask for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PathKind {
    /// A folder.
    Folder,
    /// A file, with a filter's name and extensions.
    File(&'static str, &'static [&'static str]),
}

/// Shows the system's dialog for `kind` titled `title`; `native` false (tests, or a
/// machine known to have none) answers [`Picked::Unavailable`] without trying.
#[must_use]
pub fn pick(kind: PathKind, title: &str, native: bool) -> Picked {
    if !native {
        return Picked::Unavailable;
    }
    let start = Instant::now();
    let dialog = rfd::FileDialog::new().set_title(title);
    let chosen = match kind {
        PathKind::Folder => dialog.pick_folder(),
        PathKind::File(name, extensions) => dialog.add_filter(name, extensions).pick_file(),
    };
    match chosen {
        Some(path) => Picked::Path(path),
        None if start.elapsed() < FASTEST_HUMAN_ANSWER => Picked::Unavailable,
        None => Picked::Cancelled,
    }
}
