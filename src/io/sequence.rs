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
use crate::io::trajectory::{Trajectory, read_tum_trajectory};
use crate::io::tum_camera::TumCamera;
use crate::io::{calibration, pose_matrix, tum_lists};
use crate::model::{DepthImage, Intrinsics, Location, Problem, Reconstruction, RgbImage};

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

/// Whether `folder` looks like a recording kpa reads (a layout it recognises, or a
/// `sequence.toml`), without reading it.
#[must_use]
pub fn looks_like_sequence(folder: &Path) -> bool {
    folder.join("sequence.toml").is_file() || detect_layout(folder).is_some()
}

fn detect_layout(root: &Path) -> Option<Layout> {
    if root.join("depth.txt").is_file() || root.join("rgb.txt").is_file() {
        return Some(Layout::Tum);
    }
    let names = file_names(root);
    if names.iter().any(|n| is_klg(n)) {
        return Some(Layout::Klg);
    }
    if names
        .iter()
        .any(|n| frame_number(n, ".depth.png").is_some())
    {
        return Some(Layout::Frames);
    }
    None
}

fn is_klg(name: &str) -> bool {
    Path::new(name)
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("klg"))
}

fn file_names(root: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(root)
        .map(|entries| {
            entries
                .filter_map(Result::ok)
                .filter(|e| e.path().is_file())
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .collect()
        })
        .unwrap_or_default();
    names.sort();
    names
}

/// `frame-000012.depth.png` → 12.
fn frame_number(name: &str, suffix: &str) -> Option<u64> {
    name.strip_prefix("frame-")?
        .strip_suffix(suffix)?
        .parse()
        .ok()
}

fn tum_frames(
    root: &Path,
    config: &SequenceConfig,
    problems: &mut Vec<Problem>,
) -> Result<(Vec<Frame>, AssociationSummary), SequenceError> {
    let depth_path = root.join("depth.txt");
    let (depth_list, depth_problems) = tum_lists::read_image_list(&depth_path)
        .map_err(|e| SequenceError::Required(format!("{e} (the TUM layout needs depth.txt)")))?;
    problems.extend(depth_problems);
    let rgb_path = root.join("rgb.txt");
    let rgb_list = if rgb_path.is_file() {
        match tum_lists::read_image_list(&rgb_path) {
            Ok((list, rgb_problems)) => {
                problems.extend(rgb_problems);
                Some(list)
            }
            Err(e) => {
                problems.push(Problem::error(
                    Some(rgb_path.clone()),
                    None,
                    format!("{e}; frames have no colour"),
                ));
                None
            }
        }
    } else {
        problems.push(Problem::warning(
            Some(rgb_path.clone()),
            None,
            "no rgb.txt: frames have depth only",
        ));
        None
    };
    let max_difference_s = config
        .rgb_depth_max_difference_s
        .unwrap_or(DEFAULT_RGB_DEPTH_MAX_DIFFERENCE_S);
    let offset_s = config.rgb_depth_offset_s.unwrap_or(0.0);
    let mut frames: Vec<Frame> = match &rgb_list {
        Some(rgb_list) => {
            let rgb_s: Vec<f64> = rgb_list.iter().map(|i| i.timestamp_s).collect();
            let depth_s: Vec<f64> = depth_list.iter().map(|i| i.timestamp_s).collect();
            let pairs = tum_lists::associate(&rgb_s, &depth_s, offset_s, max_difference_s);
            let unpaired_depth = depth_list.len() - pairs.len();
            let unpaired_rgb = rgb_list.len() - pairs.len();
            if unpaired_depth > 0 || unpaired_rgb > 0 {
                problems.push(Problem::warning(
                    None,
                    None,
                    format!(
                        "{unpaired_depth} depth and {unpaired_rgb} RGB images have no partner within {max_difference_s} s and are left out"
                    ),
                ));
            }
            pairs
                .into_iter()
                .map(|(r, d)| Frame {
                    depth_timestamp_s: depth_list[d].timestamp_s,
                    rgb_timestamp_s: Some(rgb_list[r].timestamp_s),
                    depth: ImageSource::File(depth_list[d].relative_path.clone()),
                    rgb: Some(ImageSource::File(rgb_list[r].relative_path.clone())),
                    world_from_camera: None,
                    colour_from_depth_camera: DAffine3::IDENTITY,
                    unusable: None,
                })
                .collect()
        }
        None => depth_list
            .iter()
            .map(|d| Frame {
                depth_timestamp_s: d.timestamp_s,
                rgb_timestamp_s: None,
                depth: ImageSource::File(d.relative_path.clone()),
                rgb: None,
                world_from_camera: None,
                colour_from_depth_camera: DAffine3::IDENTITY,
                unusable: None,
            })
            .collect(),
    };
    frames.sort_by(|a, b| a.depth_timestamp_s.total_cmp(&b.depth_timestamp_s));
    if frames.is_empty() {
        return Err(SequenceError::Required(format!(
            "{}: no frames: depth.txt lists {} images, none paired with an RGB image",
            root.display(),
            depth_list.len()
        )));
    }
    mark_missing_files(root, &mut frames, problems);
    let summary = AssociationSummary {
        rgb_images: rgb_list.as_ref().map_or(0, Vec::len),
        depth_images: depth_list.len(),
        pairs: frames.len(),
        max_difference_s,
    };
    Ok((frames, summary))
}

fn numbered_frames(root: &Path, problems: &mut Vec<Problem>) -> Vec<Frame> {
    let names = file_names(root);
    let mut numbers: Vec<(u64, String)> = names
        .iter()
        .filter_map(|n| frame_number(n, ".depth.png").map(|k| (k, n.clone())))
        .collect();
    numbers.sort();
    let mut frames: Vec<Frame> = numbers
        .into_iter()
        .map(|(number, depth_name)| {
            let rgb = [".color.png", ".color.jpg"]
                .iter()
                .map(|suffix| format!("frame-{number:06}{suffix}"))
                .find(|name| root.join(name).is_file())
                .unwrap_or_else(|| format!("frame-{number:06}.color.png"));
            Frame {
                depth_timestamp_s: number as f64 / FRAMES_LAYOUT_RATE_HZ,
                rgb_timestamp_s: Some(number as f64 / FRAMES_LAYOUT_RATE_HZ),
                depth: ImageSource::File(PathBuf::from(depth_name)),
                rgb: Some(ImageSource::File(PathBuf::from(rgb))),
                world_from_camera: None,
                colour_from_depth_camera: DAffine3::IDENTITY,
                unusable: None,
            }
        })
        .collect();
    mark_missing_files(root, &mut frames, problems);
    frames
}

fn mark_missing_files(root: &Path, frames: &mut [Frame], problems: &mut Vec<Problem>) {
    let mut missing = 0usize;
    for (index, frame) in frames.iter_mut().enumerate() {
        for source in [Some(&frame.depth), frame.rgb.as_ref()]
            .into_iter()
            .flatten()
        {
            if let ImageSource::File(relative) = source {
                let path = root.join(relative);
                if !path.is_file() {
                    missing += 1;
                    if missing <= PROBLEMS_LISTED_PER_KIND {
                        problems.push(Problem::error(
                            Some(path.clone()),
                            Some(Location::Frame(index)),
                            "image file is missing; frame skipped",
                        ));
                    }
                    frame.unusable = Some(FrameUnusable::MissingFile(path.clone()));
                }
            }
        }
    }
    if missing > PROBLEMS_LISTED_PER_KIND {
        problems.push(Problem::error(
            None,
            None,
            format!(
                "{missing} image files are missing in all ({} more not listed)",
                missing - PROBLEMS_LISTED_PER_KIND
            ),
        ));
    }
}

/// Frames tried for the image size before giving up.
const SIZE_CANDIDATE_FRAMES: usize = 10;

/// The image size of the first frame whose depth image header reads (one bad file does
/// not set the size of every good frame; the unreadable ones are reported).
fn first_image_size(
    root: &Path,
    frames: &[Frame],
    problems: &mut Vec<Problem>,
) -> Option<(u32, u32)> {
    let mut rgb_fallback = None;
    for frame in frames
        .iter()
        .filter(|f| f.unusable.is_none())
        .take(SIZE_CANDIDATE_FRAMES)
    {
        let ImageSource::File(depth) = &frame.depth else {
            return None;
        };
        let depth_path = root.join(depth);
        let rgb_size = match &frame.rgb {
            Some(ImageSource::File(rgb)) => image::image_dimensions(root.join(rgb)).ok(),
            _ => None,
        };
        match image::image_dimensions(&depth_path) {
            Ok(d) => {
                if let Some(c) = rgb_size
                    && c != d
                {
                    problems.push(Problem::warning(
                        None,
                        None,
                        format!("depth images are {}×{} but RGB images {}×{}; kpa assumes registered images of one size", d.0, d.1, c.0, c.1),
                    ));
                }
                return Some(d);
            }
            Err(e) => {
                problems.push(Problem::error(
                    Some(depth_path),
                    None,
                    format!("cannot read image size: {e}"),
                ));
                rgb_fallback = rgb_fallback.or(rgb_size);
            }
        }
    }
    rgb_fallback
}

fn open_klg(
    root: &Path,
    config: &SequenceConfig,
    problems: &mut Vec<Problem>,
) -> Result<KlgLog, SequenceError> {
    let path = if let Some(name) = &config.klg {
        root.join(name)
    } else {
        let logs: Vec<String> = file_names(root).into_iter().filter(|n| is_klg(n)).collect();
        let first = logs
            .first()
            .ok_or_else(|| SequenceError::NoRecording(root.to_owned()))?;
        if logs.len() > 1 {
            problems.push(Problem::warning(
                None,
                None,
                format!("{} .klg logs in the folder ({}); using {first} (set `klg` in sequence.toml to choose)", logs.len(), logs.join(", ")),
            ));
        }
        root.join(first)
    };
    let (width_px, height_px) = match (config.width_px, config.height_px) {
        (Some(w), Some(h)) => (w, h),
        _ => {
            if let Some(size) = KlgLog::jpeg_resolution(&path) {
                size
            } else {
                problems.push(Problem::warning(
                    Some(path.clone()),
                    None,
                    "resolution not stored in the log: assumed 640×480 (ElasticFusion's); set width_px and height_px in sequence.toml otherwise",
                ));
                (640, 480)
            }
        }
    };
    crate::model::camera::check_image_size(width_px, height_px).map_err(|message| {
        crate::io::klg::KlgError::NotALog {
            path: path.clone(),
            message: format!("{message} (width_px, height_px in sequence.toml)"),
        }
    })?;
    let mut log = KlgLog::open(&path, width_px, height_px)?;
    if let Some(damage) = log.damage.take() {
        let (frame, offset) = match &damage {
            KlgError::Damaged { frame, offset, .. } => (*frame, *offset),
            _ => (log.frames.len(), 0),
        };
        problems.push(Problem::error(
            Some(path.clone()),
            Some(Location::ByteOffset(offset)),
            format!(
                "log damaged at frame {frame}: {damage}; the {} frames before it are usable",
                log.frames.len()
            ),
        ));
    }
    if log.frames.is_empty() {
        return Err(SequenceError::Required(format!(
            "{}: the log holds no whole frame",
            path.display()
        )));
    }
    Ok(log)
}

/// The sequence's intrinsics: `sequence.toml`'s, a calibration file's, the TUM
/// benchmark's published ones for the camera its lists name, or ElasticFusion's defaults.
/// The intrinsics' source when no calibration was found: ElasticFusion's defaults.
pub const ELASTIC_FUSION_DEFAULT_SOURCE: &str = "ElasticFusion default (no calibration file)";

/// How the intrinsics' source begins when they are a TUM camera's published ones.
pub const TUM_CAMERA_SOURCE_PREFIX: &str = "TUM RGB-D ";

impl Sequence {
    /// Whether the intrinsics are published ones for 640×480 (ElasticFusion's defaults or
    /// a TUM camera's) while the images have another size: projections with them are
    /// wrong.
    #[must_use]
    pub fn intrinsics_assumed_for_another_size(&self) -> bool {
        let source = &self.intrinsics.source;
        let k = &self.intrinsics.value;
        (source == ELASTIC_FUSION_DEFAULT_SOURCE || source.starts_with(TUM_CAMERA_SOURCE_PREFIX))
            && (k.width_px, k.height_px) != (640, 480)
    }
}

fn find_intrinsics(
    root: &Path,
    config: &SequenceConfig,
    (width_px, height_px): (u32, u32),
    tum_camera: Option<TumCamera>,
    problems: &mut Vec<Problem>,
) -> Sourced<Intrinsics> {
    if let Some(k) = config.intrinsics {
        let intrinsics = Intrinsics {
            fx_px: k.fx,
            fy_px: k.fy,
            cx_px: k.cx,
            cy_px: k.cy,
            width_px,
            height_px,
        };
        match intrinsics.validate() {
            Ok(()) => {
                return Sourced {
                    value: intrinsics,
                    source: "sequence.toml [intrinsics]".to_owned(),
                };
            }
            Err(message) => problems.push(file_problem(
                &root.join("sequence.toml"),
                format!("[intrinsics]: {message}"),
            )),
        }
    }
    let candidates: Vec<PathBuf> = match &config.intrinsics_file {
        Some(name) => vec![root.join(name)],
        None => [
            "calibration.txt",
            "camera-intrinsics.txt",
            "intrinsics.K.txt",
        ]
        .iter()
        .map(|n| root.join(n))
        .filter(|p| p.is_file())
        .collect(),
    };
    for path in candidates {
        // One line of 4 or 6 numbers is ElasticFusion's format; three rows a 3×3 matrix.
        let result = match crate::io::read_text(&path) {
            Ok(text) if crate::io::text_table::rows(&text).len() == 3 => {
                pose_matrix::read_intrinsics_matrix(&path, width_px, height_px).map(
                    |(k, warning)| {
                        if let Some(warning) = warning {
                            problems.push(Problem::warning(Some(path.clone()), None, warning));
                        }
                        k
                    },
                )
            }
            Ok(_) => calibration::read_calibration(&path, width_px, height_px),
            Err(e) => Err(e.into()),
        };
        match result {
            Ok(mut intrinsics) => {
                if (intrinsics.width_px, intrinsics.height_px) != (width_px, height_px) {
                    problems.push(Problem::warning(
                        Some(path.clone()),
                        None,
                        format!(
                            "calibration is for {}×{} but the images are {width_px}×{height_px}; using the images' size",
                            intrinsics.width_px, intrinsics.height_px
                        ),
                    ));
                    intrinsics.width_px = width_px;
                    intrinsics.height_px = height_px;
                }
                if let Some(warning) = implausible(&intrinsics) {
                    problems.push(Problem::warning(Some(path.clone()), None, warning));
                }
                return Sourced {
                    value: intrinsics,
                    source: path.display().to_string(),
                };
            }
            Err(e) => problems.push(file_problem(&path, e.to_string())),
        }
    }
    if let Some(camera) = tum_camera {
        let k = camera.intrinsics();
        problems.push(Problem::warning(
            None,
            None,
            format!(
                "no calibration file: the TUM lists name the benchmark's {} camera, so its published intrinsics are used (fx = {}, fy = {}, cx = {}, cy = {}; lens distortion not modelled)",
                camera.name(),
                k.fx_px,
                k.fy_px,
                k.cx_px,
                k.cy_px
            ),
        ));
        if (width_px, height_px) != (k.width_px, k.height_px) {
            problems.push(Problem::warning(
                None,
                None,
                format!("the TUM {} intrinsics are for 640×480, the images are {width_px}×{height_px}: projections will be wrong", camera.name()),
            ));
        }
        return Sourced {
            value: Intrinsics {
                width_px,
                height_px,
                ..k
            },
            source: format!(
                "{TUM_CAMERA_SOURCE_PREFIX}{}, named in the lists' header",
                camera.name()
            ),
        };
    }
    problems.push(Problem::warning(
        None,
        None,
        "no calibration found (calibration.txt, camera-intrinsics.txt, intrinsics.K.txt): using ElasticFusion's defaults fx = fy = 528, cx = 320, cy = 240",
    ));
    if (width_px, height_px) != (640, 480) {
        problems.push(Problem::warning(
            None,
            None,
            format!("ElasticFusion's default intrinsics are for 640×480, the images are {width_px}×{height_px}: projections will be wrong"),
        ));
    }
    Sourced {
        value: Intrinsics {
            width_px,
            height_px,
            ..Intrinsics::ELASTIC_FUSION_DEFAULT
        },
        source: ELASTIC_FUSION_DEFAULT_SOURCE.to_owned(),
    }
}

/// Why valid intrinsics are still implausible for their image size, if they are: a focal
/// length outside 0.2–20 image widths (fields of view beyond about 4°–136°), or a
/// principal point outside the image.
fn implausible(k: &Intrinsics) -> Option<String> {
    let (w, h) = (f64::from(k.width_px), f64::from(k.height_px));
    let focal_ok = |f: f64| (0.2 * w..=20.0 * w).contains(&f);
    if !focal_ok(k.fx_px) || !focal_ok(k.fy_px) {
        return Some(format!(
            "focal lengths fx {} fy {} px are implausible for {w}×{h} images (expected {:.0}–{:.0} px)",
            k.fx_px,
            k.fy_px,
            0.2 * w,
            20.0 * w
        ));
    }
    if !(0.0..=w).contains(&k.cx_px) || !(0.0..=h).contains(&k.cy_px) {
        return Some(format!(
            "principal point ({}, {}) px lies outside the {w}×{h} image",
            k.cx_px, k.cy_px
        ));
    }
    None
}

fn attach_trajectory(
    root: &Path,
    layout: Layout,
    config: &SequenceConfig,
    options: &OpenOptions,
    klg: Option<&KlgLog>,
    frames: &mut [Frame],
    problems: &mut Vec<Problem>,
) -> Option<TrajectorySummary> {
    let max_difference_s = config
        .trajectory_max_difference_s
        .unwrap_or(DEFAULT_TRAJECTORY_MAX_DIFFERENCE_S);
    let chosen = if let Some(path) = &options.trajectory {
        Some((path.clone(), "--trajectory".to_owned()))
    } else if let Some(name) = &config.trajectory {
        Some((root.join(name), "sequence.toml".to_owned()))
    } else {
        discovered_trajectory(root, klg, problems)
    };
    if chosen.is_none() && layout == Layout::Frames {
        return Some(per_frame_poses(root, frames, problems));
    }
    let Some((path, why)) = chosen else {
        problems.push(Problem::warning(
            None,
            None,
            "no trajectory found (*.freiburg, groundtruth.txt, or frame-XXXXXX.pose.txt): frames have no pose",
        ));
        return None;
    };
    let trajectory: Trajectory = match read_tum_trajectory(&path) {
        Ok(t) => t,
        Err(e) => {
            problems.push(file_problem(&path, format!("trajectory unusable: {e}")));
            return None;
        }
    };
    let rejected = trajectory.problems.len();
    problems.extend(
        trajectory
            .problems
            .iter()
            .take(PROBLEMS_LISTED_PER_KIND)
            .cloned(),
    );
    if rejected > PROBLEMS_LISTED_PER_KIND {
        problems.push(file_problem(
            &path,
            format!("{rejected} poses rejected in all"),
        ));
    }
    let rgb_depth_offset_s = config.rgb_depth_offset_s.unwrap_or(0.0);
    let offset_s = options
        .trajectory_offset_s
        .or(config.trajectory_offset_s)
        .unwrap_or(0.0);
    let mut without_pose = Vec::new();
    for (index, frame) in frames.iter_mut().enumerate() {
        frame.world_from_camera =
            trajectory.at(frame.depth_timestamp_s + offset_s, max_difference_s);
        // The trajectory runs on the depth images' clock plus `offset_s`
        // (`rgb_depth_offset_s` is added to the depth images' to pair them with the colour
        // images).
        frame.colour_from_depth_camera = frame
            .rgb_timestamp_s
            .map(|t| t - rgb_depth_offset_s)
            .filter(|t| (t - frame.depth_timestamp_s).abs() > 1e-9)
            .and_then(|t| trajectory.at(t + offset_s, max_difference_s))
            .zip(frame.world_from_camera)
            .map_or(
                DAffine3::IDENTITY,
                |(world_from_colour, world_from_depth)| {
                    world_from_colour.inverse() * world_from_depth
                },
            );
        if frame.world_from_camera.is_none() {
            without_pose.push(index);
        }
    }
    report_frames_without_pose(&without_pose, frames.len(), max_difference_s, problems);
    Some(TrajectorySummary {
        source: format!("{} ({why})", path.display()),
        poses: trajectory.poses.len(),
        frames_with_pose: frames.len() - without_pose.len(),
        frames: frames.len(),
        largest_gap_s: trajectory.largest_gap_s(),
        offset_s,
        path: Some(path),
        max_difference_s,
    })
}

/// `*.freiburg` (the reconstruction's own estimate; the log's namesake first) before
/// `groundtruth.txt`.
fn discovered_trajectory(
    root: &Path,
    klg: Option<&KlgLog>,
    problems: &mut Vec<Problem>,
) -> Option<(PathBuf, String)> {
    let names = file_names(root);
    let mut freiburg: Vec<&String> = names.iter().filter(|n| n.ends_with(".freiburg")).collect();
    if let Some(stem) = klg
        .and_then(|log| log.path().file_stem())
        .map(|s| s.to_string_lossy().into_owned())
    {
        freiburg.sort_by_key(|n| n.strip_suffix(".freiburg") != Some(stem.as_str()));
    }
    if let Some(first) = freiburg.first() {
        if freiburg.len() > 1 {
            problems.push(Problem::warning(
                None,
                None,
                format!("several .freiburg trajectories; using {first} (choose with --trajectory or sequence.toml)"),
            ));
        }
        let also = if names.iter().any(|n| n == "groundtruth.txt") {
            "; groundtruth.txt also present"
        } else {
            ""
        };
        return Some((
            root.join(first),
            format!("discovered: the reconstruction's estimate{also}"),
        ));
    }
    names
        .iter()
        .any(|n| n == "groundtruth.txt")
        .then(|| (root.join("groundtruth.txt"), "discovered".to_owned()))
}

fn per_frame_poses(
    root: &Path,
    frames: &mut [Frame],
    problems: &mut Vec<Problem>,
) -> TrajectorySummary {
    let mut without_pose = Vec::new();
    let mut listed = 0;
    for (index, frame) in frames.iter_mut().enumerate() {
        let ImageSource::File(depth) = &frame.depth else {
            continue;
        };
        let name = depth.to_string_lossy().replace(".depth.png", ".pose.txt");
        let path = root.join(name);
        match pose_matrix::read_pose_matrix(&path) {
            Ok(pose) => frame.world_from_camera = Some(pose),
            Err(e) => {
                without_pose.push(index);
                listed += 1;
                if listed <= PROBLEMS_LISTED_PER_KIND {
                    problems.push(Problem::error(
                        Some(path),
                        Some(Location::Frame(index)),
                        format!("pose rejected: {e}"),
                    ));
                }
            }
        }
    }
    report_frames_without_pose(&without_pose, frames.len(), 0.0, problems);
    let timestamps: Vec<f64> = frames
        .iter()
        .filter(|f| f.world_from_camera.is_some())
        .map(|f| f.depth_timestamp_s)
        .collect();
    TrajectorySummary {
        source: "frame-XXXXXX.pose.txt files".to_owned(),
        poses: timestamps.len(),
        frames_with_pose: timestamps.len(),
        frames: frames.len(),
        largest_gap_s: timestamps
            .windows(2)
            .map(|w| w[1] - w[0])
            .fold(0.0, f64::max),
        offset_s: 0.0,
        path: None,
        max_difference_s: 0.0,
    }
}

fn report_frames_without_pose(
    without_pose: &[usize],
    total: usize,
    max_difference_s: f64,
    problems: &mut Vec<Problem>,
) {
    if without_pose.is_empty() {
        return;
    }
    let shown: Vec<String> = without_pose
        .iter()
        .take(PROBLEMS_LISTED_PER_KIND)
        .map(ToString::to_string)
        .collect();
    let more = if without_pose.len() > shown.len() {
        ", …"
    } else {
        ""
    };
    let within = if max_difference_s > 0.0 {
        format!(" within {max_difference_s} s")
    } else {
        String::new()
    };
    problems.push(Problem::warning(
        None,
        None,
        format!(
            "{} of {total} frames have no pose{within} and will not be labelled (frames {}{more})",
            without_pose.len(),
            shown.join(", ")
        ),
    ));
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
