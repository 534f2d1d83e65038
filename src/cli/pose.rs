//! `kpa pose` and `kpa shape-model`: the pose estimator on detected keypoints, and shape
//! models from annotated instances.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context as _, bail};
use glam::DVec3;
use serde::Serialize;

use nalgebra::Vector2;

use crate::model::Intrinsics;
use crate::pose::class_models::{ClassModels, ModelArgument};
use crate::pose::detections::{
    Detection, DetectorDataset, YoloOptions, read_coco_detections, read_detector_dataset,
    read_yolo_detections,
};
use crate::pose::draw::{ObjectOverlay, draw_overlays};
use crate::pose::weak_perspective::FitParams;
use crate::pose::{
    RobustParams, ShapeModel, fit_full_perspective, fit_full_perspective_robust,
    fit_weak_perspective, fit_weak_perspective_robust,
};

/// Arguments of `kpa pose`.
#[derive(Debug, Clone, clap::Args)]
pub struct PoseArgs {
    /// Shape model (`.json` or `.dat`), once per class: `FILE`, or `ID=FILE` for the
    /// detector's class id. Without ids, models are matched to classes by name through
    /// --dataset; a single model poses every class.
    #[arg(
        long = "model",
        value_name = "[ID=]FILE",
        required_unless_present = "model_folders"
    )]
    pub models: Vec<ModelArgument>,
    /// A folder of shape models (`*.json`), e.g. a dataset's `shape_models/`.
    #[arg(long = "models", value_name = "DIR")]
    pub model_folders: Vec<PathBuf>,
    /// Detected keypoints: a COCO file (a dataset's `annotations` or a results list) or
    /// YOLO-pose label files (a folder of `.txt`, as `save_txt` writes them, or one).
    #[arg(long, value_name = "FILE|DIR")]
    pub detections: PathBuf,
    /// What the detector was trained on: its `dataset.yaml` (class names, `kpt_shape`) or
    /// a COCO file (categories, and each image id's file).
    #[arg(long, value_name = "FILE")]
    pub dataset: Option<PathBuf>,
    /// The folder of the images (YOLO: to read each image's size; both: for --draw).
    /// Default: beside the labels (YOLO) or the COCO file's folder.
    #[arg(long, value_name = "DIR")]
    pub images: Option<PathBuf>,
    /// The size of every image, for YOLO labels whose images are not at hand.
    #[arg(long, value_name = "W,H", value_parser = parse_size)]
    pub image_size: Option<(u32, u32)>,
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
    /// `robust` finds and leaves out wrong detections (reported as outliers); `plain`
    /// trusts every detection by its confidence.
    #[arg(long, value_enum, default_value_t = FitKind::Robust)]
    pub fit: FitKind,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
    /// Write the JSON to this file instead (atomically; never over a file without --force).
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// Write each image with its objects' keypoints and axes drawn into this folder.
    #[arg(long, value_name = "DIR")]
    pub draw: Option<PathBuf>,
    /// Replace files that --out or --draw would write.
    #[arg(long)]
    pub force: bool,
}

/// Which fit `kpa pose` runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum FitKind {
    /// Hypotheses from keypoint subsets, least-median scoring, reweighting by a mixture of
    /// right and wrong detections.
    Robust,
    /// Confidence-weighted least squares.
    Plain,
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

fn parse_size(text: &str) -> Result<(u32, u32), String> {
    let (w, h) = text
        .split_once(',')
        .ok_or_else(|| "expected W,H".to_owned())?;
    let parse = |v: &str| {
        v.trim()
            .parse::<u32>()
            .ok()
            .filter(|v| *v > 0)
            .ok_or_else(|| format!("{v:?} is not a positive number of pixels"))
    };
    Ok((parse(w)?, parse(h)?))
}

/// The pose of one detected object.
#[derive(Debug, Clone, Serialize)]
pub struct ImagePose {
    /// COCO image id (YOLO: the label file's rank in name order, from 1).
    pub image_id: u64,
    /// The image's name, when known.
    pub image: Option<String>,
    /// The object's rank among the image's detections, from 0.
    pub object: usize,
    /// The detector's class id, when given.
    pub class_id: Option<u64>,
    /// The model's class.
    pub class: String,
    /// The model file.
    pub model: String,
    /// The detection's box score, when given.
    pub score: Option<f64>,
    /// Rotation, model frame to camera frame, row-major 3×3.
    pub rotation: [[f64; 3]; 3],
    /// Translation, metres (full perspective only).
    pub translation_m: Option<[f64; 3]>,
    /// Scale and 2D translation in pixels (weak perspective only).
    pub weak_perspective: Option<WeakPerspective>,
    /// Shape coefficients.
    pub coefficients: Vec<f64>,
    /// Confidence-weighted RMS reprojection residual of the keypoints used, pixels.
    pub residual_px: f64,
    /// Keypoints with a positive confidence that the fit used.
    pub keypoints_used: usize,
    /// Names of the keypoints the robust fit judged to be wrong detections.
    pub outliers: Vec<String>,
    /// The noise scale the robust fit estimated, pixels (per axis).
    pub noise_scale_px: Option<f64>,
    /// The posed model's keypoints in the image, pixels.
    pub projected_px: Vec<[f64; 2]>,
    /// The detection's rank in the input.
    #[serde(skip)]
    pub detection: usize,
    /// The outliers' keypoint indices.
    #[serde(skip)]
    pub outlier_indices: Vec<usize>,
    /// Length of the drawn axes: half the model's size, metres.
    #[serde(skip)]
    pub axis_length_m: f64,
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
fn unfittable(pixels: &[Vector2<f64>], weights: &[f64]) -> Option<String> {
    let weighted: Vec<&Vector2<f64>> = pixels
        .iter()
        .zip(weights)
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

/// Whether `path` holds YOLO label files (a folder, or a `.txt` file).
fn is_yolo(path: &Path) -> bool {
    path.is_dir() || path.extension().is_some_and(|e| e == "txt")
}

/// Reads the detections in whichever format they are.
fn read_detections(
    args: &PoseArgs,
    dataset: Option<&DetectorDataset>,
    models: &ClassModels,
) -> anyhow::Result<Vec<Detection>> {
    if is_yolo(&args.detections) {
        let options = YoloOptions {
            keypoint_shape: dataset.and_then(|d| d.keypoint_shape),
            min_slots: models
                .iter()
                .map(|m| m.model.mean_shape_m.len())
                .max()
                .unwrap_or(0),
            images: args.images.clone(),
            image_size: args.image_size,
        };
        return Ok(read_yolo_detections(&args.detections, &options)?);
    }
    let mut detections = read_coco_detections(&args.detections)?;
    let folder = args
        .images
        .clone()
        .or_else(|| args.detections.parent().map(Path::to_owned))
        .unwrap_or_default();
    for d in &mut detections {
        if d.image_name.is_none() {
            d.image_name = dataset.and_then(|s| s.image_names.get(&d.image_id).cloned());
        }
        d.image_path = d.image_name.as_ref().map(|name| folder.join(name));
    }
    Ok(detections)
}

/// The class names: the dataset's, else a COCO detections file's categories.
fn class_names(
    args: &PoseArgs,
    dataset: Option<&DetectorDataset>,
) -> Option<std::collections::BTreeMap<u64, String>> {
    if let Some(dataset) = dataset {
        return Some(dataset.class_names.clone()).filter(|n| !n.is_empty());
    }
    if is_yolo(&args.detections) {
        return None;
    }
    read_detector_dataset(&args.detections)
        .ok()
        .map(|d| d.class_names)
        .filter(|n| !n.is_empty())
}

/// Fits every detection; writes --draw's pictures.
pub fn run_pose(args: &PoseArgs) -> anyhow::Result<Vec<ImagePose>> {
    if !args.shape_regularisation.is_finite() || args.shape_regularisation < 0.0 {
        anyhow::bail!(
            "--shape-regularisation {} must be a finite number ≥ 0",
            args.shape_regularisation
        );
    }
    if let Some(out) = args.out.as_ref().filter(|p| p.exists() && !args.force) {
        bail!(
            "{} exists; kpa pose --out does not replace files without --force",
            out.display()
        );
    }
    let dataset = args
        .dataset
        .as_deref()
        .map(read_detector_dataset)
        .transpose()?;
    let names = class_names(args, dataset.as_ref());
    let models = ClassModels::load(&args.models, &args.model_folders, names.as_ref())?;
    let detections = read_detections(args, dataset.as_ref(), &models)?;
    let intrinsics = intrinsics_of(args)?;
    let params = FitParams {
        shape_regularisation: args.shape_regularisation,
        ..FitParams::default()
    };
    let mut poses = Vec::new();
    let mut objects_in_image: std::collections::HashMap<u64, usize> =
        std::collections::HashMap::new();
    let mut unmodelled: std::collections::BTreeMap<Option<u64>, usize> =
        std::collections::BTreeMap::new();
    let yolo = is_yolo(&args.detections);
    for (index, d) in detections.iter().enumerate() {
        let object = {
            let count = objects_in_image.entry(d.image_id).or_insert(0);
            *count += 1;
            *count - 1
        };
        let Some(loaded) = models.get(d.class_id) else {
            *unmodelled.entry(d.class_id).or_insert(0) += 1;
            continue;
        };
        let model = &loaded.model;
        let k = model.mean_shape_m.len();
        if (yolo && d.pixels.len() < k) || (!yolo && d.pixels.len() != k) {
            anyhow::bail!(
                "{}: {} keypoints, the model {} needs {k}",
                d.origin,
                d.pixels.len(),
                loaded.path.display()
            );
        }
        let (pixels, weights) = (&d.pixels[..k], &d.weights[..k]);
        if let Some(p) = pixels
            .iter()
            .find(|p| !(p.x.is_finite() && p.y.is_finite()) || p.norm() > MAX_PIXEL_COORDINATE)
        {
            anyhow::bail!(
                "{} (image {}): keypoint at ({}, {}) is not a pixel",
                d.origin,
                d.image_id,
                p.x,
                p.y
            );
        }
        if let Some(why) = unfittable(pixels, weights) {
            eprintln!("{} (image {}): no pose: {why}", d.origin, d.image_id);
            continue;
        }
        let mut pose = fit_one(
            model,
            pixels,
            weights,
            intrinsics.as_ref(),
            &params,
            args.fit,
        );
        pose.image_id = d.image_id;
        pose.image.clone_from(&d.image_name);
        pose.object = object;
        pose.class_id = d.class_id;
        pose.model = loaded.path.display().to_string();
        pose.score = d.score;
        pose.detection = index;
        poses.push(pose);
    }
    for (class, count) in &unmodelled {
        let class = class.map_or_else(
            || "without a class id".to_owned(),
            |c| format!("of class {c}"),
        );
        eprintln!(
            "warning: {count} detections {class} have no model (models for {}); left out",
            if models.class_ids().is_empty() {
                "none".to_owned()
            } else {
                models
                    .class_ids()
                    .iter()
                    .map(ToString::to_string)
                    .collect::<Vec<_>>()
                    .join(", ")
            }
        );
    }
    if let Some(folder) = &args.draw {
        draw_poses(folder, &detections, &poses, intrinsics.as_ref(), args.force)?;
    }
    Ok(poses)
}

/// Fits one object.
fn fit_one(
    model: &ShapeModel,
    pixels: &[Vector2<f64>],
    weights: &[f64],
    intrinsics: Option<&Intrinsics>,
    params: &FitParams,
    kind: FitKind,
) -> ImagePose {
    let robust = RobustParams::default();
    let names = &model.keypoint_names;
    let used = |outliers: &[usize]| weights.iter().filter(|w| **w > 0.0).count() - outliers.len();
    let mut pose = ImagePose {
        image_id: 0,
        image: None,
        object: 0,
        class_id: None,
        class: model.class.clone(),
        model: String::new(),
        score: None,
        rotation: [[0.0; 3]; 3],
        translation_m: None,
        weak_perspective: None,
        coefficients: Vec::new(),
        residual_px: 0.0,
        keypoints_used: 0,
        outliers: Vec::new(),
        noise_scale_px: None,
        projected_px: Vec::new(),
        detection: 0,
        outlier_indices: Vec::new(),
        axis_length_m: half_size_m(model),
    };
    let (outliers, scale) = if let Some(k) = intrinsics {
        let (fit, outliers, scale) = match kind {
            FitKind::Robust => {
                let r = fit_full_perspective_robust(model, pixels, weights, k, params, &robust);
                (r.fit, r.outliers, Some(r.scale_px))
            }
            FitKind::Plain => (
                fit_full_perspective(model, pixels, weights, k, params),
                Vec::new(),
                None,
            ),
        };
        pose.projected_px = model
            .shape(&fit.coefficients)
            .iter()
            .map(|p| {
                let q = fit.rotation * p + fit.translation_m;
                [k.fx_px * q.x / q.z + k.cx_px, k.fy_px * q.y / q.z + k.cy_px]
            })
            .collect();
        pose.rotation = rows(&fit.rotation);
        pose.translation_m = Some(fit.translation_m.into());
        pose.coefficients = fit.coefficients;
        pose.residual_px = fit.residual_px;
        (outliers, scale)
    } else {
        let (fit, outliers, scale) = match kind {
            FitKind::Robust => {
                let r = fit_weak_perspective_robust(model, pixels, weights, params, &robust);
                (r.fit, r.outliers, Some(r.scale_px))
            }
            FitKind::Plain => (
                fit_weak_perspective(model, pixels, weights, params),
                Vec::new(),
                None,
            ),
        };
        pose.projected_px = model
            .shape(&fit.coefficients)
            .iter()
            .map(|p| (fit.scale * fit.rotation_rows * p + fit.translation).into())
            .collect();
        pose.rotation = rows(&fit.rotation);
        pose.weak_perspective = Some(WeakPerspective {
            scale: fit.scale,
            translation_px: fit.translation.into(),
        });
        pose.coefficients = fit.coefficients;
        pose.residual_px = fit.residual_px;
        (outliers, scale)
    };
    pose.keypoints_used = used(&outliers);
    pose.noise_scale_px = scale.filter(|s| s.is_finite());
    pose.outlier_indices.clone_from(&outliers);
    pose.outliers = outliers
        .iter()
        .map(|&j| names.get(j).cloned().unwrap_or_else(|| j.to_string()))
        .collect();
    pose
}

/// The model frame's axes in the image, half the model's size long.
fn axes_of(
    pose: &ImagePose,
    model_extent_m: f64,
    intrinsics: Option<&Intrinsics>,
) -> Option<[Vector2<f64>; 4]> {
    let r = nalgebra::Matrix3::from_fn(|i, j| pose.rotation[i][j]);
    let ends = [
        nalgebra::Vector3::zeros(),
        nalgebra::Vector3::x() * model_extent_m,
        nalgebra::Vector3::y() * model_extent_m,
        nalgebra::Vector3::z() * model_extent_m,
    ];
    let project = |p: &nalgebra::Vector3<f64>| -> Option<Vector2<f64>> {
        match (pose.translation_m, &pose.weak_perspective, intrinsics) {
            (Some(t), _, Some(k)) => {
                let q = r * p + nalgebra::Vector3::from(t);
                (q.z > 0.0).then(|| {
                    Vector2::new(k.fx_px * q.x / q.z + k.cx_px, k.fy_px * q.y / q.z + k.cy_px)
                })
            }
            (_, Some(w), _) => {
                let q = r * p;
                Some(Vector2::new(
                    w.scale * q.x + w.translation_px[0],
                    w.scale * q.y + w.translation_px[1],
                ))
            }
            _ => None,
        }
    };
    let points: Vec<Vector2<f64>> = ends.iter().filter_map(project).collect();
    <[Vector2<f64>; 4]>::try_from(points).ok()
}

/// Half the model's size: the largest distance of the mean shape's keypoints from their
/// centroid, metres.
fn half_size_m(model: &ShapeModel) -> f64 {
    let shape = model.shape(&[]);
    let centre =
        shape.iter().fold(nalgebra::Vector3::zeros(), |s, p| s + p) / shape.len().max(1) as f64;
    shape
        .iter()
        .map(|p| (p - centre).norm())
        .fold(0.0, f64::max)
}

/// Writes the poses' JSON to `path`, atomically, refusing to replace a file without
/// `force`.
pub fn write_poses_json(path: &Path, poses: &[ImagePose], force: bool) -> anyhow::Result<()> {
    if path.exists() && !force {
        bail!(
            "{} exists; kpa pose --out does not replace files without --force",
            path.display()
        );
    }
    let mut text = serde_json::to_string_pretty(poses)?;
    text.push('\n');
    crate::io::write_atomically(path, text.as_bytes())?;
    Ok(())
}

/// Writes each image that has poses, with them drawn, as `DIR/<image stem>.png`; refuses
/// to replace a file without `force`, before writing any.
fn draw_poses(
    folder: &Path,
    detections: &[Detection],
    poses: &[ImagePose],
    intrinsics: Option<&Intrinsics>,
    force: bool,
) -> anyhow::Result<()> {
    let mut by_image: std::collections::BTreeMap<u64, Vec<&ImagePose>> =
        std::collections::BTreeMap::new();
    for pose in poses {
        by_image.entry(pose.image_id).or_default().push(pose);
    }
    let mut jobs = Vec::new();
    let mut missing = Vec::new();
    for (image_id, image_poses) in &by_image {
        let Some(source) = detections
            .iter()
            .filter(|d| d.image_id == *image_id)
            .find_map(|d| d.image_path.clone())
            .filter(|p| p.is_file())
        else {
            missing.push(image_id.to_string());
            continue;
        };
        let stem = source
            .file_stem()
            .unwrap_or_default()
            .to_string_lossy()
            .into_owned();
        let target = folder.join(format!("{stem}.png"));
        if target.exists() && !force {
            bail!(
                "{} exists; kpa pose --draw does not replace files without --force",
                target.display()
            );
        }
        jobs.push((source, target, image_poses));
    }
    if !missing.is_empty() {
        eprintln!(
            "warning: --draw: no image file for {} image(s) (ids {}); give --images DIR",
            missing.len(),
            missing
                .iter()
                .take(5)
                .cloned()
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    std::fs::create_dir_all(folder).with_context(|| format!("creating {}", folder.display()))?;
    for (source, target, image_poses) in jobs {
        let mut image = image::open(&source)
            .with_context(|| format!("reading {}", source.display()))?
            .to_rgb8();
        let overlays: Vec<ObjectOverlay> = image_poses
            .iter()
            .map(|pose| {
                let d = &detections[pose.detection];
                let k = pose.projected_px.len();
                let posed: Vec<Vector2<f64>> = pose
                    .projected_px
                    .iter()
                    .map(|p| Vector2::new(p[0], p[1]))
                    .collect();
                let used = |j: &usize| d.weights[*j] > 0.0 && !pose.outlier_indices.contains(j);
                ObjectOverlay {
                    inliers: (0..k).filter(used).map(|j| d.pixels[j]).collect(),
                    outliers: pose.outlier_indices.iter().map(|&j| d.pixels[j]).collect(),
                    pairs: (0..k)
                        .filter(used)
                        .map(|j| (d.pixels[j], posed[j]))
                        .collect(),
                    posed,
                    axes: axes_of(pose, pose.axis_length_m, intrinsics),
                }
            })
            .collect();
        draw_overlays(&mut image, &overlays);
        let mut bytes = std::io::Cursor::new(Vec::new());
        image
            .write_to(&mut bytes, image::ImageFormat::Png)
            .with_context(|| format!("encoding {}", target.display()))?;
        crate::io::write_atomically(&target, bytes.get_ref())?;
    }
    Ok(())
}

/// The poses as text.
#[must_use]
pub fn format_poses(poses: &[ImagePose]) -> String {
    let mut out = String::new();
    for p in poses {
        let r = p.rotation;
        let _ = write!(
            out,
            "image {}",
            p.image
                .as_deref()
                .map_or_else(|| p.image_id.to_string(), ToOwned::to_owned)
        );
        if p.object > 0 || p.class_id.is_some() {
            let _ = write!(out, " object {} ({})", p.object, p.class);
        }
        let _ = write!(
            out,
            ": R [{:.4} {:.4} {:.4}; {:.4} {:.4} {:.4}; {:.4} {:.4} {:.4}]",
            r[0][0], r[0][1], r[0][2], r[1][0], r[1][1], r[1][2], r[2][0], r[2][1], r[2][2]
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
        let _ = write!(out, ", residual {:.2} px", p.residual_px);
        if !p.outliers.is_empty() {
            let _ = write!(out, ", outliers: {}", p.outliers.join(", "));
        }
        out.push('\n');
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
    let library = super::class_library(&[])?;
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
    let model = ShapeModel::from_instances(&args.class, &names, &instances, args.modes)?;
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

/// `kpa pose`: writes the poses to `--out`, or prints them (as JSON with `--json`).
pub fn main(args: &PoseArgs) -> anyhow::Result<std::process::ExitCode> {
    let poses = run_pose(args)?;
    if let Some(path) = &args.out {
        write_poses_json(path, &poses, args.force)?;
        eprintln!("{} poses written to {}", poses.len(), path.display());
    } else if args.json {
        println!("{}", serde_json::to_string_pretty(&poses)?);
    } else {
        print!("{}", format_poses(&poses));
    }
    Ok(std::process::ExitCode::SUCCESS)
}

/// `kpa shape-model`: builds the model and prints what it holds.
pub fn shape_model_main(args: &ShapeModelArgs) -> anyhow::Result<std::process::ExitCode> {
    let model = run_shape_model(args)?;
    let variance: Vec<String> = model
        .explained_variance
        .iter()
        .map(|v| format!("{:.1}%", 100.0 * v))
        .collect();
    println!(
        "{} keypoints from {} instances, {} modes (explained variance: {})",
        model.mean_shape_m.len(),
        model.instances.len(),
        model.modes.len(),
        if variance.is_empty() {
            "none".to_owned()
        } else {
            variance.join(", ")
        }
    );
    Ok(std::process::ExitCode::SUCCESS)
}
