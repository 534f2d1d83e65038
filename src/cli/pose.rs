//! `kpa pose` and `kpa shape-model`: the pose estimator on detected keypoints, and shape
//! models from annotated instances.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context as _, bail};
use glam::DVec3;
use serde::Serialize;

use crate::io::class_schema::ClassLibrary;
use crate::model::Intrinsics;
use crate::pose::detections::read_detections;
use crate::pose::weak_perspective::FitParams;
use crate::pose::{ShapeModel, fit_full_perspective, fit_weak_perspective};

/// Arguments of `kpa pose`.
#[derive(Debug, Clone, clap::Args)]
pub struct PoseArgs {
    /// Shape model (`.json` or `.dat`).
    #[arg(long, value_name = "FILE")]
    pub model: PathBuf,
    /// COCO-style keypoints: a dataset's `annotations` or a results list, in the model's
    /// keypoint order; the third value of each keypoint is a confidence (or a COCO flag).
    #[arg(long, value_name = "FILE")]
    pub detections: PathBuf,
    /// Intrinsics `fx,fy,cx,cy` (pixels): a full perspective fit with metric translation.
    /// Without them (and without --calibration) the fit is weak perspective.
    #[arg(long, value_name = "FX,FY,CX,CY", value_parser = parse_intrinsics)]
    pub intrinsics: Option<[f64; 4]>,
    /// Intrinsics from an ElasticFusion calibration file or a 3×3 matrix file.
    #[arg(long, value_name = "FILE", conflicts_with = "intrinsics")]
    pub calibration: Option<PathBuf>,
    /// Tikhonov weight on the shape coefficients.
    #[arg(long, default_value_t = 1e-3)]
    pub shape_regularisation: f64,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

fn parse_intrinsics(text: &str) -> Result<[f64; 4], String> {
    let values: Vec<f64> = text
        .split(',')
        .map(|v| v.trim().parse::<f64>().map_err(|e| e.to_string()))
        .collect::<Result<_, _>>()?;
    let [fx, fy, cx, cy] =
        <[f64; 4]>::try_from(values).map_err(|_| "expected fx,fy,cx,cy".to_owned())?;
    if ![fx, fy, cx, cy].iter().all(|v| v.is_finite()) || fx <= 0.0 || fy <= 0.0 {
        return Err(format!(
            "fx,fy,cx,cy must be finite with positive focal lengths, found {fx},{fy},{cx},{cy}"
        ));
    }
    Ok([fx, fy, cx, cy])
}

/// The pose of one image.
#[derive(Debug, Clone, Serialize)]
pub struct ImagePose {
    /// COCO image id.
    pub image_id: u64,
    /// Rotation, model frame to camera frame, row-major 3×3.
    pub rotation: [[f64; 3]; 3],
    /// Translation, metres (full perspective only).
    pub translation_m: Option<[f64; 3]>,
    /// Scale and 2D translation in pixels (weak perspective only).
    pub weak_perspective: Option<WeakPerspective>,
    /// Shape coefficients.
    pub coefficients: Vec<f64>,
    /// Confidence-weighted RMS reprojection residual, pixels.
    pub residual_px: f64,
}

/// Weak perspective's scale and translation.
#[derive(Debug, Clone, Serialize)]
pub struct WeakPerspective {
    /// Pixels per metre.
    pub scale: f64,
    /// Pixels.
    pub translation_px: [f64; 2],
}

fn rows(m: &nalgebra::Matrix3<f64>) -> [[f64; 3]; 3] {
    std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)]))
}

/// Detections farther than this from the image origin are not pixels, pixels.
const MAX_PIXEL_COORDINATE: f64 = 1e6;

/// Says why a detection cannot be fitted, if it cannot: too few keypoints with weight, or
/// all of them at one pixel.
fn unfittable(detection: &crate::pose::detections::Detection) -> Option<String> {
    let weighted: Vec<&nalgebra::Vector2<f64>> = detection
        .pixels
        .iter()
        .zip(&detection.weights)
        .filter(|(_, w)| **w > 0.0)
        .map(|(p, _)| p)
        .collect();
    if weighted.len() < 4 {
        return Some(format!(
            "{} keypoints with a positive confidence; a pose needs at least 4",
            weighted.len()
        ));
    }
    let first = weighted[0];
    if weighted.iter().all(|p| (*p - first).norm() < 1e-6) {
        return Some("all keypoints are at one pixel".to_owned());
    }
    None
}

fn intrinsics_of(args: &PoseArgs) -> anyhow::Result<Option<Intrinsics>> {
    if let Some([fx_px, fy_px, cx_px, cy_px]) = args.intrinsics {
        return Ok(Some(Intrinsics {
            fx_px,
            fy_px,
            cx_px,
            cy_px,
            width_px: 1,
            height_px: 1,
        }));
    }
    let Some(path) = &args.calibration else {
        return Ok(None);
    };
    let text = crate::io::read_text(path)?;
    let k = if crate::io::text_table::rows(&text).len() == 3 {
        crate::io::pose_matrix::read_intrinsics_matrix(path, 1, 1)?.0
    } else {
        crate::io::calibration::read_calibration(path, 1, 1)?
    };
    Ok(Some(k))
}

/// Fits every detection.
pub fn run_pose(args: &PoseArgs) -> anyhow::Result<Vec<ImagePose>> {
    let model = ShapeModel::read(&args.model)?;
    if let Some(problem) = model.problem() {
        anyhow::bail!("{}: {problem}", args.model.display());
    }
    if !args.shape_regularisation.is_finite() || args.shape_regularisation < 0.0 {
        anyhow::bail!(
            "--shape-regularisation {} must be a finite number ≥ 0",
            args.shape_regularisation
        );
    }
    let detections = read_detections(&args.detections, model.mean_shape_m.len())?;
    for (i, d) in detections.iter().enumerate() {
        if let Some(p) = d
            .pixels
            .iter()
            .find(|p| !(p.x.is_finite() && p.y.is_finite()) || p.norm() > MAX_PIXEL_COORDINATE)
        {
            anyhow::bail!(
                "{}: annotation {i} (image {}): keypoint at ({}, {}) is not a pixel",
                args.detections.display(),
                d.image_id,
                p.x,
                p.y
            );
        }
        if let Some(why) = unfittable(d) {
            eprintln!("image {}: no pose: {why}", d.image_id);
        }
    }
    let intrinsics = intrinsics_of(args)?;
    let params = FitParams {
        shape_regularisation: args.shape_regularisation,
        ..FitParams::default()
    };
    Ok(detections
        .iter()
        .filter(|d| unfittable(d).is_none())
        .map(|d| {
            if let Some(k) = &intrinsics {
                let fit = fit_full_perspective(&model, &d.pixels, &d.weights, k, &params);
                ImagePose {
                    image_id: d.image_id,
                    rotation: rows(&fit.rotation),
                    translation_m: Some(fit.translation_m.into()),
                    weak_perspective: None,
                    coefficients: fit.coefficients,
                    residual_px: fit.residual_px,
                }
            } else {
                let fit = fit_weak_perspective(&model, &d.pixels, &d.weights, &params);
                ImagePose {
                    image_id: d.image_id,
                    rotation: rows(&fit.rotation),
                    translation_m: None,
                    weak_perspective: Some(WeakPerspective {
                        scale: fit.scale,
                        translation_px: fit.translation.into(),
                    }),
                    coefficients: fit.coefficients,
                    residual_px: fit.residual_px,
                }
            }
        })
        .collect())
}

/// The poses as text.
#[must_use]
pub fn format_poses(poses: &[ImagePose]) -> String {
    let mut out = String::new();
    for p in poses {
        let r = p.rotation;
        let _ = write!(
            out,
            "image {}: R [{:.4} {:.4} {:.4}; {:.4} {:.4} {:.4}; {:.4} {:.4} {:.4}]",
            p.image_id,
            r[0][0],
            r[0][1],
            r[0][2],
            r[1][0],
            r[1][1],
            r[1][2],
            r[2][0],
            r[2][1],
            r[2][2]
        );
        if let Some([x, y, z]) = p.translation_m {
            let _ = write!(out, " t [{x:.4} {y:.4} {z:.4}] m");
        }
        if let Some(w) = &p.weak_perspective {
            let _ = write!(
                out,
                " scale {:.2} px/m, t [{:.1} {:.1}] px",
                w.scale, w.translation_px[0], w.translation_px[1]
            );
        }
        let _ = writeln!(out, ", residual {:.2} px", p.residual_px);
    }
    out
}

/// Arguments of `kpa shape-model`.
#[derive(Debug, Clone, clap::Args)]
pub struct ShapeModelArgs {
    /// Annotation files holding instances of the class.
    #[arg(required = true, value_name = "ANNOTATION")]
    pub annotations: Vec<PathBuf>,
    /// The class.
    #[arg(long)]
    pub class: String,
    /// Deformation modes to keep.
    #[arg(long, default_value_t = 0)]
    pub modes: usize,
    /// Output stem: writes STEM.json and STEM.dat (default: the class name).
    #[arg(long, value_name = "STEM")]
    pub out: Option<PathBuf>,
}

/// Builds and writes the model; returns it.
pub fn run_shape_model(args: &ShapeModelArgs) -> anyhow::Result<ShapeModel> {
    let library = ClassLibrary::built_in();
    let mut names: Option<Vec<String>> = library.get(&args.class).map(|s| s.keypoints.clone());
    let mut instances = Vec::new();
    for path in &args.annotations {
        let annotation = crate::io::annotation::read_annotation(path)?;
        for object in annotation.objects.iter().filter(|o| o.class == args.class) {
            let order = names
                .get_or_insert_with(|| object.keypoints.iter().map(|k| k.name.clone()).collect())
                .clone();
            let points: Option<Vec<DVec3>> = order
                .iter()
                .map(|name| {
                    object
                        .keypoints
                        .iter()
                        .find(|k| &k.name == name)
                        .map(|k| DVec3::from_array(k.position_m))
                })
                .collect();
            match points {
                Some(points) => {
                    instances.push((format!("{}:{}", path.display(), object.instance), points));
                }
                None => eprintln!(
                    "warning: {}: instance {:?} lacks some keypoints of {:?}; left out",
                    path.display(),
                    object.instance,
                    args.class
                ),
            }
        }
    }
    let Some(names) = names else {
        bail!("no instance of class {:?} in the annotations", args.class)
    };
    if args.modes >= instances.len().max(1) && args.modes > 0 {
        bail!(
            "--modes {}: {} instances of {:?} give at most {} deformation modes",
            args.modes,
            instances.len(),
            args.class,
            instances.len().saturating_sub(1)
        );
    }
    let model = ShapeModel::from_instances(&args.class, &names, &instances, args.modes)
        .map_err(anyhow::Error::msg)?;
    let stem = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from(&args.class));
    let folder = stem
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = stem
        .file_name()
        .context("an output stem")?
        .to_string_lossy()
        .into_owned();
    model.write(folder, &name)?;
    Ok(model)
}
