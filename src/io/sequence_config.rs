//! `sequence.toml`: optional overrides of what kpa discovers in a sequence folder. Every
//! key is optional; unknown keys are an error (a typo must not be ignored silently).
//!
//! ```toml
//! layout = "tum"                      # "tum", "klg" or "frames" (7-Scenes / 3DMatch)
//! klg = "recording.klg"               # which log, when the folder has several
//! trajectory = "groundtruth.txt"      # relative to the folder
//! reconstruction = "mesh.ply"
//! depth_units_per_m = 5000.0          # raw depth units per metre
//! rgb_depth_max_difference_s = 0.02   # RGB ↔ depth association (associate.py)
//! rgb_depth_offset_s = 0.0            # added to depth timestamps before association
//! trajectory_max_difference_s = 0.02  # depth frame ↔ trajectory pose association
//! trajectory_offset_s = 0.0           # added to image timestamps to find their poses
//! width_px = 640                      # .klg resolution (not stored in the log)
//! height_px = 480
//! intrinsics_file = "calibration.txt" # ElasticFusion `fx fy cx cy` or a 3×3 matrix
//! [intrinsics]                        # or the numbers themselves, pixels
//! fx = 528.0
//! fy = 528.0
//! cx = 320.0
//! cy = 240.0
//! ```

use std::path::{Path, PathBuf};

use serde::Deserialize;

/// Name of the override file in a sequence folder.
pub const SEQUENCE_CONFIG_FILE: &str = "sequence.toml";

/// Which folder layout a sequence uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Layout {
    /// TUM RGB-D: `rgb.txt`, `depth.txt`.
    Tum,
    /// An ElasticFusion `.klg` log.
    Klg,
    /// 7-Scenes / 3DMatch `frame-XXXXXX.*` files.
    Frames,
}

/// Intrinsics given as numbers, pixels.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IntrinsicsOverride {
    /// Focal length x.
    pub fx: f64,
    /// Focal length y.
    pub fy: f64,
    /// Principal point x.
    pub cx: f64,
    /// Principal point y.
    pub cy: f64,
}

/// The contents of `sequence.toml`.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SequenceConfig {
    /// Folder layout.
    pub layout: Option<Layout>,
    /// The `.klg` log to use.
    pub klg: Option<PathBuf>,
    /// Trajectory file.
    pub trajectory: Option<PathBuf>,
    /// Reconstruction file.
    pub reconstruction: Option<PathBuf>,
    /// Raw depth units per metre.
    pub depth_units_per_m: Option<f64>,
    /// RGB ↔ depth association tolerance, seconds.
    pub rgb_depth_max_difference_s: Option<f64>,
    /// Offset added to depth timestamps before association, seconds.
    pub rgb_depth_offset_s: Option<f64>,
    /// Depth frame ↔ trajectory association tolerance, seconds.
    pub trajectory_max_difference_s: Option<f64>,
    /// Added to an image's timestamp to find its pose in the trajectory, seconds: the
    /// trajectory's clock minus the images' (`kpa info` estimates it).
    pub trajectory_offset_s: Option<f64>,
    /// Image width for `.klg` logs.
    pub width_px: Option<u32>,
    /// Image height for `.klg` logs.
    pub height_px: Option<u32>,
    /// Intrinsics file.
    pub intrinsics_file: Option<PathBuf>,
    /// Intrinsics as numbers.
    pub intrinsics: Option<IntrinsicsOverride>,
}

/// `sequence.toml` is malformed.
#[derive(Debug, thiserror::Error)]
pub enum SequenceConfigError {
    /// Unreadable.
    #[error(transparent)]
    File(#[from] crate::io::FileError),
    /// Not valid TOML or not the documented keys.
    #[error("{}, line {line}: {message}", path.display())]
    Invalid {
        /// The file.
        path: PathBuf,
        /// 1-based line of the problem.
        line: usize,
        /// What the parser said.
        message: String,
    },
}

impl SequenceConfig {
    /// Reads `folder/sequence.toml`; `Ok(None)` when there is none.
    pub fn read_in(folder: &Path) -> Result<Option<Self>, SequenceConfigError> {
        let path = folder.join(SEQUENCE_CONFIG_FILE);
        if !path.exists() {
            return Ok(None);
        }
        let text = crate::io::read_text(&path)?;
        Self::parse(&path, &text).map(Some)
    }

    /// Parses the text of a config file named `path`.
    pub fn parse(path: &Path, text: &str) -> Result<Self, SequenceConfigError> {
        let config: Self = toml::from_str(text).map_err(|e| {
            let line = e.span().map_or(1, |span| {
                text[..span.start.min(text.len())].matches('\n').count() + 1
            });
            SequenceConfigError::Invalid {
                path: path.to_owned(),
                line,
                message: e.message().to_owned(),
            }
        })?;
        let positive = |value: Option<f64>, key: &str| match value {
            Some(v) if !(v.is_finite() && v > 0.0) => Err(SequenceConfigError::Invalid {
                path: path.to_owned(),
                line: line_of_key(text, key),
                message: format!("{key} must be a positive number, found {v}"),
            }),
            _ => Ok(()),
        };
        positive(config.depth_units_per_m, "depth_units_per_m")?;
        positive(
            config.rgb_depth_max_difference_s,
            "rgb_depth_max_difference_s",
        )?;
        positive(
            config.trajectory_max_difference_s,
            "trajectory_max_difference_s",
        )?;
        if let Some(v) = config.trajectory_offset_s.filter(|v| !v.is_finite()) {
            return Err(SequenceConfigError::Invalid {
                path: path.to_owned(),
                line: line_of_key(text, "trajectory_offset_s"),
                message: format!("trajectory_offset_s must be a number of seconds, found {v}"),
            });
        }
        Ok(config)
    }
}

fn line_of_key(text: &str, key: &str) -> usize {
    text.lines()
        .position(|l| l.trim_start().starts_with(key))
        .map_or(1, |i| i + 1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_typo_is_an_error_with_its_line() {
        let error = SequenceConfig::parse(
            Path::new("sequence.toml"),
            "layout = \"tum\"\ndepth_unit_per_m = 1000\n",
        )
        .unwrap_err();
        let text = error.to_string();
        assert!(text.contains("line 2"), "{text}");
        assert!(text.contains("depth_unit_per_m"), "{text}");
    }

    #[test]
    fn all_keys_parse() {
        let config = SequenceConfig::parse(
            Path::new("sequence.toml"),
            "layout = \"klg\"\nwidth_px = 320\nheight_px = 240\ndepth_units_per_m = 1000\n[intrinsics]\nfx = 1\nfy = 2\ncx = 3\ncy = 4\n",
        )
        .unwrap();
        assert_eq!(config.layout, Some(Layout::Klg));
        assert!((config.intrinsics.unwrap().cy - 4.0).abs() < 1e-12);
    }
}
