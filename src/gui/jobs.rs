//! Long work off the UI thread: the export (the headless run, with progress and cancel),
//! the drift analysis over all frames, the review against a reference file, the
//! reconstruction of a sequence that has none, and keypoints brought from another
//! recording of the object. Each job
//! runs on its own thread and asks the window to repaint when something changed.

use std::fmt::Write as _;
use std::ops::ControlFlow;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

use crate::export::run::{
    ExportError, ExportObserver, ExportOptions, SequenceSummary, export_sequences,
};
use crate::export::staging::StagingError;
use crate::io::sequence::Sequence;
use crate::pipeline::run::{FrameOutcome, label_frames, select_frames};
use crate::pipeline::{LabellingScene, PipelineParams, WARM_RUN_FRAMES};
use crate::reconstruct::ReconstructOptions;
use crate::reconstruct::run::{RunReport, RunRequest, run_reconstruction, will_track};
use crate::refine::RefineMethod;
use crate::review::{Review, review};
use crate::transfer::carry::{Transfer, TransferParams, find_object, region_of};
use crate::transfer::region::cut_to_box;

/// What a transfer from another recording found: the object as annotated there and its
/// placements in this reconstruction.
#[derive(Debug, Clone, PartialEq)]
pub struct TransferOffer {
    /// The recording the keypoints come from.
    pub source: PathBuf,
    /// The object as annotated there.
    pub object: crate::model::annotation::AnnotatedObject,
    /// Where it was found here.
    pub transfer: Transfer,
    /// That recording's reconstruction cut to the object's region, for matching points
    /// on it by hand.
    pub source_region: Arc<crate::model::Reconstruction>,
}

/// `kpa transfer` into the open sequence, in the background.
#[derive(Debug)]
pub struct TransferJob {
    /// The recording the keypoints come from.
    pub source: PathBuf,
    outcome: Outcome<Result<Arc<TransferOffer>, String>>,
}

impl TransferJob {
    /// Starts looking for the object annotated in `source` (its only one) in `here`.
    #[must_use]
    pub fn start(
        source: PathBuf,
        here: Arc<crate::model::Reconstruction>,
        ctx: egui::Context,
    ) -> Self {
        let outcome = Arc::new(Mutex::new(None));
        let slot = Arc::clone(&outcome);
        let root = source.clone();
        std::thread::spawn(move || {
            let result = crate::cli::transfer::load_source(&root, None)
                .and_then(|(object, from)| {
                    let params = TransferParams::default();
                    let transfer = find_object(&from, &object, &here, &params)?;
                    // find_object has failed for an object without keypoints (no region).
                    let (lo, hi) = region_of(&object, params.region_margin_m).unwrap_or_default();
                    let source_region = cut_to_box(&from, lo, hi);
                    Ok(Arc::new(TransferOffer {
                        source: root,
                        object,
                        transfer,
                        source_region: Arc::new(source_region),
                    }))
                })
                .map_err(|e| format!("{e:#}"));
            if let Ok(mut s) = slot.lock() {
                *s = Some(result);
            }
            ctx.request_repaint();
        });
        Self { source, outcome }
    }

    /// The result, once done.
    #[must_use]
    pub fn finished(&self) -> Option<Result<Arc<TransferOffer>, String>> {
        self.outcome.lock().ok()?.clone()
    }
}

/// A job's result slot, filled once when it ends.
type Outcome<T> = Arc<Mutex<Option<T>>>;

/// An export running in the background.
#[derive(Debug)]
pub struct ExportJob {
    /// Progress counters and the cancel switch.
    pub observer: Arc<ExportObserver>,
    /// The sequences, in the order of the results.
    pub sequences: Vec<PathBuf>,
    outcome: Outcome<Vec<Result<SequenceSummary, String>>>,
}

impl ExportJob {
    /// Starts exporting `sequence` with `options`.
    #[must_use]
    pub fn start(sequence: PathBuf, options: ExportOptions, ctx: egui::Context) -> Self {
        Self::start_many(vec![sequence], options, ctx)
    }

    /// Starts exporting `sequences` in one run (classes laid out over all of them), each
    /// with its own result.
    #[must_use]
    pub fn start_many(
        sequences: Vec<PathBuf>,
        mut options: ExportOptions,
        ctx: egui::Context,
    ) -> Self {
        let observer = Arc::new(ExportObserver::default());
        options.observer = Some(Arc::clone(&observer));
        options.quiet = true;
        let outcome = Arc::new(Mutex::new(None));
        let slot = Arc::clone(&outcome);
        let exported = sequences.clone();
        std::thread::spawn(move || {
            let results = export_sequences(&exported, &options)
                .into_iter()
                .map(|r| r.map_err(|e: ExportError| in_window_words(&e)))
                .collect();
            if let Ok(mut s) = slot.lock() {
                *s = Some(results);
            }
            ctx.request_repaint();
        });
        Self {
            observer,
            sequences,
            outcome,
        }
    }

    /// Fraction done, 0..1.
    #[must_use]
    pub fn fraction(&self) -> f32 {
        let total = self.observer.total_frames.load(Ordering::Relaxed);
        let done = self.observer.done_frames.load(Ordering::Relaxed);
        if total == 0 {
            0.0
        } else {
            done as f32 / total as f32
        }
    }

    /// Asks the export to stop; it removes what it wrote.
    pub fn cancel(&self) {
        self.observer.cancel.store(true, Ordering::Relaxed);
    }

    /// The result of its first (for [`ExportJob::start`], only) sequence, once the
    /// export has ended.
    #[must_use]
    pub fn finished(&self) -> Option<Result<SequenceSummary, String>> {
        let results = self.finished_all()?;
        Some(
            results
                .into_iter()
                .next()
                .unwrap_or_else(|| Err("nothing exported".to_owned())),
        )
    }

    /// Every sequence's result, in the order given, once the export has ended.
    #[must_use]
    pub fn finished_all(&self) -> Option<Vec<Result<SequenceSummary, String>>> {
        self.outcome.lock().ok()?.clone()
    }
}

/// An export's error as the window says it: the command line's `--force` is the
/// window's "replace" box.
fn in_window_words(error: &ExportError) -> String {
    match error {
        ExportError::Staging(StagingError::Exists(path)) => format!(
            "{}: labels exist already; tick \"replace\" to replace them",
            path.display()
        ),
        ExportError::Staging(StagingError::AppearedDuringRun(path)) => format!(
            "{}: appeared while this export was writing; nothing was replaced (tick \"replace\" to replace it)",
            path.display()
        ),
        ExportError::Staging(StagingError::NotKpaOutput(path)) => format!(
            "{}: exists and is not a kpa labels folder (it has no {}); kpa replaces only its own outputs",
            path.display(),
            crate::export::staging::OUTPUT_MARKER
        ),
        other => other.to_string(),
    }
}

/// ICP's outcome in one frame, for the drift plot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriftSample {
    /// Frame index.
    pub frame: usize,
    /// ICP fitness of the first object, 0..1 (none when ICP gave no answer).
    pub fitness: Option<f64>,
    /// Size of the pose correction applied, millimetres (none when the frame keeps its
    /// pose because ICP failed or was flagged).
    pub correction_mm: Option<f64>,
    /// Whether the frame was flagged.
    pub flagged: bool,
}

/// The drift analysis: ICP on every frame the export labels, as the export labels them
/// (its labelling run, warm starts included), in parallel.
#[derive(Debug)]
pub struct DriftJob {
    done: Arc<AtomicUsize>,
    total: usize,
    cancel: Arc<AtomicBool>,
    samples: Outcome<Vec<DriftSample>>,
    /// The document revision analysed.
    pub revision: u64,
}

impl DriftJob {
    /// Starts the analysis of `sequence` with `scene`'s objects.
    #[must_use]
    pub fn start(
        sequence: Arc<Sequence>,
        scene: LabellingScene,
        revision: u64,
        ctx: egui::Context,
    ) -> Self {
        let frames: Vec<usize> = select_frames(&sequence, 1).frames;
        let total = frames.len();
        let done = Arc::new(AtomicUsize::new(0));
        let cancel = Arc::new(AtomicBool::new(false));
        let samples = Arc::new(Mutex::new(None));
        let (d, c, s) = (Arc::clone(&done), Arc::clone(&cancel), Arc::clone(&samples));
        std::thread::spawn(move || {
            let mut out = Vec::with_capacity(frames.len());
            // Whole runs at a time, so that each frame is labelled as the export labels it.
            for chunk in frames.chunks(4 * WARM_RUN_FRAMES) {
                if c.load(Ordering::Relaxed) {
                    return;
                }
                let outcomes = label_frames(&sequence, &scene, chunk, RefineMethod::Icp);
                out.extend(
                    chunk
                        .iter()
                        .zip(outcomes)
                        .map(|(&frame, o)| drift_sample(frame, &o)),
                );
                d.fetch_add(chunk.len(), Ordering::Relaxed);
                ctx.request_repaint();
            }
            if let Ok(mut slot) = s.lock() {
                *slot = Some(out);
            }
            ctx.request_repaint();
        });
        Self {
            done,
            total,
            cancel,
            samples,
            revision,
        }
    }

    /// Fraction done, 0..1.
    #[must_use]
    pub fn fraction(&self) -> f32 {
        if self.total == 0 {
            1.0
        } else {
            self.done.load(Ordering::Relaxed) as f32 / self.total as f32
        }
    }

    /// The samples, once done.
    #[must_use]
    pub fn samples(&self) -> Option<Vec<DriftSample>> {
        self.samples.lock().ok()?.clone()
    }
}

impl Drop for DriftJob {
    fn drop(&mut self) {
        self.cancel.store(true, Ordering::Relaxed);
    }
}

/// What ICP did to the first object of `frame`; a frame that could not be labelled counts
/// as flagged.
fn drift_sample(frame: usize, outcome: &FrameOutcome) -> DriftSample {
    let mut sample = DriftSample {
        frame,
        fitness: None,
        correction_mm: None,
        flagged: true,
    };
    let FrameOutcome::Labelled(labels) = outcome else {
        return sample;
    };
    if let Some(first) = labels.objects.first() {
        sample.flagged = !first.flags.is_empty();
        if let Some(icp) = first.icp {
            sample.fitness = Some(icp.fitness);
            if first.corrected_world_from_camera.is_some() {
                sample.correction_mm = Some(icp.estimated_from_true.translation.length() * 1e3);
            }
        }
    }
    sample
}

/// A review running in the background.
#[derive(Debug)]
pub struct ReviewJob {
    /// The reference file.
    pub reference: PathBuf,
    outcome: Outcome<Result<Arc<Review>, String>>,
}

impl ReviewJob {
    /// Starts reviewing the labels of `sequence` against `reference`.
    #[must_use]
    pub fn start(sequence: PathBuf, reference: PathBuf, ctx: egui::Context) -> Self {
        let outcome = Arc::new(Mutex::new(None));
        let slot = Arc::clone(&outcome);
        let file = reference.clone();
        std::thread::spawn(move || {
            let result = review(&sequence, &file, PipelineParams::default())
                .map(Arc::new)
                .map_err(|e| e.to_string());
            if let Ok(mut s) = slot.lock() {
                *s = Some(result);
            }
            ctx.request_repaint();
        });
        Self { reference, outcome }
    }

    /// The result, once done.
    #[must_use]
    pub fn finished(&self) -> Option<Result<Arc<Review>, String>> {
        self.outcome.lock().ok()?.clone()
    }
}

/// `kpa reconstruct` for a sequence that has no reconstruction, in the background: the
/// same run as the command line's, writing into the sequence folder.
#[derive(Debug)]
pub struct ReconstructJob {
    /// The sequence.
    pub root: PathBuf,
    /// Whether it tracks the camera (the sequence has no trajectory).
    pub tracking: bool,
    done: Arc<AtomicUsize>,
    total: usize,
    cancel: Arc<AtomicBool>,
    outcome: Outcome<Result<String, String>>,
}

impl ReconstructJob {
    /// Starts reconstructing `sequence` with the default options.
    #[must_use]
    pub fn start(sequence: Sequence, ctx: egui::Context) -> Self {
        let root = sequence.root.clone();
        let request = RunRequest {
            out: None,
            options: ReconstructOptions::default(),
            track: false,
            force: false,
        };
        let tracking = will_track(&sequence, &request);
        let total = sequence.frames.len();
        let done = Arc::new(AtomicUsize::new(0));
        let cancel = Arc::new(AtomicBool::new(false));
        let outcome = Arc::new(Mutex::new(None));
        let (d, c, slot) = (Arc::clone(&done), Arc::clone(&cancel), Arc::clone(&outcome));
        std::thread::spawn(move || {
            let repaint = ctx.clone();
            let result = run_reconstruction(&sequence, &request, |now, _| {
                d.store(now, Ordering::Relaxed);
                repaint.request_repaint();
                if c.load(Ordering::Relaxed) {
                    ControlFlow::Break(())
                } else {
                    ControlFlow::Continue(())
                }
            })
            .map(|report| describe(&report, total))
            .map_err(|e| e.to_string());
            if let Ok(mut s) = slot.lock() {
                *s = Some(result);
            }
            ctx.request_repaint();
        });
        Self {
            root,
            tracking,
            done,
            total,
            cancel,
            outcome,
        }
    }

    /// Frames done and frames in all.
    #[must_use]
    pub fn progress(&self) -> (usize, usize) {
        (self.done.load(Ordering::Relaxed), self.total)
    }

    /// Asks the run to stop; it writes nothing then.
    pub fn cancel(&self) {
        self.cancel.store(true, Ordering::Relaxed);
    }

    /// Whether cancelling was asked for.
    #[must_use]
    pub fn cancelling(&self) -> bool {
        self.cancel.load(Ordering::Relaxed)
    }

    /// What the run did in words, or why it failed, once it has ended.
    #[must_use]
    pub fn finished(&self) -> Option<Result<String, String>> {
        self.outcome.lock().ok()?.clone()
    }
}

/// A run's report in one line.
fn describe(report: &RunReport, frames: usize) -> String {
    let mut words = format!(
        "reconstructed {}: {} frames fused, {} triangles",
        report.mesh_path.display(),
        report.summary.fused_frames,
        report.triangles
    );
    if let Some((trajectory, path)) = &report.tracked {
        let _ = write!(
            words,
            "; tracked {} of {frames} frames into {}",
            trajectory.poses.len(),
            path.display()
        );
    }
    words
}
