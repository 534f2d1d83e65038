//! The sequence's camera: where its intrinsics come from, and whether they are usable.

use std::path::{Path, PathBuf};

use super::{Sequence, Sourced, file_problem};
use crate::io::sequence_config::SequenceConfig;
use crate::io::tum_camera::TumCamera;
use crate::io::{calibration, pose_matrix};
use crate::model::{Intrinsics, Problem};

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

/// The sequence's intrinsics: `sequence.toml`'s, a calibration file's, the TUM
/// benchmark's published ones for the camera its lists name, or ElasticFusion's defaults.
pub(super) fn find_intrinsics(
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
pub(super) fn implausible(k: &Intrinsics) -> Option<String> {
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
