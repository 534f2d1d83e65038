//! Frame-to-model tracking: a new depth frame aligned to the fused model raycast at the
//! previous pose ([`crate::reconstruct::raycast`]), by point-to-plane ICP with projective
//! association, coarse to fine over an image pyramid (every 8th pixel, every 4th, then
//! every 2nd), as KinectFusion does, with a photometric term at the finest level (the
//! frame's intensity at the model's points against the model's fused intensity, both
//! terms standardised by their robust scales) that holds the directions a flat scene
//! leaves free and sharpens the alignment where depth is noisy. Model surfaces fused
//! from too few frames (something moving with the camera) are not aligned to. A frame
//! whose alignment fails the gates (too little overlap, too large a residual, or a jump
//! from the prediction) is reported and not fused.

use glam::{DAffine3, DMat3, DVec2, DVec3};
use nalgebra::{Matrix6, Vector6};
use rayon::prelude::*;

use crate::model::{DepthImage, Intrinsics, RgbImage};
use crate::reconstruct::raycast::ModelView;

/// Parameters of tracking.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackParams {
    /// Pixel step of the measured points and iterations at each pyramid level, coarse
    /// first.
    pub levels: [(u32, usize); 3],
    /// Pairs farther apart than this (metres) are not associated, per level.
    pub max_pair_distance_m: [f64; 3],
    /// Pairs whose normals differ by more than this are not associated, degrees.
    pub max_normal_angle_deg: f64,
    /// Huber threshold of the point-to-plane residuals, metres.
    pub huber_m: f64,
    /// Weight of the photometric term against the geometric one at the finest level, each
    /// residual divided by its term's robust scale (1.4826 × the median absolute residual,
    /// estimated in every iteration): 1 weighs a typical intensity mismatch as a typical
    /// point-to-plane distance; 0 turns the term off.
    pub photometric_weight: f64,
    /// Model points fused from fewer frames than this are not aligned to: a surface seen
    /// once or twice may be something moving (a hand), fused where it was a frame ago.
    pub min_model_weight: f32,
    /// Gate: at least this fraction of the measured points must find a partner.
    pub min_overlap: f64,
    /// Gate: the root mean square point-to-plane residual of the partners, metres.
    pub max_rms_m: f64,
    /// Gate: the largest step from the predicted pose, metres.
    pub max_jump_m: f64,
    /// Gate: the largest rotation from the predicted pose, degrees.
    pub max_jump_deg: f64,
    /// Measured depths outside this range (metres) are not aligned: the model holds
    /// only what fusion takes.
    pub depth_range_m: (f64, f64),
}

impl Default for TrackParams {
    fn default() -> Self {
        Self {
            levels: [(8, 10), (4, 10), (2, 6)],
            max_pair_distance_m: [0.15, 0.08, 0.03],
            max_normal_angle_deg: 30.0,
            huber_m: 0.01,
            photometric_weight: 3.0,
            min_model_weight: 3.0,
            min_overlap: 0.15,
            max_rms_m: 0.02,
            max_jump_m: 0.15,
            max_jump_deg: 20.0,
            depth_range_m: (0.2, 3.0),
        }
    }
}

/// Why a frame could not be tracked.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrackFailure {
    /// Too few measured points found the model.
    #[error("only {overlap:.0}% of the frame's points meet the model (at least {needed:.0}% needed)", overlap = 100.0 * overlap, needed = 100.0 * needed)]
    LittleOverlap {
        /// The fraction that did.
        overlap: f64,
        /// The gate.
        needed: f64,
    },
    /// The aligned points lie too far from the model.
    #[error("the aligned frame lies {rms_mm:.1} mm (rms) from the model (at most {limit_mm:.1} mm)", rms_mm = 1e3 * rms_m, limit_mm = 1e3 * limit_m)]
    Residual {
        /// Root mean square point-to-plane residual, metres.
        rms_m: f64,
        /// The gate.
        limit_m: f64,
    },
    /// The alignment jumped away from the prediction.
    #[error(
        "the alignment moved {translation_mm:.0} mm and {rotation_deg:.1}° from the predicted pose"
    )]
    Jump {
        /// Translation from the prediction, millimetres.
        translation_mm: f64,
        /// Rotation from the prediction, degrees.
        rotation_deg: f64,
    },
    /// The normal equations had no solution.
    #[error("the alignment is degenerate (no solution of the normal equations)")]
    Degenerate,
}

/// A tracked frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tracked {
    /// The frame's pose.
    pub world_from_camera: DAffine3,
    /// Fraction of measured points with a partner at the finest level.
    pub overlap: f64,
    /// Root mean square point-to-plane residual of the partners, metres.
    pub rms_m: f64,
}

/// A frame's grey levels (0–1) for the photometric term.
#[derive(Debug, Clone)]
pub struct Intensity {
    width: u32,
    height: u32,
    values: Vec<f32>,
}

impl Intensity {
    /// The grey levels of a colour image (ITU-R BT.601 weights).
    #[must_use]
    pub fn of(rgb: &RgbImage) -> Self {
        Self {
            width: rgb.width_px,
            height: rgb.height_px,
            values: rgb
                .rgb
                .chunks_exact(3)
                .map(|p| {
                    (0.299 * f32::from(p[0]) + 0.587 * f32::from(p[1]) + 0.114 * f32::from(p[2]))
                        / 255.0
                })
                .collect(),
        }
    }

    fn get(&self, u: i64, v: i64) -> f64 {
        let u = u.clamp(0, i64::from(self.width) - 1) as usize;
        let v = v.clamp(0, i64::from(self.height) - 1) as usize;
        f64::from(self.values[v * self.width as usize + u])
    }

    /// Bilinear value and gradient (per pixel) at `pixel`, if inside with a margin.
    fn sample(&self, pixel: DVec2) -> Option<(f64, DVec2)> {
        let (w, h) = (f64::from(self.width), f64::from(self.height));
        if !(pixel.x >= 1.0 && pixel.y >= 1.0 && pixel.x < w - 2.0 && pixel.y < h - 2.0) {
            return None;
        }
        let (u0, v0) = (pixel.x.floor() as i64, pixel.y.floor() as i64);
        let (fx, fy) = (pixel.x - u0 as f64, pixel.y - v0 as f64);
        let at = |u: i64, v: i64| {
            let a = self.get(u, v) * (1.0 - fx) + self.get(u + 1, v) * fx;
            let b = self.get(u, v + 1) * (1.0 - fx) + self.get(u + 1, v + 1) * fx;
            a * (1.0 - fy) + b * fy
        };
        let value = at(u0, v0);
        let gradient = DVec2::new(
            0.5 * (at(u0 + 1, v0) - at(u0 - 1, v0)),
            0.5 * (at(u0, v0 + 1) - at(u0, v0 - 1)),
        );
        Some((value, gradient))
    }
}

/// A measured point and its normal, camera frame.
struct Measured {
    point: DVec3,
    normal: DVec3,
}

/// The measured points at pixel step `step`, with normals from their right and lower
/// neighbours, turned towards the camera.
fn measured_points(
    depth: &DepthImage,
    intrinsics: &Intrinsics,
    step: u32,
    (near_m, far_m): (f64, f64),
) -> Vec<Measured> {
    let point = |u: u32, v: u32| {
        depth
            .at(u, v)
            .map(f64::from)
            .filter(|d| (near_m..=far_m).contains(d))
            .map(|d| intrinsics.unproject(DVec2::new(f64::from(u), f64::from(v)), d))
    };
    let mut out = Vec::new();
    for v in (0..depth.height_px.saturating_sub(step)).step_by(step as usize) {
        for u in (0..depth.width_px.saturating_sub(step)).step_by(step as usize) {
            let (Some(p), Some(right), Some(down)) =
                (point(u, v), point(u + step, v), point(u, v + step))
            else {
                continue;
            };
            // Neighbours across a depth edge give no normal.
            let limit = 0.05 * p.z;
            if (right.z - p.z).abs() > limit || (down.z - p.z).abs() > limit {
                continue;
            }
            let Some(mut normal) = (right - p).cross(down - p).try_normalize() else {
                continue;
            };
            if normal.dot(p) > 0.0 {
                normal = -normal;
            }
            out.push(Measured { point: p, normal });
        }
    }
    out
}

/// Pixels a level samples at the least, when the image is small: steps are set for
/// 640×480 and a 160×120 image at every 8th pixel leaves too few points to align.
pub const MIN_LEVEL_PIXELS: u32 = 1200;

/// A level's pixel step on `depth`: `step`, made finer where the image is too small for
/// [`MIN_LEVEL_PIXELS`] at it.
fn level_step(step: u32, depth: &DepthImage) -> u32 {
    let pixels = f64::from(depth.width_px) * f64::from(depth.height_px);
    let finest = (pixels / f64::from(MIN_LEVEL_PIXELS))
        .sqrt()
        .floor()
        .max(1.0) as u32;
    step.min(finest)
}

/// `delta` applied on the left of `pose` about `centre`: rotation `omega` (axis-angle)
/// about `centre`, then translation `v`.
fn apply(pose: &DAffine3, omega: DVec3, v: DVec3, centre: DVec3) -> DAffine3 {
    let rotation = if omega.length() > 1e-12 {
        DMat3::from_axis_angle(omega.normalize_or_zero(), omega.length())
    } else {
        DMat3::IDENTITY
    };
    let delta = DAffine3::from_translation(centre + v)
        * DAffine3::from_mat3(rotation)
        * DAffine3::from_translation(-centre);
    delta * *pose
}

/// Rows summed per chunk in parallel, the chunks' sums then added in order: the same
/// sums whatever the number of threads.
const ROWS_PER_CHUNK: usize = 4096;

/// The normal equations `Σ w·jᵀj` and `Σ w·jᵀr` of the rows `row` makes of `items`
/// (Jacobian `j`, residual `r`, weight `w`).
fn normal_equations<T: Sync>(
    items: &[T],
    row: impl Fn(&T) -> ([f64; 6], f64, f64) + Sync,
) -> (Matrix6<f64>, Vector6<f64>) {
    let partial: Vec<([f64; 21], [f64; 6])> = items
        .par_chunks(ROWS_PER_CHUNK)
        .map(|chunk| {
            // The upper triangle only: the matrix is symmetric.
            let (mut upper, mut rhs) = ([0.0; 21], [0.0; 6]);
            for item in chunk {
                let (j, r, weight) = row(item);
                let mut k = 0;
                for i in 0..6 {
                    let wj = weight * j[i];
                    rhs[i] += wj * r;
                    for jj in &j[i..] {
                        upper[k] += wj * jj;
                        k += 1;
                    }
                }
            }
            (upper, rhs)
        })
        .collect();
    let (mut a, mut b) = (Matrix6::zeros(), Vector6::zeros());
    for (upper, rhs) in &partial {
        let mut k = 0;
        for i in 0..6 {
            b[i] += rhs[i];
            for col in i..6 {
                a[(i, col)] += upper[k];
                k += 1;
            }
        }
    }
    for i in 0..6 {
        for col in 0..i {
            a[(i, col)] = a[(col, i)];
        }
    }
    (a, b)
}

/// Aligns the frame (`depth`, and `intensity` for the photometric term) to `model`,
/// starting from `prediction`.
pub fn track_frame(
    model: &ModelView,
    depth: &DepthImage,
    intensity: Option<&Intensity>,
    intrinsics: &Intrinsics,
    prediction: &DAffine3,
    params: &TrackParams,
) -> Result<Tracked, TrackFailure> {
    let model_from_world = model.world_from_camera.inverse();
    let cos_normal = params.max_normal_angle_deg.to_radians().cos();
    let mut pose = *prediction;
    let mut last = (0.0, 0.0);
    for (level, &(step, iterations)) in params.levels.iter().enumerate() {
        let measured = measured_points(
            depth,
            intrinsics,
            level_step(step, depth),
            params.depth_range_m,
        );
        let max_distance = params.max_pair_distance_m[level];
        for _ in 0..iterations {
            // In parallel; the collected pairs keep the measured points' order.
            let pairs: Vec<(DVec3, DVec3, DVec3, f32)> = measured
                .par_iter()
                .filter_map(|m| {
                    let p = pose.transform_point3(m.point);
                    let pixel = model
                        .intrinsics
                        .project(model_from_world.transform_point3(p))?;
                    let (u, v) = (pixel.x.round(), pixel.y.round());
                    if u < 0.0 || v < 0.0 {
                        return None;
                    }
                    let q = model
                        .at(u as u32, v as u32)
                        .filter(|q| q.weight >= params.min_model_weight)?;
                    let n = pose.transform_vector3(m.normal);
                    (p.distance(q.position_m) <= max_distance && n.dot(q.normal) >= cos_normal)
                        .then_some((p, q.position_m, q.normal, q.intensity))
                })
                .collect();
            if pairs.len() < 6 {
                return Err(TrackFailure::LittleOverlap {
                    overlap: pairs.len() as f64 / measured.len().max(1) as f64,
                    needed: params.min_overlap,
                });
            }
            let centre = pairs.iter().map(|p| p.0).sum::<DVec3>() / pairs.len() as f64;
            let residuals: Vec<f64> = pairs.iter().map(|(p, q, n, _)| n.dot(*p - *q)).collect();
            let squares: f64 = residuals.iter().map(|r| r * r).sum();
            // Huber at the smaller of the fixed threshold and 1.345 robust scales.
            let geometric_scale = robust_scale(&residuals).max(1e-4);
            let huber = params.huber_m.min(1.345 * geometric_scale);
            let rows: Vec<(usize, f64)> = residuals.iter().copied().enumerate().collect();
            let (mut a, mut b) = normal_equations(&rows, |&(i, r)| {
                let (p, _, n, _) = &pairs[i];
                let arm = (*p - centre).cross(*n);
                let weight = if r.abs() <= huber {
                    1.0
                } else {
                    huber / r.abs()
                };
                ([n.x, n.y, n.z, arm.x, arm.y, arm.z], r, weight)
            });
            // The intensity is sampled at full resolution, so its linearisation holds
            // within a pixel or two: only the finest level, near the answer, uses it.
            let photometric_level = level + 1 == params.levels.len();
            if let Some(intensity) =
                intensity.filter(|_| photometric_level && params.photometric_weight > 0.0)
            {
                let terms = photometric(&pairs, intensity, depth, intrinsics, &pose, centre);
                let values: Vec<f64> = terms.iter().map(|t| t.0).collect();
                let intensity_scale = robust_scale(&values).max(1e-3);
                // Metres per unit of intensity that make both terms' scales equal.
                let scale = params.photometric_weight.sqrt() * geometric_scale / intensity_scale;
                let huber_intensity = 1.345 * intensity_scale;
                let (a_photo, b_photo) = normal_equations(&terms, |(r, j)| {
                    let weight = if r.abs() <= huber_intensity {
                        1.0
                    } else {
                        huber_intensity / r.abs()
                    };
                    (j.map(|x| x * scale), r * scale, weight)
                });
                a += a_photo;
                b += b_photo;
            }
            let Some(solution) = a.cholesky().map(|c| c.solve(&(-b))) else {
                return Err(TrackFailure::Degenerate);
            };
            let v = DVec3::new(solution[0], solution[1], solution[2]);
            let omega = DVec3::new(solution[3], solution[4], solution[5]);
            pose = apply(&pose, omega, v, centre);
            last = (
                pairs.len() as f64 / measured.len().max(1) as f64,
                (squares / pairs.len() as f64).sqrt(),
            );
            if v.length() < 1e-5 && omega.length() < 1e-5 {
                break;
            }
        }
    }
    let (overlap, rms_m) = last;
    if overlap < params.min_overlap {
        return Err(TrackFailure::LittleOverlap {
            overlap,
            needed: params.min_overlap,
        });
    }
    if rms_m > params.max_rms_m {
        return Err(TrackFailure::Residual {
            rms_m,
            limit_m: params.max_rms_m,
        });
    }
    let step = prediction.inverse() * pose;
    let translation_mm = step.translation.length() * 1e3;
    let rotation_deg = glam::DQuat::from_mat3(&step.matrix3)
        .to_axis_angle()
        .1
        .to_degrees();
    if translation_mm > params.max_jump_m * 1e3 || rotation_deg > params.max_jump_deg {
        return Err(TrackFailure::Jump {
            translation_mm,
            rotation_deg,
        });
    }
    Ok(Tracked {
        world_from_camera: pose,
        overlap,
        rms_m,
    })
}

/// A model point is hidden in the frame when the frame measures a surface this much
/// nearer along its ray, metres.
pub const OCCLUDED_M: f64 = 0.05;

/// The robust scale of `values`: 1.4826 × their median absolute value (the standard
/// deviation for Gaussian residuals).
fn robust_scale(values: &[f64]) -> f64 {
    let mut absolute: Vec<f64> = values.iter().map(|v| v.abs()).collect();
    if absolute.is_empty() {
        return 0.0;
    }
    let middle = absolute.len() / 2;
    let (_, median, _) = absolute.select_nth_unstable_by(middle, f64::total_cmp);
    1.4826 * *median
}

/// The photometric residuals and their derivatives: for each model point with a fused
/// intensity, the frame's intensity where the point projects at `pose` minus the
/// model's, derived by the same left perturbation about `centre` as the geometric term.
/// Points the frame sees something in front of (its depth there nearer by more than
/// [`OCCLUDED_M`]: a hand, a person passing) are left out: the frame's colour there is
/// the occluder's.
fn photometric(
    pairs: &[(DVec3, DVec3, DVec3, f32)],
    intensity: &Intensity,
    depth: &DepthImage,
    intrinsics: &Intrinsics,
    pose: &DAffine3,
    centre: DVec3,
) -> Vec<(f64, [f64; 6])> {
    let camera_from_world = pose.inverse();
    let rt = camera_from_world.matrix3;
    let mut terms = Vec::with_capacity(pairs.len());
    for (_, q, _, model_intensity) in pairs {
        let p = camera_from_world.transform_point3(*q);
        if p.z <= 0.0 {
            continue;
        }
        let Some(pixel) = intrinsics.project(p) else {
            continue;
        };
        let occluded = depth
            .at(pixel.x.round() as u32, pixel.y.round() as u32)
            .is_some_and(|d| f64::from(d) < p.z - OCCLUDED_M);
        if occluded {
            continue;
        }
        let Some((value, gradient)) = intensity.sample(pixel) else {
            continue;
        };
        let r = value - f64::from(*model_intensity);
        // d pixel / d p (camera frame), then d p / d(v, ω) = (−Rᵀ, Rᵀ[(q − c)]×).
        let (fx, fy) = (intrinsics.fx_px, intrinsics.fy_px);
        let du = DVec3::new(fx / p.z, 0.0, -fx * p.x / (p.z * p.z));
        let dv = DVec3::new(0.0, fy / p.z, -fy * p.y / (p.z * p.z));
        let g = du * gradient.x + dv * gradient.y;
        // gᵀ(−Rᵀ v) = −(R g)·v; gᵀ Rᵀ((q − c) × ω) = (R g)·((q − c) × ω) = ((R g) × (q − c))·ω.
        let rg = rt.transpose() * g;
        let jv = -rg;
        let jw = rg.cross(*q - centre);
        terms.push((r, [jv.x, jv.y, jv.z, jw.x, jw.y, jw.z]));
    }
    terms
}
