//! Long work off the UI thread: the export (the headless run, with progress and cancel),
//! the drift analysis over all frames, and the review against a reference file. Each job
//! runs on its own thread and asks the window to repaint when something changed.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

use rayon::prelude::*;

use crate::export::run::{
    ExportError, ExportObserver, ExportOptions, SequenceSummary, export_sequences,
};
use crate::geometry::render::Renderer;
use crate::io::sequence::Sequence;
use crate::pipeline::{LabellingScene, PipelineParams, label_frame};
use crate::refine::RefineMethod;
use crate::review::{Review, review};

/// A job's result slot, filled once when it ends.
type Outcome<T> = Arc<Mutex<Option<T>>>;

/// An export running in the background.
#[derive(Debug)]
pub struct ExportJob {
    /// Progress counters and the cancel switch.
    pub observer: Arc<ExportObserver>,
    outcome: Outcome<Result<SequenceSummary, String>>,
}

impl ExportJob {
    /// Starts exporting `sequence` with `options`.
    #[must_use]
    pub fn start(sequence: PathBuf, mut options: ExportOptions, ctx: egui::Context) -> Self {
        let observer = Arc::new(ExportObserver::default());
        options.observer = Some(Arc::clone(&observer));
        options.quiet = true;
        let outcome = Arc::new(Mutex::new(None));
        let slot = Arc::clone(&outcome);
        std::thread::spawn(move || {
            let result = export_sequences(std::slice::from_ref(&sequence), &options)
                .pop()
                .map_or_else(
                    || Err("nothing exported".to_owned()),
                    |r| r.map_err(|e: ExportError| e.to_string()),
                );
            if let Ok(mut s) = slot.lock() {
                *s = Some(result);
            }
            ctx.request_repaint();
        });
        Self { observer, outcome }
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

    /// The result, once the export has ended.
    #[must_use]
    pub fn finished(&self) -> Option<Result<SequenceSummary, String>> {
        self.outcome.lock().ok()?.clone()
    }
}

/// ICP's outcome in one frame, for the drift plot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriftSample {
    /// Frame index.
    pub frame: usize,
    /// ICP fitness of the first object, 0..1.
    pub fitness: f64,
    /// Size of the pose correction ICP found, millimetres (0 when it failed).
    pub correction_mm: f64,
    /// Whether the frame was flagged.
    pub flagged: bool,
}

/// The drift analysis: ICP on every frame with a pose, in parallel.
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
        let frames: Vec<usize> = sequence.labelable_frames().map(|(i, _)| i).collect();
        let total = frames.len();
        let done = Arc::new(AtomicUsize::new(0));
        let cancel = Arc::new(AtomicBool::new(false));
        let samples = Arc::new(Mutex::new(None));
        let (d, c, s) = (Arc::clone(&done), Arc::clone(&cancel), Arc::clone(&samples));
        std::thread::spawn(move || {
            let mut out = Vec::with_capacity(frames.len());
            for chunk in frames.chunks(16) {
                if c.load(Ordering::Relaxed) {
                    return;
                }
                let part: Vec<DriftSample> = chunk
                    .par_iter()
                    .map_init(Renderer::new, |renderer, &frame| {
                        drift_sample(&sequence, &scene, renderer, frame)
                    })
                    .collect();
                out.extend(part);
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

fn drift_sample(
    sequence: &Sequence,
    scene: &LabellingScene,
    renderer: &mut Renderer,
    frame: usize,
) -> DriftSample {
    let mut sample = DriftSample {
        frame,
        fitness: 0.0,
        correction_mm: 0.0,
        flagged: true,
    };
    let (Some(pose), Ok(measured)) = (
        sequence.frames[frame].world_from_camera,
        sequence.load_depth(frame),
    ) else {
        return sample;
    };
    let results = label_frame(scene, renderer, &pose, Some(&measured), RefineMethod::Icp);
    if let Some(first) = results.first() {
        sample.flagged = !first.flags.is_empty();
        if let Some(icp) = first.icp {
            sample.fitness = icp.fitness;
            if first.corrected_world_from_camera.is_some() {
                sample.correction_mm = icp.estimated_from_true.translation.length() * 1e3;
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
