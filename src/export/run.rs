//! Labelling whole sequences: every (or every n-th) frame with a pose is decoded,
//! labelled and refined on rayon's threads in chunks, and the results are written in
//! frame order, so memory stays flat and the files are the same whatever the number of
//! threads. Each sequence's output appears whole or not at all.

use std::path::{Path, PathBuf};

use rayon::prelude::*;
use serde::Serialize;

use crate::export::format::Formats;
use crate::export::frame::{
    FrameRecords, ImageLink, LabelledFrame, OutputPaths, extracted_image_name,
};
use crate::export::layout::ClassLayout;
use crate::export::progress::Progress;
use crate::export::skip::{FrameSkip, SkipCounts, SkipReason, serialize_counts};
use crate::export::staging::{Staging, StagingError};
use crate::export::writer::{
    LabelWriter, WriteError, WriterSetup, create_dir, finish_writers, open_writers,
};
use crate::geometry::render::Renderer;
use crate::io::annotation::{ANNOTATION_FILE, read_annotation};
use crate::io::class_schema::ClassLibrary;
use crate::io::sequence::{FrameUnusable, ImageSource, OpenOptions, Sequence};
use crate::model::annotation::Annotation;
use crate::pipeline::{
    LabellingScene, OpenError, OpenedSequence, PipelineParams, label_frame, prepare_for_labelling,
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
        }
    }
}

/// What a run did with one sequence.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SequenceSummary {
    /// The sequence folder, as given (`summary.json` stores it absolute, so that a
    /// review of the labels finds it from any folder).
    #[serde(serialize_with = "serialize_absolute")]
    pub sequence: PathBuf,
    /// Where its labels went (`None` when skipped; not written to `summary.json`, which
    /// lies in that folder).
    #[serde(skip)]
    pub output: Option<PathBuf>,
    /// Why the whole sequence was passed over, if it was.
    pub skipped_because: Option<String>,
    /// Frames in the sequence.
    pub frames: usize,
    /// Frames labelled.
    pub labelled: usize,
    /// Frames not labelled, by reason.
    #[serde(serialize_with = "serialize_counts")]
    pub skipped: SkipCounts,
    /// Objects not labelled, with why (unknown or duplicated keypoint names).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub refused_objects: Vec<String>,
    /// Errors found in the input while opening it (a damaged log, missing images), as
    /// `kpa info` words them: the run went on without what they concern.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub input_errors: Vec<String>,
    /// Keypoint problems labelled anyway (unplaced keypoints; with
    /// `allow_unknown_keypoints`, the dropped ones), in words.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub keypoint_warnings: Vec<String>,
    /// Object-frames whose refinement was flagged (left as projected).
    pub flagged: usize,
    /// Mean ICP fitness of the refined object-frames.
    pub mean_fitness: Option<f64>,
    /// Frames per second of the labelling (not written to `summary.json`, which must not
    /// depend on the machine).
    #[serde(skip)]
    pub frames_per_second: f64,
}

fn serialize_absolute<S: serde::Serializer>(path: &Path, serializer: S) -> Result<S::Ok, S::Error> {
    let absolute = std::path::absolute(path).unwrap_or_else(|_| path.to_owned());
    serializer.collect_str(&absolute.display())
}

impl SequenceSummary {
    /// The summary of `sequence` before anything is labelled.
    #[must_use]
    pub fn empty(sequence: &Path) -> Self {
        Self {
            sequence: sequence.to_owned(),
            output: None,
            skipped_because: None,
            frames: 0,
            labelled: 0,
            skipped: SkipCounts::new(),
            refused_objects: Vec::new(),
            input_errors: Vec::new(),
            keypoint_warnings: Vec::new(),
            flagged: 0,
            mean_fitness: None,
            frames_per_second: 0.0,
        }
    }
}

/// A sequence could not be exported.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// No annotation.
    #[error(transparent)]
    Annotation(#[from] crate::io::annotation::AnnotationError),
    /// The sequence or its reconstruction could not be opened.
    #[error(transparent)]
    Open(#[from] OpenError),
    /// The output folder.
    #[error(transparent)]
    Staging(#[from] StagingError),
    /// A writer.
    #[error(transparent)]
    Write(#[from] WriteError),
    /// The run was cancelled; nothing was written.
    #[error("{0}: export cancelled, nothing written")]
    Cancelled(PathBuf),
    /// No frame could be labelled: the run failed, and labels already there are kept.
    #[error("{}: no frame was labelled ({}); nothing written, existing labels kept", sequence.display(), describe_skips(skipped, *frames))]
    NothingLabelled {
        /// The sequence.
        sequence: PathBuf,
        /// Frames in it.
        frames: usize,
        /// Why each frame was passed over.
        skipped: SkipCounts,
    },
    /// The output folder would replace, hold or lie among a sequence's own files.
    #[error("{}: the output folder {} {relation} the sequence {}; choose another --out", sequence.display(), destination.display(), other.display())]
    OutputOverlapsSequence {
        /// The sequence exported.
        sequence: PathBuf,
        /// Its output folder.
        destination: PathBuf,
        /// How they overlap, in words.
        relation: &'static str,
        /// The sequence it overlaps (this one or another of the run).
        other: PathBuf,
    },
    /// The intrinsics the sequence asks for are unusable: labels would be wrong.
    #[error("{}: {problems}; fix the calibration (kpa info lists it), nothing written", sequence.display())]
    Intrinsics {
        /// The sequence.
        sequence: PathBuf,
        /// What is wrong, as `kpa info` says it.
        problems: String,
    },
    /// Every annotated object was refused (see [`SequenceSummary::refused_objects`]).
    #[error("{}: no object can be labelled: {}; rename the keypoints (the window lists them), or pass --allow-unknown-keypoints to drop them", sequence.display(), reasons.join("; "))]
    NoLabelableObject {
        /// The sequence.
        sequence: PathBuf,
        /// Why each object was refused.
        reasons: Vec<String>,
    },
    /// Two sequences of the run would write the same output folder.
    #[error("{}: its output folder {} is also that of {}; export them to different --out folders", sequence.display(), destination.display(), other.display())]
    SameOutput {
        /// The sequence.
        sequence: PathBuf,
        /// The shared output folder.
        destination: PathBuf,
        /// The other sequence.
        other: PathBuf,
    },
    /// Two objects would write the same shape model file.
    #[error("{}: instances {first:?} and {second:?} would both write shape_model/{file}; rename one in the annotation", sequence.display())]
    SameShapeModelFile {
        /// The sequence.
        sequence: PathBuf,
        /// One instance.
        first: String,
        /// The other.
        second: String,
        /// The file both would write.
        file: String,
    },
    /// kpa hit a bug while exporting this sequence; the other sequences go on.
    #[error("{}: internal error, nothing written for this sequence (please report it): {message}", sequence.display())]
    Panicked {
        /// The sequence.
        sequence: PathBuf,
        /// The panic's message.
        message: String,
    },
}

/// Skip counts in words (`25 no pose, 3 missing image`), or why there was nothing.
#[must_use]
pub fn describe_skips(skipped: &SkipCounts, frames: usize) -> String {
    if frames == 0 {
        return "the sequence has no frames".to_owned();
    }
    if skipped.is_empty() {
        return "none skipped".to_owned();
    }
    let reasons: Vec<String> = skipped
        .iter()
        .map(|(why, n)| format!("{n} {}", why.words()))
        .collect();
    format!("skipped: {}", reasons.join(", "))
}

/// In debug builds, a sequence whose path this environment variable names panics when
/// exported (for the tests of one sequence's failure staying its own).
pub const PANIC_HOOK_VARIABLE: &str = "KPA_TEST_PANIC_IN_SEQUENCE";

/// Frames decoded and labelled together before their results are written.
const CHUNK_FRAMES: usize = 32;

fn output_folder(sequence: &Path, options: &ExportOptions) -> PathBuf {
    match &options.out {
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
    let library = ClassLibrary::built_in();
    let annotations: Vec<Option<Annotation>> = sequences
        .iter()
        .map(|s| read_annotation(&annotation_path(s, options)).ok())
        .collect();
    let layout = ClassLayout::of(&annotations.iter().flatten().collect::<Vec<_>>(), &library);
    let destinations: Vec<PathBuf> = sequences
        .iter()
        .map(|s| resolved(&output_folder(s, options)))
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
                export_sequence(sequence, options, &library, &layout)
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

/// `path` made absolute, with the part that exists resolved (symbolic links, `..`).
fn resolved(path: &Path) -> PathBuf {
    let absolute = std::path::absolute(path).unwrap_or_else(|_| path.to_owned());
    let mut existing = absolute.as_path();
    let mut rest = Vec::new();
    loop {
        if let Ok(canonical) = std::fs::canonicalize(existing) {
            let mut out = canonical;
            for part in rest.iter().rev() {
                if *part == std::ffi::OsStr::new("..") {
                    out.pop();
                } else if *part != std::ffi::OsStr::new(".") {
                    out.push(part);
                }
            }
            return out;
        }
        match (existing.parent(), existing.file_name()) {
            (Some(parent), Some(name)) => {
                rest.push(name.to_owned());
                existing = parent;
            }
            _ => return absolute,
        }
    }
}

/// The output of `sequence` must not be, hold or lie inside any sequence of the run,
/// except in a sequence's own `labels/` folder.
fn check_output_location(
    sequence: &Path,
    destination: &Path,
    sequences: &[PathBuf],
) -> Result<(), ExportError> {
    for other in sequences.iter().filter(|s| s.is_dir()) {
        let root = resolved(other);
        let relation = if root == destination {
            Some("is")
        } else if root.starts_with(destination) {
            Some("holds")
        } else if destination.starts_with(&root) && !destination.starts_with(root.join("labels")) {
            Some("lies inside")
        } else {
            None
        };
        if let Some(relation) = relation {
            return Err(ExportError::OutputOverlapsSequence {
                sequence: sequence.to_owned(),
                destination: destination.to_owned(),
                relation,
                other: other.clone(),
            });
        }
    }
    Ok(())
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
    let annotation = check_keypoint_lists(annotation, library, options, &mut summary);
    if annotation.objects.is_empty() && !summary.refused_objects.is_empty() {
        return Err(ExportError::NoLabelableObject {
            sequence: root.to_owned(),
            reasons: summary.refused_objects,
        });
    }
    let destination = output_folder(root, options);
    // Fail before any work when the output exists.
    let staging = Staging::new(&destination, options.force)?;
    let open_options = OpenOptions {
        trajectory: options.trajectory.clone(),
    };
    let OpenedSequence {
        sequence, scene, ..
    } = prepare_for_labelling(root, annotation, &open_options, library, options.params)?;
    summary.frames = sequence.frames.len();
    check_input(root, &sequence, &mut summary)?;
    check_instance_files(root, &scene.objects)?;
    let absolute_destination =
        std::path::absolute(&destination).unwrap_or_else(|_| destination.clone());
    let paths = OutputPaths {
        staging: &staging.path,
        destination: &absolute_destination,
        sequence_root: root,
    };
    let setup = WriterSetup {
        paths,
        layout,
        intrinsics: sequence.intrinsics.value,
        depth_units_per_m: sequence.depth_units_per_m.value,
        objects: &scene.objects,
    };
    let mut writers = open_writers(options.formats, &setup)?;
    let mut next_annotation_id = 1;
    let every = options.every.max(1);
    let selected = select_frames(&sequence, every, &mut summary.skipped);
    let extracted_prefix = extracted_prefix(root, &absolute_destination);
    let label = root.file_name().map_or_else(
        || root.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    );
    let mut progress = Progress::new(&label, selected.len(), options.quiet);
    let observer = options.observer.as_deref();
    observer.inspect(|o| o.add_total(selected.len()));
    let (mut fitness_sum, mut fitness_count) = (0.0, 0usize);
    let label_chunk = |chunk: &[usize]| -> Vec<Result<LabelledFrame, FrameSkip>> {
        chunk
            .par_iter()
            .map_init(Renderer::new, |renderer, &index| {
                label_sequence_frame(
                    &sequence,
                    &scene,
                    renderer,
                    index,
                    options.refine,
                    &extracted_prefix,
                )
            })
            .collect()
    };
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
    // this thread writes the one before it, in frame order: the writes no longer leave
    // the workers idle between chunks. (Writing on a pool worker instead, through
    // rayon::join, made resident memory creep up by 5 MiB over 9000 frames.)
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
        source,
        next_annotation_id,
    );
    for writer in writers {
        writer.add(&records)?;
    }
    Ok(())
}

/// The frames to label (every `every`-th); those that cannot be are counted in `skipped`.
fn select_frames(sequence: &Sequence, every: usize, skipped: &mut SkipCounts) -> Vec<usize> {
    let mut selected = Vec::new();
    for (index, frame) in sequence.frames.iter().enumerate() {
        if index % every != 0 {
            continue;
        }
        let reason = if let Some(unusable) = &frame.unusable {
            Some(match unusable {
                FrameUnusable::MissingFile(_) => SkipReason::MissingImage,
                FrameUnusable::UnreadableDepth(_) => SkipReason::UnreadableDepth,
            })
        } else if frame.world_from_camera.is_none() {
            Some(SkipReason::NoPose)
        } else if frame.rgb.is_none() {
            Some(SkipReason::NoColourImage)
        } else {
            None
        };
        match reason {
            Some(reason) => *skipped.entry(reason).or_default() += 1,
            None => selected.push(index),
        }
    }
    selected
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

/// Decodes and labels frame `index`; frames of a `.klg` log have no image file, so their
/// colour image comes along to be written as `images/<frame>.png` in the output.
fn label_sequence_frame(
    sequence: &Sequence,
    scene: &LabellingScene,
    renderer: &mut Renderer,
    index: usize,
    refine: RefineMethod,
    extracted_prefix: &str,
) -> Result<LabelledFrame, FrameSkip> {
    let skip = |reason: SkipReason, detail: String| FrameSkip { reason, detail };
    let frame = &sequence.frames[index];
    let measured = sequence
        .load_depth(index)
        .map_err(|e| skip(SkipReason::UnreadableDepth, e.to_string()))?;
    let world_from_camera = frame
        .world_from_camera
        .ok_or_else(|| skip(SkipReason::NoPose, format!("frame {index}: no pose")))?;
    let objects = label_frame(scene, renderer, &world_from_camera, Some(&measured), refine);
    // Frames of a .klg log have no image file: the export writes one, as
    // `images/<frame>.png` in the output folder.
    let (rgb, extracted) = match &frame.rgb {
        Some(ImageSource::File(path)) => {
            check_colour_image(&sequence.root.join(path), &scene.intrinsics)
                .map_err(|detail| skip(SkipReason::UnreadableColour, detail))?;
            (path.to_string_lossy().into_owned(), None)
        }
        Some(ImageSource::Klg(_)) => {
            let image = sequence
                .load_rgb(index)
                .map_err(|e| skip(SkipReason::UnreadableColour, e.to_string()))?
                .ok_or_else(|| {
                    skip(
                        SkipReason::NoColourImage,
                        format!("frame {index}: no colour image"),
                    )
                })?;
            let name = format!("{}/{}", extracted_prefix, extracted_image_name(index));
            (name, Some(image))
        }
        None => (String::new(), None),
    };
    Ok(LabelledFrame {
        frame: index,
        image_id: index as u64 + 1,
        rgb,
        depth_timestamp_s: frame.depth_timestamp_s,
        world_from_camera: crate::model::pose::pose_to_rows(&world_from_camera),
        objects,
        extracted,
    })
}

/// Instances must write distinct shape model files (`a/b` and `a_b` would not).
fn check_instance_files(
    root: &Path,
    objects: &[crate::geometry::visibility::PreparedObject],
) -> Result<(), ExportError> {
    let mut seen: std::collections::BTreeMap<String, &str> = std::collections::BTreeMap::new();
    for object in objects {
        let stem = crate::pose::shape_model::instance_file_stem(&object.instance);
        if let Some(first) = seen.insert(stem.clone(), &object.instance) {
            return Err(ExportError::SameShapeModelFile {
                sequence: root.to_owned(),
                first: first.to_owned(),
                second: object.instance.clone(),
                file: format!("{stem}.json"),
            });
        }
    }
    Ok(())
}

/// The test hook of [`PANIC_HOOK_VARIABLE`] (debug builds only): a bug in one sequence
/// must not stop the others.
fn panic_if_asked(root: &Path) {
    if cfg!(debug_assertions)
        && std::env::var_os(PANIC_HOOK_VARIABLE).is_some_and(|v| Path::new(&v) == root)
    {
        panic!("{PANIC_HOOK_VARIABLE} asked for a panic");
    }
}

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

/// Keeps the objects whose keypoints match their class's list; the others are refused
/// (or, with `allow_unknown_keypoints`, labelled without the keypoints that do not fit),
/// and the summary says so.
fn check_keypoint_lists(
    mut annotation: Annotation,
    library: &ClassLibrary,
    options: &ExportOptions,
    summary: &mut SequenceSummary,
) -> Annotation {
    annotation.objects.retain(|object| {
        let list =
            crate::model::keypoint_list::KeypointList::of(object, library.get(&object.class));
        let source = library
            .source_of(&object.class)
            .map(|p| p.display().to_string());
        let problems = list.problems(object, source.as_deref());
        let refuse = !list.is_labelable() && !options.allow_unknown_keypoints;
        for (error, words) in problems {
            if error && refuse {
                summary.refused_objects.push(words);
            } else {
                summary.keypoint_warnings.push(words);
            }
        }
        !refuse
    });
    annotation
}

/// The labels refer to the frame's colour image: it must be readable and of the depth
/// images' size (read from its header, not decoded).
fn check_colour_image(path: &Path, intrinsics: &crate::model::Intrinsics) -> Result<(), String> {
    let (width, height) = image::ImageReader::open(path)
        .and_then(image::ImageReader::with_guessed_format)
        .map_err(|e| format!("{}: {e}", path.display()))?
        .into_dimensions()
        .map_err(|e| format!("{}: unreadable image header: {e}", path.display()))?;
    if (width, height) != (intrinsics.width_px, intrinsics.height_px) {
        return Err(format!(
            "{}: the colour image is {width}×{height} px, the depth images {}×{} px",
            path.display(),
            intrinsics.width_px,
            intrinsics.height_px
        ));
    }
    Ok(())
}

/// Notes the input's errors in the summary; labels made with fallback intrinsics would be
/// wrong, so what `kpa info` reports about them stops the export.
fn check_input(
    root: &Path,
    sequence: &Sequence,
    summary: &mut SequenceSummary,
) -> Result<(), ExportError> {
    summary.input_errors = sequence
        .problems
        .iter()
        .filter(|p| p.severity == crate::model::Severity::Error)
        .map(ToString::to_string)
        .collect();
    if sequence.intrinsics_errors.is_empty() {
        return Ok(());
    }
    let words: Vec<String> = sequence
        .intrinsics_errors
        .iter()
        .map(ToString::to_string)
        .collect();
    Err(ExportError::Intrinsics {
        sequence: root.to_owned(),
        problems: words.join("; "),
    })
}
