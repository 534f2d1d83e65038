//! Labelling whole sequences: every (or every n-th) frame with a pose is decoded,
//! labelled and refined on rayon's threads in chunks, and the results are written in
//! frame order, so memory stays flat and the files are the same whatever the number of
//! threads. Each sequence's output appears whole or not at all.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use rayon::prelude::*;
use serde::Serialize;

use crate::export::layout::ClassLayout;
use crate::export::progress::Progress;
use crate::export::staging::{Staging, StagingError};
use crate::export::writers::{Formats, LabelledFrame, OutputPaths, WriteError, Writers};
use crate::geometry::render::Renderer;
use crate::io::annotation::{ANNOTATION_FILE, read_annotation};
use crate::io::class_schema::ClassLibrary;
use crate::io::sequence::{ImageSource, OpenOptions};
use crate::model::annotation::Annotation;
use crate::pipeline::{
    OpenError, OpenedSequence, PipelineParams, label_frame, prepare_for_labelling,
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
            quiet: false,
            params: PipelineParams::default(),
            observer: None,
        }
    }
}

/// What a run did with one sequence.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SequenceSummary {
    /// The sequence folder.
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
    pub skipped: BTreeMap<String, usize>,
    /// Object-frames whose refinement was flagged (left as projected).
    pub flagged: usize,
    /// Mean ICP fitness of the refined object-frames.
    pub mean_fitness: Option<f64>,
    /// Frames per second of the labelling (not written to `summary.json`, which must not
    /// depend on the machine).
    #[serde(skip)]
    pub frames_per_second: f64,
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
}

/// The file name an extracted frame image gets.
#[must_use]
pub fn extracted_image_name(frame: usize) -> String {
    format!("{frame:06}.png")
}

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
    sequences
        .iter()
        .map(|s| export_sequence(s, options, &library, &layout))
        .collect()
}

fn export_sequence(
    root: &Path,
    options: &ExportOptions,
    library: &ClassLibrary,
    layout: &ClassLayout,
) -> Result<SequenceSummary, ExportError> {
    let annotation = read_annotation(&annotation_path(root, options))?;
    let mut summary = SequenceSummary {
        sequence: root.to_owned(),
        output: None,
        skipped_because: None,
        frames: 0,
        labelled: 0,
        skipped: BTreeMap::new(),
        flagged: 0,
        mean_fitness: None,
        frames_per_second: 0.0,
    };
    if annotation.skip {
        summary.skipped_because = Some(format!(
            "the annotation marks it skipped{}",
            annotation
                .skip_reason
                .as_deref()
                .map(|r| format!(": {r}"))
                .unwrap_or_default()
        ));
        return Ok(summary);
    }
    if !root.is_dir() {
        // Before staging, which would create the output's parent folders.
        return Err(
            OpenError::Sequence(crate::io::sequence::SequenceError::NotAFolder(
                root.to_owned(),
            ))
            .into(),
        );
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
    let absolute_destination =
        std::path::absolute(&destination).unwrap_or_else(|_| destination.clone());
    let paths = OutputPaths {
        staging: &staging.path,
        destination: &absolute_destination,
        sequence_root: root,
    };
    let mut writers = Writers::new(
        paths,
        options.formats,
        layout,
        sequence.intrinsics.value,
        sequence.depth_units_per_m.value,
        &scene.objects,
    )?;
    let every = options.every.max(1);
    let mut selected = Vec::new();
    for (index, frame) in sequence.frames.iter().enumerate() {
        if index % every != 0 {
            continue;
        }
        let reason = if frame.unusable.is_some() {
            Some("missing image")
        } else if frame.world_from_camera.is_none() {
            Some("no pose")
        } else if frame.rgb.is_none() {
            Some("no colour image")
        } else {
            None
        };
        match reason {
            Some(reason) => *summary.skipped.entry(reason.to_owned()).or_default() += 1,
            None => selected.push(index),
        }
    }
    // Where extracted images appear, as a path relative to the sequence folder when the
    // output lies inside it (the default), absolute otherwise.
    let extracted_prefix = match absolute_destination
        .strip_prefix(std::path::absolute(root).unwrap_or_else(|_| root.to_owned()))
    {
        Ok(relative) => relative.join("images").to_string_lossy().into_owned(),
        Err(_) => absolute_destination
            .join("images")
            .to_string_lossy()
            .into_owned(),
    };
    let label = root.file_name().map_or_else(
        || root.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    );
    let mut progress = Progress::new(&label, selected.len(), options.quiet);
    let observer = options.observer.as_deref();
    if let Some(observer) = observer {
        observer
            .total_frames
            .fetch_add(selected.len(), std::sync::atomic::Ordering::Relaxed);
    }
    let (mut fitness_sum, mut fitness_count) = (0.0, 0usize);
    let label_chunk = |chunk: &[usize]| -> Vec<Result<LabelledFrame, String>> {
        chunk
            .par_iter()
            .map_init(Renderer::new, |renderer, &index| {
                let frame = &sequence.frames[index];
                let measured = sequence.load_depth(index).map_err(|e| e.to_string())?;
                let world_from_camera = frame.world_from_camera.ok_or("no pose")?;
                let objects = label_frame(
                    &scene,
                    renderer,
                    &world_from_camera,
                    Some(&measured),
                    options.refine,
                );
                // Frames of a .klg log have no image file: the export writes one, as
                // `images/<frame>.png` in the output folder.
                let (rgb, extracted) = match &frame.rgb {
                    Some(ImageSource::File(path)) => (path.to_string_lossy().into_owned(), None),
                    Some(ImageSource::Klg(_)) => {
                        let image = sequence
                            .load_rgb(index)
                            .map_err(|e| e.to_string())?
                            .ok_or("no colour image")?;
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
            })
            .collect()
    };
    let mut record = |results: Vec<Result<LabelledFrame, String>>| -> Result<(), ExportError> {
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
                    writers.add(&frame)?;
                    summary.labelled += 1;
                }
                Err(reason) => {
                    if !options.quiet {
                        eprintln!("{label}: frame skipped: {reason}");
                    }
                    *summary
                        .skipped
                        .entry("unreadable depth image".to_owned())
                        .or_default() += 1;
                }
            }
        }
        progress.advance(frames);
        if let Some(observer) = observer {
            observer
                .done_frames
                .fetch_add(frames, std::sync::atomic::Ordering::Relaxed);
        }
        Ok(())
    };
    // Each chunk is labelled (on the worker pool, started from a scoped thread) while
    // this thread writes the one before it, in frame order: the writes no longer leave
    // the workers idle between chunks. (Writing on a pool worker instead, through
    // rayon::join, made resident memory creep up by 5 MiB over 9000 frames.)
    let mut unwritten: Option<Vec<Result<LabelledFrame, String>>> = None;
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
    summary.frames_per_second = progress.rate();
    summary.mean_fitness = (fitness_count > 0).then(|| fitness_sum / fitness_count as f64);
    writers.finish(&scene.objects)?;
    summary.output = Some(absolute_destination.clone());
    let summary_json = serde_json::to_string_pretty(&summary).unwrap_or_default() + "\n";
    crate::io::write_atomically(&staging.path.join("summary.json"), summary_json.as_bytes())
        .map_err(WriteError::from)?;
    staging.commit()?;
    Ok(summary)
}
