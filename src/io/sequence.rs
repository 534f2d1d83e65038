//! A recorded sequence as kpa sees it: discovery of what a folder holds (TUM RGB-D lists,
//! an ElasticFusion `.klg`, or 7-Scenes / 3DMatch frame files), the trajectory, the
//! intrinsics, the depth scale and the reconstruction, each with where it came from, and
//! every problem found on the way. Frames are decoded on demand.

use std::path::{Path, PathBuf};

use glam::DAffine3;
use serde::Serialize;

use crate::io::depth_png::{self, ImageFileError};
use crate::io::klg::{KLG_DEPTH_UNITS_PER_M, KlgError, KlgLog};
use crate::io::reconstruction::{ReconstructionError, find_reconstructions, read_reconstruction};
use crate::io::sequence_config::{Layout, SequenceConfig, SequenceConfigError};
use crate::io::tum_camera::TumCamera;
use crate::model::{DepthImage, Intrinsics, Location, Problem, Reconstruction, RgbImage};

mod intrinsics;
mod layouts;
mod poses;

use intrinsics::find_intrinsics;
pub use intrinsics::{ELASTIC_FUSION_DEFAULT_SOURCE, TUM_CAMERA_SOURCE_PREFIX};
pub use layouts::looks_like_sequence;
use layouts::{detect_layout, first_image_size, numbered_frames, open_klg, tum_frames};
use poses::attach_trajectory;

/// TUM RGB-D depth PNGs: 5000 units per metre.
pub const TUM_DEPTH_UNITS_PER_M: f64 = 5000.0;
/// 7-Scenes / 3DMatch depth PNGs: millimetres.
pub const FRAMES_DEPTH_UNITS_PER_M: f64 = 1000.0;
/// Default RGB ↔ depth association tolerance (associate.py).
pub const DEFAULT_RGB_DEPTH_MAX_DIFFERENCE_S: f64 = 0.02;
/// Default depth frame ↔ trajectory association tolerance.
pub const DEFAULT_TRAJECTORY_MAX_DIFFERENCE_S: f64 = 0.02;
/// 7-Scenes / 3DMatch frames carry no timestamps; kpa numbers them at this rate.
pub const FRAMES_LAYOUT_RATE_HZ: f64 = 30.0;
/// A median depth outside this range means the depth scale is wrong.
pub const PLAUSIBLE_MEDIAN_DEPTH_M: (f64, f64) = (0.1, 20.0);
/// Frames decoded to check the depth scale.
const DEPTH_SCALE_SAMPLE_FRAMES: usize = 5;
/// Individual problems listed per kind before the rest are only counted.
const PROBLEMS_LISTED_PER_KIND: usize = 10;

/// The sequence cannot be opened at all.
#[derive(Debug, thiserror::Error)]
pub enum SequenceError {
    /// `sequence.toml` is malformed.
    #[error(transparent)]
    Config(#[from] SequenceConfigError),
    /// The folder does not exist or is not a folder.
    #[error("{}: not a folder", .0.display())]
    NotAFolder(PathBuf),
    /// Nothing kpa can read is in the folder.
    #[error("{}: no recording found: expected rgb.txt and depth.txt (TUM RGB-D), a .klg log (ElasticFusion), or frame-XXXXXX.depth.png files (7-Scenes / 3DMatch)", .0.display())]
    NoRecording(PathBuf),
    /// A file the layout requires is unusable.
    #[error("{0}")]
    Required(String),
    /// The `.klg` log is not a log.
    #[error(transparent)]
    Klg(#[from] KlgError),
}

/// A frame's image could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum FrameError {
    /// An image file is missing, corrupt or of the wrong kind.
    #[error("frame {frame}: {source}")]
    Image {
        /// 0-based frame.
        frame: usize,
        /// The file's problem.
        source: ImageFileError,
    },
    /// The `.klg` frame is damaged.
    #[error(transparent)]
    Klg(#[from] KlgError),
    /// The image is not the size of the sequence.
    #[error("frame {frame}: {} is {width_px}×{height_px}, the sequence is {expected_width_px}×{expected_height_px}", path.display())]
    Size {
        /// 0-based frame.
        frame: usize,
        /// The file (or log).
        path: PathBuf,
        /// Found width.
        width_px: u32,
        /// Found height.
        height_px: u32,
        /// Sequence width.
        expected_width_px: u32,
        /// Sequence height.
        expected_height_px: u32,
    },
    /// The frame index is past the end.
    #[error("frame {0} does not exist")]
    NoSuchFrame(usize),
}

/// Where a frame's image is.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ImageSource {
    /// A file, relative to the sequence folder.
    File(PathBuf),
    /// Frame `n` of the sequence's `.klg` log.
    Klg(usize),
}

/// One RGB-D frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Depth timestamp, seconds (the frame's time).
    pub depth_timestamp_s: f64,
    /// RGB timestamp, seconds, when the frame has colour.
    pub rgb_timestamp_s: Option<f64>,
    /// The depth image.
    pub depth: ImageSource,
    /// The colour image.
    pub rgb: Option<ImageSource>,
    /// The trajectory pose associated with the depth image.
    pub world_from_camera: Option<DAffine3>,
    /// The camera's motion between the depth image's time and the colour image's, by the
    /// trajectory: a point in the depth image's camera frame seen from where the camera
    /// was when it took the colour image. The identity where both were taken at once or
    /// the trajectory has no pose at the colour image's time. A Kinect v1 takes them up to
    /// 15 ms apart (the TUM benchmark's lists), a few pixels of a hand-held sweep.
    pub colour_from_depth_camera: DAffine3,
    /// Why later steps must skip this frame, if they must.
    pub unusable: Option<FrameUnusable>,
}

/// Why a frame cannot be used, found while opening the sequence.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FrameUnusable {
    /// An image file the lists name does not exist.
    #[error("missing {}", .0.display())]
    MissingFile(PathBuf),
    /// Its depth image could not be decoded (found when sampling the depth scale).
    #[error("{0}")]
    UnreadableDepth(String),
}

/// A value with the place it came from, in words.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Sourced<T> {
    /// The value.
    pub value: T,
    /// Where it came from (a file, a default, `sequence.toml`).
    pub source: String,
}

/// How RGB and depth were paired (TUM layout).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AssociationSummary {
    /// Entries in `rgb.txt`.
    pub rgb_images: usize,
    /// Entries in `depth.txt`.
    pub depth_images: usize,
    /// Pairs made.
    pub pairs: usize,
    /// Tolerance used, seconds.
    pub max_difference_s: f64,
}

/// What the trajectory covers.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrajectorySummary {
    /// File, or a description of per-frame pose files.
    pub source: String,
    /// Poses read.
    pub poses: usize,
    /// Frames that got a pose.
    pub frames_with_pose: usize,
    /// All frames.
    pub frames: usize,
    /// Largest time between consecutive poses, seconds.
    pub largest_gap_s: f64,
    /// Seconds added to an image's timestamp to find its pose in the trajectory (the
    /// trajectory's clock minus the images'; `trajectory_offset_s`).
    pub offset_s: f64,
    /// The trajectory file, when the poses came from one.
    pub path: Option<PathBuf>,
    /// How far from an image's time (plus `offset_s`) a pose may lie, seconds.
    pub max_difference_s: f64,
}

/// Options that come from the command line rather than the folder.
#[derive(Debug, Clone, Default)]
pub struct OpenOptions {
    /// Use this trajectory file instead of the discovered one.
    pub trajectory: Option<PathBuf>,
    /// Use this trajectory clock offset instead of `sequence.toml`'s
    /// `trajectory_offset_s`, seconds.
    pub trajectory_offset_s: Option<f64>,
}

/// An opened sequence.
#[derive(Debug)]
pub struct Sequence {
    /// The folder.
    pub root: PathBuf,
    /// Its layout.
    pub layout: Layout,
    /// The frames, in time order.
    pub frames: Vec<Frame>,
    /// Camera intrinsics and image size.
    pub intrinsics: Sourced<Intrinsics>,
    /// What was wrong with the intrinsics the sequence asked for (an invalid or missing
    /// calibration file, invalid `[intrinsics]`): labels made with the fallback would be
    /// wrong, so the export refuses the sequence with these words.
    pub intrinsics_errors: Vec<Problem>,
    /// Raw depth units per metre.
    pub depth_units_per_m: Sourced<f64>,
    /// Median depth of a few sampled frames, metres.
    pub median_depth_m: Option<f64>,
    /// RGB ↔ depth pairing, for the TUM layout.
    pub association: Option<AssociationSummary>,
    /// The trajectory, if one was found.
    pub trajectory: Option<TrajectorySummary>,
    /// The chosen reconstruction file and why it was chosen.
    pub reconstruction: Option<Sourced<PathBuf>>,
    /// Everything that was wrong or assumed.
    pub problems: Vec<Problem>,
    klg: Option<KlgLog>,
}

/// A frame's decoding error as a problem located at the frame (the words without their
/// own "frame N:" prefix, which the location gives).
fn frame_problem(frame: usize, error: &FrameError) -> Problem {
    let words = error.to_string();
    let prefix = format!("frame {frame}: ");
    let message = words.strip_prefix(&prefix).unwrap_or(&words).to_owned();
    Problem::error(None, Some(Location::Frame(frame)), message)
}

fn file_problem(path: &Path, message: impl Into<String>) -> Problem {
    Problem::error(Some(path.to_owned()), None, message)
}

impl Sequence {
    /// Opens a sequence folder: finds its frames, trajectory, intrinsics, depth scale and
    /// reconstruction. Fails only when there is no usable recording; everything else is a
    /// [`Problem`] in `problems`.
    pub fn open(root: &Path, options: &OpenOptions) -> Result<Self, SequenceError> {
        if !root.is_dir() {
            return Err(SequenceError::NotAFolder(root.to_owned()));
        }
        let config = SequenceConfig::read_in(root)?.unwrap_or_default();
        let layout = match config.layout {
            Some(layout) => layout,
            None => {
                detect_layout(root).ok_or_else(|| SequenceError::NoRecording(root.to_owned()))?
            }
        };
        let mut problems = Vec::new();
        let mut association = None;
        let mut klg = None;
        let mut tum_camera = None;
        let (mut frames, default_units, size) = match layout {
            Layout::Tum => {
                let (frames, summary) = tum_frames(root, &config, &mut problems)?;
                association = Some(summary);
                tum_camera = ["depth.txt", "rgb.txt"].iter().find_map(|name| {
                    crate::io::read_text(&root.join(name))
                        .ok()
                        .and_then(|text| TumCamera::from_list_header(&text))
                });
                let size = first_image_size(root, &frames, &mut problems);
                (
                    frames,
                    Sourced {
                        value: TUM_DEPTH_UNITS_PER_M,
                        source: "TUM RGB-D default".to_owned(),
                    },
                    size,
                )
            }
            Layout::Frames => {
                let frames = numbered_frames(root, &mut problems);
                if frames.is_empty() {
                    return Err(SequenceError::NoRecording(root.to_owned()));
                }
                let size = first_image_size(root, &frames, &mut problems);
                (
                    frames,
                    Sourced {
                        value: FRAMES_DEPTH_UNITS_PER_M,
                        source: "7-Scenes / 3DMatch: millimetres".to_owned(),
                    },
                    size,
                )
            }
            Layout::Klg => {
                let log = open_klg(root, &config, &mut problems)?;
                let frames = (0..log.frames.len())
                    .map(|i| Frame {
                        depth_timestamp_s: log.frames[i].timestamp_s(),
                        rgb_timestamp_s: (log.frames[i].image_size > 0)
                            .then(|| log.frames[i].timestamp_s()),
                        depth: ImageSource::Klg(i),
                        rgb: (log.frames[i].image_size > 0).then_some(ImageSource::Klg(i)),
                        world_from_camera: None,
                        colour_from_depth_camera: DAffine3::IDENTITY,
                        unusable: None,
                    })
                    .collect();
                let size = Some((log.width_px, log.height_px));
                klg = Some(log);
                (
                    frames,
                    Sourced {
                        value: KLG_DEPTH_UNITS_PER_M,
                        source: "ElasticFusion .klg: millimetres".to_owned(),
                    },
                    size,
                )
            }
        };
        let (width_px, height_px) = size.unwrap_or((640, 480));
        if size.is_none() {
            problems.push(Problem::warning(
                None,
                None,
                "no image could be read to find the resolution; assumed 640×480",
            ));
        }
        let depth_units_per_m = match config.depth_units_per_m {
            Some(value) => Sourced {
                value,
                source: "sequence.toml".to_owned(),
            },
            None => default_units,
        };
        let before = problems.len();
        let intrinsics = find_intrinsics(
            root,
            &config,
            (width_px, height_px),
            tum_camera,
            &mut problems,
        );
        let intrinsics_errors: Vec<Problem> = problems[before..]
            .iter()
            .filter(|p| p.severity == crate::model::Severity::Error)
            .cloned()
            .collect();
        let trajectory = attach_trajectory(
            root,
            layout,
            &config,
            options,
            klg.as_ref(),
            &mut frames,
            &mut problems,
        );
        let reconstruction = choose_reconstruction(root, &config, &mut problems);
        let mut sequence = Self {
            root: root.to_owned(),
            layout,
            frames,
            intrinsics,
            intrinsics_errors,
            depth_units_per_m,
            median_depth_m: None,
            association,
            trajectory,
            reconstruction,
            problems,
            klg,
        };
        sequence.check_depth_scale();
        Ok(sequence)
    }

    /// The path of a file of the sequence, for messages and loading.
    #[must_use]
    pub fn path_of(&self, relative: &Path) -> PathBuf {
        self.root.join(relative)
    }

    /// Decodes frame `frame`'s depth, metres.
    pub fn load_depth(&self, frame: usize) -> Result<DepthImage, FrameError> {
        let entry = self
            .frames
            .get(frame)
            .ok_or(FrameError::NoSuchFrame(frame))?;
        let depth = match (&entry.depth, &self.klg) {
            (ImageSource::File(relative), _) => {
                let path = self.path_of(relative);
                let image = depth_png::read_depth_png(&path, self.depth_units_per_m.value)
                    .map_err(|source| FrameError::Image { frame, source })?;
                self.check_size(frame, &path, image.width_px, image.height_px)?;
                image
            }
            (ImageSource::Klg(index), Some(log)) => {
                let raw = log.read_depth_raw(*index)?;
                depth_png::depth_from_raw(
                    log.width_px,
                    log.height_px,
                    &raw,
                    self.depth_units_per_m.value,
                )
            }
            (ImageSource::Klg(_), None) => return Err(FrameError::NoSuchFrame(frame)),
        };
        Ok(depth)
    }

    /// Decodes frame `frame`'s colour; `Ok(None)` when the frame has none.
    pub fn load_rgb(&self, frame: usize) -> Result<Option<RgbImage>, FrameError> {
        let entry = self
            .frames
            .get(frame)
            .ok_or(FrameError::NoSuchFrame(frame))?;
        match (&entry.rgb, &self.klg) {
            (None, _) => Ok(None),
            (Some(ImageSource::File(relative)), _) => {
                let path = self.path_of(relative);
                let image = depth_png::read_rgb(&path)
                    .map_err(|source| FrameError::Image { frame, source })?;
                self.check_size(frame, &path, image.width_px, image.height_px)?;
                Ok(Some(image))
            }
            (Some(ImageSource::Klg(index)), Some(log)) => Ok(log.read_rgb(*index)?),
            (Some(ImageSource::Klg(_)), None) => Err(FrameError::NoSuchFrame(frame)),
        }
    }

    fn check_size(
        &self,
        frame: usize,
        path: &Path,
        width_px: u32,
        height_px: u32,
    ) -> Result<(), FrameError> {
        let k = &self.intrinsics.value;
        if (width_px, height_px) == (k.width_px, k.height_px) {
            Ok(())
        } else {
            Err(FrameError::Size {
                frame,
                path: path.to_owned(),
                width_px,
                height_px,
                expected_width_px: k.width_px,
                expected_height_px: k.height_px,
            })
        }
    }

    /// Reads the chosen reconstruction.
    #[must_use]
    pub fn load_reconstruction(
        &self,
    ) -> Option<Result<(Reconstruction, Vec<Problem>), ReconstructionError>> {
        self.reconstruction
            .as_ref()
            .map(|r| read_reconstruction(&r.value))
    }

    /// Decodes every frame and returns a problem for each that fails (a slow, complete
    /// check; opening only samples a few frames).
    #[must_use]
    pub fn verify_frames(&self) -> Vec<Problem> {
        let mut problems = Vec::new();
        for (index, frame) in self.frames.iter().enumerate() {
            if frame.unusable.is_some() {
                continue;
            }
            if let Err(e) = self.load_depth(index) {
                problems.push(frame_problem(index, &e));
            }
            if let Err(e) = self.load_rgb(index) {
                problems.push(frame_problem(index, &e));
            }
        }
        problems
    }

    /// Frames that later steps can use: not unusable and with a pose.
    pub fn labelable_frames(&self) -> impl Iterator<Item = (usize, &Frame)> {
        self.frames
            .iter()
            .enumerate()
            .filter(|(_, f)| f.unusable.is_none() && f.world_from_camera.is_some())
    }

    fn check_depth_scale(&mut self) {
        let usable: Vec<usize> = (0..self.frames.len())
            .filter(|&i| self.frames[i].unusable.is_none())
            .collect();
        if usable.is_empty() {
            return;
        }
        let samples = DEPTH_SCALE_SAMPLE_FRAMES.min(usable.len());
        let mut medians = Vec::new();
        for k in 0..samples {
            let frame = usable[k * usable.len() / samples];
            match self.load_depth(frame) {
                Ok(depth) => medians.extend(depth.median_valid_depth_m().map(f64::from)),
                Err(e) => {
                    self.problems.push(frame_problem(frame, &e));
                    self.frames[frame].unusable =
                        Some(FrameUnusable::UnreadableDepth(e.to_string()));
                }
            }
        }
        if medians.is_empty() {
            return;
        }
        medians.sort_by(f64::total_cmp);
        let median = medians[medians.len() / 2];
        self.median_depth_m = Some(median);
        let (low, high) = PLAUSIBLE_MEDIAN_DEPTH_M;
        if !(low..=high).contains(&median) {
            self.problems.push(Problem::warning(
                None,
                None,
                format!(
                    "depth scale looks wrong: with {} units per metre ({}) the median depth is {median:.3} m, outside {low}–{high} m; set depth_units_per_m in sequence.toml",
                    self.depth_units_per_m.value, self.depth_units_per_m.source
                ),
            ));
        }
    }
}

fn choose_reconstruction(
    root: &Path,
    config: &SequenceConfig,
    problems: &mut Vec<Problem>,
) -> Option<Sourced<PathBuf>> {
    if let Some(name) = &config.reconstruction {
        let path = root.join(name);
        if !path.is_file() {
            problems.push(file_problem(
                &path,
                "reconstruction named in sequence.toml does not exist",
            ));
            return None;
        }
        return Some(Sourced {
            value: path,
            source: "sequence.toml".to_owned(),
        });
    }
    let (candidates, header_problems) = find_reconstructions(root);
    problems.extend(header_problems);
    let Some(best) = candidates.first() else {
        problems.push(Problem::warning(
            None,
            None,
            "no reconstruction (.ply or .obj) in the folder",
        ));
        return None;
    };
    let source = if candidates.len() == 1 {
        "the only reconstruction in the folder".to_owned()
    } else {
        let others: Vec<String> = candidates[1..]
            .iter()
            .map(|c| {
                c.path
                    .file_name()
                    .unwrap_or_default()
                    .to_string_lossy()
                    .into_owned()
            })
            .collect();
        format!(
            "chosen over {} by the rule: meshes, then surfel maps, then point clouds; larger files first (set `reconstruction` in sequence.toml to choose)",
            others.join(", ")
        )
    };
    Some(Sourced {
        value: best.path.clone(),
        source,
    })
}
