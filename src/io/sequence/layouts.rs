//! Which layout a folder holds, and its frames: TUM RGB-D lists, 7-Scenes frame files,
//! an ElasticFusion log.

use std::path::{Path, PathBuf};

use glam::DAffine3;

use super::{
    AssociationSummary, DEFAULT_RGB_DEPTH_MAX_DIFFERENCE_S, FRAMES_LAYOUT_RATE_HZ, Frame,
    FrameUnusable, ImageSource, PROBLEMS_LISTED_PER_KIND, SequenceError,
};
use crate::io::klg::{KlgError, KlgLog};
use crate::io::sequence_config::{Layout, SequenceConfig};
use crate::io::tum_lists;
use crate::model::{Location, Problem};
/// Whether `folder` looks like a recording kpa reads (a layout it recognises, or a
/// `sequence.toml`), without reading it.
#[must_use]
pub fn looks_like_sequence(folder: &Path) -> bool {
    folder.join("sequence.toml").is_file() || detect_layout(folder).is_some()
}

pub(super) fn detect_layout(root: &Path) -> Option<Layout> {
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

pub(super) fn is_klg(name: &str) -> bool {
    Path::new(name)
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("klg"))
}

pub(super) fn file_names(root: &Path) -> Vec<String> {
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
pub(super) fn frame_number(name: &str, suffix: &str) -> Option<u64> {
    name.strip_prefix("frame-")?
        .strip_suffix(suffix)?
        .parse()
        .ok()
}

pub(super) fn tum_frames(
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

pub(super) fn numbered_frames(root: &Path, problems: &mut Vec<Problem>) -> Vec<Frame> {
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

pub(super) fn mark_missing_files(root: &Path, frames: &mut [Frame], problems: &mut Vec<Problem>) {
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
pub(super) const SIZE_CANDIDATE_FRAMES: usize = 10;

/// The image size of the first frame whose depth image header reads (one bad file does
/// not set the size of every good frame; the unreadable ones are reported).
pub(super) fn first_image_size(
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

pub(super) fn open_klg(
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
