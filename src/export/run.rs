//! Labelling whole sequences: every (or every n-th) frame with a pose is decoded,
//! labelled and refined on rayon's threads in chunks, and the results are written in
//! frame order, so memory stays flat and the files are the same whatever the number of
//! threads. Each sequence's output appears whole or not at all.

use std::path::{Path, PathBuf};

use crate::export::checks::{
    check_input, check_instance_files, check_keypoint_lists, check_output_location, resolved,
};
pub use crate::export::error::ExportError;
use crate::export::format::Formats;
use crate::export::frame::{
    FrameRecords, ImageLink, LabelledFrame, OutputPaths, extracted_image_name,
};
use crate::export::layout::ClassLayout;
use crate::export::progress::Progress;
use crate::export::staging::Staging;
pub use crate::export::summary::{SequenceSummary, describe_skips};
use crate::export::writer::{
    FrameSplits, LabelWriter, WriteError, WriterSetup, create_dir, finish_writers, open_writers,
};
use crate::io::annotation::{ANNOTATION_FILE, read_annotation};
use crate::io::class_schema::ClassLibrary;
use crate::io::sequence::{OpenOptions, Sequence};
use crate::io::trajectory_clock::{ClockParams, estimate_trajectory_offset};
use crate::model::annotation::Annotation;
use crate::pipeline::run::{ColourImage, FrameLabels, FrameOutcome, label_frames, select_frames};
use crate::pipeline::setup::LabellingSetup;
use crate::pipeline::skip::FrameSkip;
use crate::pipeline::{
    LabellingScene, OpenError, OpenedSequence, PipelineParams, WARM_RUN_FRAMES,
    prepare_for_labelling,
};
use crate::refine::RefineMethod;

/// Options of a labelling run.
#[derive(Debug, Clone)]
pub struct ExportOptions {
    /// Output root: each sequence goes to `<out>/<sequence folder name>`; `None`: to
    /// `<SEQ>/labels`.
    pub out: Option<PathBuf>,
    /// Annotation file (default `<SEQ>/annotation.json`).
    pub annotation: Option<PathBuf>,
    /// Trajectory instead of the discovered one.
    pub trajectory: Option<PathBuf>,
    /// Refinement.
    pub refine: RefineMethod,
    /// Label every n-th frame.
    pub every: usize,
    /// Formats to write.
    pub formats: Formats,
    /// Replace existing outputs.
    pub force: bool,
    /// Label objects whose keypoint names are not all in their class's list (or are
    /// placed twice), dropping those keypoints (the first of a name placed twice is
    /// kept), instead of refusing the object.
    pub allow_unknown_keypoints: bool,
    /// No progress output.
    pub quiet: bool,
    /// Pipeline parameters.
    pub params: PipelineParams,
    /// Progress counters and a cancel switch shared with another thread (the GUI's).
    pub observer: Option<std::sync::Arc<ExportObserver>>,
    /// The classes known (their keypoint lists, skeletons and flip pairs).
    pub classes: ClassLibrary,
}

/// Watches a run from another thread: frames done and to do, and a switch that stops it
/// between chunks of frames, leaving no output behind.
#[derive(Debug, Default)]
pub struct ExportObserver {
    /// Frames labelled so far, over all sequences of the run.
    pub done_frames: std::sync::atomic::AtomicUsize,
    /// Frames the run will label, known once each sequence is opened.
    pub total_frames: std::sync::atomic::AtomicUsize,
    /// Set to stop the run.
    pub cancel: std::sync::atomic::AtomicBool,
}

impl ExportObserver {
    /// Counts `frames` more to label.
    pub fn add_total(&self, frames: usize) {
        self.total_frames
            .fetch_add(frames, std::sync::atomic::Ordering::Relaxed);
    }

    /// Counts `frames` more labelled.
    pub fn add_done(&self, frames: usize) {
        self.done_frames
            .fetch_add(frames, std::sync::atomic::Ordering::Relaxed);
    }

    /// Whether a cancel was asked for.
    #[must_use]
    pub fn cancelled(&self) -> bool {
        self.cancel.load(std::sync::atomic::Ordering::Relaxed)
    }
}

impl Default for ExportOptions {
    fn default() -> Self {
        Self {
            out: None,
            annotation: None,
            trajectory: None,
            refine: RefineMethod::Icp,
            every: 1,
            formats: Formats::ALL,
            force: false,
            allow_unknown_keypoints: false,
            quiet: false,
            params: PipelineParams::default(),
            observer: None,
            classes: ClassLibrary::built_in(),
        }
    }
}

/// In debug builds, a sequence whose path this environment variable names panics when
/// exported (for the tests of one sequence's failure staying its own).
pub const PANIC_HOOK_VARIABLE: &str = "KPA_TEST_PANIC_IN_SEQUENCE";

/// Frames decoded and labelled together before their results are written.
const CHUNK_FRAMES: usize = 4 * WARM_RUN_FRAMES;

/// Where a sequence's labels go: `<out>/<sequence folder name>`, or `<sequence>/labels`
/// without `out`.
#[must_use]
pub fn output_folder(sequence: &Path, out: Option<&Path>) -> PathBuf {
    match out {
        Some(root) => root.join(sequence.file_name().unwrap_or(sequence.as_os_str())),
        None => sequence.join("labels"),
    }
}

fn annotation_path(sequence: &Path, options: &ExportOptions) -> PathBuf {
    options
        .annotation
        .clone()
        .unwrap_or_else(|| sequence.join(ANNOTATION_FILE))
}

#[must_use]
/// Exports every sequence; each gets its own result, so one bad sequence does not stop
/// the others. Classes are laid out over all sequences of the run.
pub fn export_sequences(
    sequences: &[PathBuf],
    options: &ExportOptions,
) -> Vec<Result<SequenceSummary, ExportError>> {
    let library = &options.classes;
    let annotations: Vec<Option<Annotation>> = sequences
        .iter()
        .map(|s| read_annotation(&annotation_path(s, options)).ok())
        .collect();
    let layout = ClassLayout::of(&annotations.iter().flatten().collect::<Vec<_>>(), library);
    let destinations: Vec<PathBuf> = sequences
        .iter()
        .map(|s| resolved(&output_folder(s, options.out.as_deref())))
        .collect();
    sequences
        .iter()
        .enumerate()
        .map(|(i, sequence)| {
            if let Some(j) =
                (0..sequences.len()).find(|&j| j != i && destinations[j] == destinations[i])
            {
                return Err(ExportError::SameOutput {
                    sequence: sequence.clone(),
                    destination: destinations[i].clone(),
                    other: sequences[j].clone(),
                });
            }
            check_output_location(sequence, &destinations[i], sequences)?;
            std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                export_sequence(sequence, options, library, &layout)
            }))
            .unwrap_or_else(|panic| {
                let message = panic
                    .downcast_ref::<&str>()
                    .map(ToString::to_string)
                    .or_else(|| panic.downcast_ref::<String>().cloned())
                    .unwrap_or_default();
                Err(ExportError::Panicked {
                    sequence: sequence.clone(),
                    message,
                })
            })
        })
        .collect()
}

fn export_sequence(
    root: &Path,
    options: &ExportOptions,
    library: &ClassLibrary,
    layout: &ClassLayout,
) -> Result<SequenceSummary, ExportError> {
    if !root.is_dir() {
        // Before the annotation (whose error would hide this) and before staging, which
        // would create the output's parent folders.
        let missing = crate::io::sequence::SequenceError::NotAFolder(root.to_owned());
        return Err(OpenError::Sequence(missing).into());
    }
    let annotation = read_annotation(&annotation_path(root, options))?;
    panic_if_asked(root);
    let mut summary = SequenceSummary::empty(root);
    if annotation.skip {
        summary.skipped_because = Some(skip_words(&annotation));
        return Ok(summary);
    }
    let allow_unknown = options.allow_unknown_keypoints;
    let annotation = check_keypoint_lists(root, annotation, library, allow_unknown, &mut summary)?;
    let destination = output_folder(root, options.out.as_deref());
    // Fail before any work when the output exists.
    let staging = Staging::new(&destination, options.force)?;
    let open_options = OpenOptions {
        trajectory: options.trajectory.clone(),
        ..Default::default()
    };
    let OpenedSequence {
        sequence,
        scene,
        annotation,
    } = prepare_for_labelling(root, annotation, &open_options, library, options.params)?;
    summary.setup = Some(LabellingSetup::new(
        &sequence,
        &annotation_path(root, options),
        annotation,
        library,
        options.refine,
        options.every,
        options.params,
    ));
    summary.frames = sequence.frames.len();
    check_input(root, &sequence, &mut summary)?;
    summary.clock_warning = clock_warning(&sequence);
    check_instance_files(root, &scene.objects)?;
    let absolute_destination =
        std::path::absolute(&destination).unwrap_or_else(|_| destination.clone());
    let paths = OutputPaths {
        staging: &staging.path,
        destination: &absolute_destination,
        sequence_root: root,
    };
    let selection = select_frames(&sequence, options.every);
    summary.skipped = selection.skipped;
    let selected = selection.frames;
    let splits = FrameSplits::for_export(selected.clone());
    let setup = WriterSetup {
        paths,
        layout,
        intrinsics: sequence.intrinsics.value,
        depth_units_per_m: sequence.depth_units_per_m.value,
        objects: &scene.objects,
        splits: &splits,
    };
    let mut writers = open_writers(options.formats, &setup)?;
    let mut next_annotation_id = 1;
    let extracted_prefix = extracted_prefix(root, &absolute_destination);
    let label = root.file_name().map_or_else(
        || root.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    );
    let mut progress = Progress::new(&label, selected.len(), options.quiet);
    let observer = options.observer.as_deref();
    observer.inspect(|o| o.add_total(selected.len()));
    let (mut fitness_sum, mut fitness_count) = (0.0, 0usize);
    let label_chunk =
        |chunk: &[usize]| label_chunk(&sequence, &scene, chunk, options.refine, &extracted_prefix);
    let mut record = |results: Vec<Result<LabelledFrame, FrameSkip>>| -> Result<(), ExportError> {
        let frames = results.len();
        for result in results {
            match result {
                Ok(frame) => {
                    for object in &frame.objects {
                        summary.flagged += usize::from(!object.flags.is_empty());
                        if let Some(icp) = object.icp {
                            fitness_sum += icp.fitness;
                            fitness_count += 1;
                        }
                    }
                    add_frame(&frame, &setup, &mut writers, &mut next_annotation_id)?;
                    summary.labelled += 1;
                }
                Err(skipped) => {
                    if !options.quiet {
                        eprintln!("{label}: frame skipped: {}", skipped.detail);
                    }
                    *summary.skipped.entry(skipped.reason).or_default() += 1;
                }
            }
        }
        progress.advance(frames);
        observer.inspect(|o| o.add_done(frames));
        Ok(())
    };
    // Each chunk is labelled (on the worker pool, started from a scoped thread) while
    // this thread writes the one before it, in frame order, so the workers are not idle
    // while a chunk is written. (Writing on a pool worker instead, through rayon::join,
    // makes resident memory creep up by 5 MiB over 9000 frames.)
    let mut unwritten: Option<Vec<Result<LabelledFrame, FrameSkip>>> = None;
    for chunk in selected.chunks(CHUNK_FRAMES) {
        if observer.is_some_and(ExportObserver::cancelled) {
            // Dropping the staging folder removes what was written so far.
            return Err(ExportError::Cancelled(root.to_owned()));
        }
        let previous = unwritten.take();
        if rayon::current_thread_index().is_some() {
            // Called from a pool worker, which must not block waiting for the pool (a
            // one-thread pool would never get to the labelling): one after the other.
            previous.map_or(Ok(()), &mut record)?;
            unwritten = Some(label_chunk(chunk));
            continue;
        }
        let (results, recorded) = std::thread::scope(|scope| {
            let labelling = scope.spawn(|| label_chunk(chunk));
            let recorded = previous.map_or(Ok(()), &mut record);
            let results = labelling
                .join()
                .unwrap_or_else(|panic| std::panic::resume_unwind(panic));
            (results, recorded)
        });
        recorded?;
        unwritten = Some(results);
    }
    if let Some(results) = unwritten {
        record(results)?;
    }
    progress.finish();
    if summary.labelled == 0 {
        return Err(ExportError::NothingLabelled {
            sequence: root.to_owned(),
            frames: summary.frames,
            skipped: summary.skipped,
        });
    }
    summary.frames_per_second = progress.rate();
    summary.mean_fitness = (fitness_count > 0).then(|| fitness_sum / fitness_count as f64);
    finish_writers(writers, &staging.path)?;
    summary.output = Some(absolute_destination.clone());
    let summary_json = serde_json::to_string_pretty(&summary).unwrap_or_default() + "\n";
    crate::io::write_atomically(&staging.path.join("summary.json"), summary_json.as_bytes())
        .map_err(WriteError::from)?;
    staging.commit()?;
    Ok(summary)
}

/// What the trajectory's clock looks like: a trajectory on another clock puts every label
/// where the camera was a moment off. The estimate reads a few dozen depth images; one
/// that cannot be made says nothing.
fn clock_warning(sequence: &Sequence) -> Option<String> {
    estimate_trajectory_offset(sequence, &ClockParams::default())
        .ok()
        .flatten()
        .and_then(|estimate| estimate.advice())
}

/// Writes the image of a frame without an image file (a `.klg` log) to `images/`, then
/// hands the frame's records to every writer.
fn add_frame(
    frame: &LabelledFrame,
    setup: &WriterSetup<'_>,
    writers: &mut [Box<dyn LabelWriter + '_>],
    next_annotation_id: &mut u64,
) -> Result<(), WriteError> {
    let source = if let Some(pixels) = &frame.extracted {
        let folder = setup.paths.staging.join("images");
        create_dir(&folder)?;
        let name = extracted_image_name(frame.frame);
        crate::io::depth_png::write_rgb(&folder.join(&name), pixels).map_err(|e| {
            crate::io::FileError {
                path: folder.join(&name),
                source: std::io::Error::other(e.to_string()),
            }
        })?;
        ImageLink::Extracted(name)
    } else {
        ImageLink::Sequence(setup.paths.sequence_root.join(&frame.rgb))
    };
    let records = FrameRecords::new(
        frame,
        setup.layout,
        &setup.intrinsics,
        (source, setup.splits.split_of_frame(frame.frame)),
        next_annotation_id,
    );
    for writer in writers {
        writer.add(&records)?;
    }
    Ok(())
}

/// Where extracted images appear, as a path relative to the sequence folder when the
/// output lies inside it (the default), absolute otherwise.
fn extracted_prefix(root: &Path, absolute_destination: &Path) -> String {
    match absolute_destination
        .strip_prefix(std::path::absolute(root).unwrap_or_else(|_| root.to_owned()))
    {
        Ok(relative) => relative.join("images").to_string_lossy().into_owned(),
        Err(_) => absolute_destination
            .join("images")
            .to_string_lossy()
            .into_owned(),
    }
}

/// Labels the frames `chunk` of `sequence` (a whole number of the run's runs of
/// [`WARM_RUN_FRAMES`] frames: see [`crate::pipeline::run`]) as the export writes them.
/// Frames of a `.klg` log have no image file, so their colour image comes along, to be
/// written as `images/<frame>.png` in the output.
fn label_chunk(
    sequence: &Sequence,
    scene: &LabellingScene,
    chunk: &[usize],
    refine: RefineMethod,
    extracted_prefix: &str,
) -> Vec<Result<LabelledFrame, FrameSkip>> {
    label_frames(sequence, scene, chunk, refine)
        .into_iter()
        .map(|outcome| match outcome {
            FrameOutcome::Labelled(labels) => {
                Ok(labelled_frame(sequence, labels, extracted_prefix))
            }
            FrameOutcome::Skipped(skip) => Err(skip),
        })
        .collect()
}

/// A frame's labels with what the writers need of the frame.
fn labelled_frame(
    sequence: &Sequence,
    labels: FrameLabels,
    extracted_prefix: &str,
) -> LabelledFrame {
    let FrameLabels {
        frame: index,
        world_from_camera,
        objects,
        colour,
    } = labels;
    let frame = &sequence.frames[index];
    let (rgb, extracted) = match colour {
        ColourImage::File(path) => (path.to_string_lossy().into_owned(), None),
        ColourImage::Decoded(image) => (
            format!("{}/{}", extracted_prefix, extracted_image_name(index)),
            Some(image),
        ),
    };
    LabelledFrame {
        frame: index,
        image_id: index as u64 + 1,
        rgb,
        depth_timestamp_s: frame.depth_timestamp_s,
        world_from_camera: crate::model::pose::pose_to_rows(&world_from_camera),
        rgb_timestamp_s: frame.rgb_timestamp_s,
        colour_from_depth_camera: crate::model::pose::pose_to_rows(&frame.colour_from_depth_camera),
        objects,
        extracted,
    }
}

/// The test hook of [`PANIC_HOOK_VARIABLE`]: a bug in one sequence must not stop the
/// others. Release builds have no such hook.
#[cfg(debug_assertions)]
fn panic_if_asked(root: &Path) {
    assert!(
        std::env::var_os(PANIC_HOOK_VARIABLE).is_none_or(|v| Path::new(&v) != root),
        "{PANIC_HOOK_VARIABLE} asked for a panic"
    );
}

/// Release builds have no test hook.
#[cfg(not(debug_assertions))]
fn panic_if_asked(_root: &Path) {}

/// Why an annotation marked skipped passes its sequence over, in words.
fn skip_words(annotation: &Annotation) -> String {
    format!(
        "the annotation marks it skipped{}",
        annotation
            .skip_reason
            .as_deref()
            .map(|r| format!(": {r}"))
            .unwrap_or_default()
    )
}
