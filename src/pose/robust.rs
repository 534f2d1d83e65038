//! Robust pose fits: detections that are simply wrong (a detector's confusion, another
//! object's keypoint) are found and left out by the fit itself, not only by their
//! confidence.
//!
//! 1. **Hypotheses** from subsets of four keypoints (all subsets when there are at most
//!    `max_hypotheses`, otherwise seeded draws with probability proportional to the
//!    confidence): the rigid mean shape posed by the least-squares affine camera through
//!    the subset (its polar factor and mean singular value), and for the full perspective
//!    fit a few Gauss–Newton steps of the perspective reprojection on the subset.
//! 2. **Scoring** by least median of squares: the confidence-weighted median of the
//!    reprojection distances of the keypoints outside the subset (those inside fit it by
//!    construction), which needs no threshold and tolerates up to half the weight being
//!    wrong. The best hypothesis gives the first per-axis noise scale, median / 1.1774
//!    (the median of a 2D Gaussian distance in units of its per-axis σ).
//! 3. **Reweighting**: the fit (shape modes included) is refined with the confidences
//!    times Tukey's biweight of distance / (`tukey_constant` · σ, 6σ by default); σ is
//!    re-estimated after each round from the inliers' confidence-weighted median
//!    distance / 1.1774, corrected for the parameters fitted to them, never below
//!    `min_scale_px`. A keypoint whose biweight is zero at the end is an outlier, and the
//!    fit is refined a last time on the inliers with their confidences alone (with no
//!    outlier, the plain fit's minimum).

use nalgebra::{Matrix2x3, Matrix3, Matrix6, Vector2, Vector3, Vector6};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::model::Intrinsics;
use crate::pose::full_perspective::{FullPerspectiveFit, refine_full_perspective};
use crate::pose::linalg::{complete_rotation, polar_2x3};
use crate::pose::weak_perspective::{
    FitParams, WeakPerspectiveFit, WeakPerspectiveStart, fit_weak_perspective,
    refine_weak_perspective,
};
use crate::pose::{ShapeModel, fit_full_perspective};

/// Parameters of the robust fits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobustParams {
    /// Most subset hypotheses.
    pub max_hypotheses: usize,
    /// The smallest per-axis noise scale the data may claim, pixels: a median over a dozen
    /// keypoints can be half the true scale, and keypoint detectors are not better than
    /// about a pixel; this keeps such keypoints from being called outliers.
    pub min_scale_px: f64,
    /// Tukey's biweight constant in units of the scale. 6: the usual 4.685 (95%
    /// efficiency on Gaussian noise) left out right detections, since a median over a
    /// dozen keypoints misjudges the scale (the pose bench's errors grew by 0.03-0.12°),
    /// and 8 gained nothing over 6.
    pub tukey_constant: f64,
    /// Most reweighting rounds.
    pub rounds: usize,
    /// Seed of the subset draws.
    pub seed: u64,
}

impl Default for RobustParams {
    fn default() -> Self {
        Self {
            max_hypotheses: 60,
            min_scale_px: 1.0,
            tukey_constant: 6.0,
            rounds: 6,
            seed: 1,
        }
    }
}

/// A robust fit: the fit on the keypoints judged right, and those judged wrong.
#[derive(Debug, Clone, PartialEq)]
pub struct RobustFit<F> {
    /// The fit to the inliers with their confidences (its residual is theirs).
    pub fit: F,
    /// Indices of keypoints with a positive confidence judged to be wrong detections.
    pub outliers: Vec<usize>,
    /// The estimated per-axis noise scale, pixels.
    pub scale_px: f64,
}

/// Keypoints needed before anything can be judged an outlier: four pose a rigid shape and
/// a fifth can disagree.
const MIN_KEYPOINTS_TO_JUDGE: usize = 5;

/// Keypoints in a hypothesis' subset.
const SUBSET_SIZE: usize = 4;

/// Median distance of a 2D Gaussian with unit per-axis σ: √(2 ln 2).
const MEDIAN_OF_2D_DISTANCE: f64 = 1.177_410_022_515_474_7;

/// Robust full perspective fit (intrinsics known).
#[must_use]
pub fn fit_full_perspective_robust(
    model: &ShapeModel,
    pixels: &[Vector2<f64>],
    weights: &[f64],
    intrinsics: &Intrinsics,
    params: &FitParams,
    robust: &RobustParams,
) -> RobustFit<FullPerspectiveFit> {
    let judged = weighted_indices(weights);
    if judged.len() < MIN_KEYPOINTS_TO_JUDGE {
        let fit = fit_full_perspective(model, pixels, weights, intrinsics, params);
        return RobustFit {
            fit,
            outliers: Vec::new(),
            scale_px: f64::NAN,
        };
    }
    let mean = model.shape(&[]);
    let rays: Vec<Vector2<f64>> = pixels
        .iter()
        .map(|p| {
            Vector2::new(
                (p.x - intrinsics.cx_px) / intrinsics.fx_px,
                (p.y - intrinsics.cy_px) / intrinsics.fy_px,
            )
        })
        .collect();
    let distances_of =
        |rotation: &Matrix3<f64>, translation: &Vector3<f64>, shape: &[Vector3<f64>]| {
            shape
                .iter()
                .zip(pixels)
                .map(|(s, p)| {
                    let q = rotation * s + translation;
                    if q.z <= 0.0 {
                        return f64::INFINITY;
                    }
                    let u = intrinsics.fx_px * q.x / q.z + intrinsics.cx_px;
                    let v = intrinsics.fy_px * q.y / q.z + intrinsics.cy_px;
                    (u - p.x).hypot(v - p.y)
                })
                .collect::<Vec<f64>>()
        };
    let mut best: Option<(f64, Matrix3<f64>, Vector3<f64>)> = None;
    for subset in subsets(&judged, weights, robust) {
        let Some(start) = affine_start(&mean, &rays, weights, &subset) else {
            continue;
        };
        let rotation = complete_rotation(&start.rotation_rows);
        let depth = 1.0 / start.scale;
        let translation = Vector3::new(
            start.translation.x * depth,
            start.translation.y * depth,
            depth,
        );
        let (rotation, translation) =
            perspective_gauss_newton(&mean, &rays, &subset, rotation, translation);
        let score = held_out_median(
            &distances_of(&rotation, &translation, &mean),
            weights,
            &subset,
        );
        if score.is_finite() && best.as_ref().is_none_or(|b| score < b.0) {
            best = Some((score, rotation, translation));
        }
    }
    let Some((score, rotation, translation)) = best else {
        let fit = fit_full_perspective(model, pixels, weights, intrinsics, params);
        return RobustFit {
            fit,
            outliers: Vec::new(),
            scale_px: f64::NAN,
        };
    };
    let mut scale = (score / MEDIAN_OF_2D_DISTANCE).max(robust.min_scale_px);
    let mut fit = FullPerspectiveFit {
        rotation,
        translation_m: translation,
        coefficients: vec![0.0; model.modes.len()],
        residual_px: f64::NAN,
        iterations: 0,
    };
    let mut outliers: Option<Vec<usize>> = None;
    for _ in 0..robust.rounds {
        let distances = distances_of(
            &fit.rotation,
            &fit.translation_m,
            &model.shape(&fit.coefficients),
        );
        let reweighted = biweights(&distances, weights, scale, robust);
        let now = outliers_of(&reweighted, weights);
        if judged.len() - now.len() < SUBSET_SIZE || outliers.as_ref() == Some(&now) {
            break;
        }
        fit = refine_full_perspective(
            model,
            pixels,
            &reweighted,
            intrinsics,
            params,
            (fit.rotation, fit.translation_m, fit.coefficients.clone()),
        );
        let distances = distances_of(
            &fit.rotation,
            &fit.translation_m,
            &model.shape(&fit.coefficients),
        );
        scale = median_scale(&distances, weights, &now, model, robust);
        outliers = Some(now);
    }
    let distances = distances_of(
        &fit.rotation,
        &fit.translation_m,
        &model.shape(&fit.coefficients),
    );
    let outliers = outliers_of(&biweights(&distances, weights, scale, robust), weights);
    let inliers = without(weights, &outliers);
    let fit = refine_full_perspective(
        model,
        pixels,
        &inliers,
        intrinsics,
        params,
        (fit.rotation, fit.translation_m, fit.coefficients),
    );
    RobustFit {
        fit,
        outliers,
        scale_px: scale,
    }
}

/// Robust weak perspective fit (intrinsics unknown; pixels in, pixels out).
#[must_use]
pub fn fit_weak_perspective_robust(
    model: &ShapeModel,
    pixels: &[Vector2<f64>],
    weights: &[f64],
    params: &FitParams,
    robust: &RobustParams,
) -> RobustFit<WeakPerspectiveFit> {
    let judged = weighted_indices(weights);
    let plain = || RobustFit {
        fit: fit_weak_perspective(model, pixels, weights, params),
        outliers: Vec::new(),
        scale_px: f64::NAN,
    };
    if judged.len() < MIN_KEYPOINTS_TO_JUDGE {
        return plain();
    }
    let mean = model.shape(&[]);
    let distances_of = |start: &WeakPerspectiveStart| {
        let shape = model.shape(&start.coefficients);
        shape
            .iter()
            .zip(pixels)
            .map(|(s, p)| (p - start.scale * start.rotation_rows * s - start.translation).norm())
            .collect::<Vec<f64>>()
    };
    let mut best: Option<(f64, WeakPerspectiveStart)> = None;
    for subset in subsets(&judged, weights, robust) {
        let Some(start) = affine_start(&mean, pixels, weights, &subset) else {
            continue;
        };
        let score = held_out_median(&distances_of(&start), weights, &subset);
        if score.is_finite() && best.as_ref().is_none_or(|b| score < b.0) {
            best = Some((score, start));
        }
    }
    let Some((score, mut start)) = best else {
        return plain();
    };
    start.coefficients = vec![0.0; model.modes.len()];
    let mut scale = (score / MEDIAN_OF_2D_DISTANCE).max(robust.min_scale_px);
    let mut outliers: Option<Vec<usize>> = None;
    for _ in 0..robust.rounds {
        let reweighted = biweights(&distances_of(&start), weights, scale, robust);
        let now = outliers_of(&reweighted, weights);
        if judged.len() - now.len() < SUBSET_SIZE || outliers.as_ref() == Some(&now) {
            break;
        }
        let refined = refine_weak_perspective(model, pixels, &reweighted, params, start);
        start = WeakPerspectiveStart {
            scale: refined.scale,
            rotation_rows: refined.rotation_rows,
            translation: refined.translation,
            coefficients: refined.coefficients.clone(),
        };
        scale = median_scale(&distances_of(&start), weights, &now, model, robust);
        outliers = Some(now);
    }
    let outliers = outliers_of(
        &biweights(&distances_of(&start), weights, scale, robust),
        weights,
    );
    let fit = refine_weak_perspective(model, pixels, &without(weights, &outliers), params, start);
    RobustFit {
        fit,
        outliers,
        scale_px: scale,
    }
}

/// The confidences with the outliers' set to 0.
fn without(weights: &[f64], outliers: &[usize]) -> Vec<f64> {
    let mut inliers = weights.to_vec();
    for &j in outliers {
        inliers[j] = 0.0;
    }
    inliers
}

fn weighted_indices(weights: &[f64]) -> Vec<usize> {
    (0..weights.len()).filter(|&j| weights[j] > 0.0).collect()
}

/// The subsets to pose hypotheses from: every one when they are few enough, otherwise
/// seeded draws with probability proportional to the confidence.
fn subsets(judged: &[usize], weights: &[f64], robust: &RobustParams) -> Vec<[usize; SUBSET_SIZE]> {
    let n = judged.len();
    let count = (0..SUBSET_SIZE).fold(1usize, |c, i| c * (n - i) / (i + 1));
    if count <= robust.max_hypotheses {
        let mut all = Vec::with_capacity(count);
        for a in 0..n {
            for b in a + 1..n {
                for c in b + 1..n {
                    for d in c + 1..n {
                        all.push([judged[a], judged[b], judged[c], judged[d]]);
                    }
                }
            }
        }
        return all;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(robust.seed);
    (0..robust.max_hypotheses)
        .map(|_| {
            let mut subset = [usize::MAX; SUBSET_SIZE];
            for slot in 0..SUBSET_SIZE {
                let free: Vec<usize> = judged
                    .iter()
                    .copied()
                    .filter(|j| !subset[..slot].contains(j))
                    .collect();
                let total: f64 = free.iter().map(|&j| weights[j]).sum();
                let mut pick = rng.random::<f64>() * total;
                subset[slot] = *free.last().unwrap_or(&judged[0]);
                for &j in &free {
                    pick -= weights[j];
                    if pick <= 0.0 {
                        subset[slot] = j;
                        break;
                    }
                }
            }
            subset
        })
        .collect()
}

/// The rigid weak perspective pose nearest the least-squares affine camera through the
/// subset (mean shape): None when the subset's shape or image is degenerate.
fn affine_start(
    mean: &[Vector3<f64>],
    points: &[Vector2<f64>],
    weights: &[f64],
    subset: &[usize],
) -> Option<WeakPerspectiveStart> {
    let total: f64 = subset.iter().map(|&j| weights[j]).sum();
    let shape_centre = subset
        .iter()
        .fold(Vector3::zeros(), |s, &j| s + weights[j] * mean[j])
        / total;
    let image_centre = subset
        .iter()
        .fold(Vector2::zeros(), |s, &j| s + weights[j] * points[j])
        / total;
    let mut bb = Matrix3::zeros();
    let mut wb = Matrix2x3::zeros();
    for &j in subset {
        let b = mean[j] - shape_centre;
        bb += weights[j] * b * b.transpose();
        wb += weights[j] * (points[j] - image_centre) * b.transpose();
    }
    // Pseudo-inverse: a flat subset constrains the camera only within its plane.
    let eigen = bb.symmetric_eigen();
    let largest = eigen.eigenvalues.max();
    if largest <= 0.0 {
        return None;
    }
    let mut inverse = Matrix3::zeros();
    for i in 0..3 {
        let value = eigen.eigenvalues[i];
        if value > 1e-9 * largest {
            let v = eigen.eigenvectors.column(i);
            inverse += v * v.transpose() / value;
        }
    }
    let m = wb * inverse;
    let singular = m.svd(false, false).singular_values;
    let scale = singular.mean();
    if !(scale.is_finite() && scale > 0.0) {
        return None;
    }
    let rotation_rows = polar_2x3(&m);
    Some(WeakPerspectiveStart {
        scale,
        rotation_rows,
        translation: image_centre - scale * rotation_rows * shape_centre,
        coefficients: vec![0.0; 0],
    })
}

/// A few damped Gauss–Newton steps of the rigid perspective reprojection (normalised
/// coordinates) on the subset.
fn perspective_gauss_newton(
    shape: &[Vector3<f64>],
    rays: &[Vector2<f64>],
    subset: &[usize],
    mut rotation: Matrix3<f64>,
    mut translation: Vector3<f64>,
) -> (Matrix3<f64>, Vector3<f64>) {
    let cost = |r: &Matrix3<f64>, t: &Vector3<f64>| -> f64 {
        subset
            .iter()
            .map(|&j| {
                let q = r * shape[j] + t;
                if q.z <= 0.0 {
                    return f64::INFINITY;
                }
                (q.x / q.z - rays[j].x).powi(2) + (q.y / q.z - rays[j].y).powi(2)
            })
            .sum()
    };
    let mut current = cost(&rotation, &translation);
    let mut damping = 1e-4;
    for _ in 0..8 {
        let mut jtj = Matrix6::<f64>::zeros();
        let mut jtr = Vector6::<f64>::zeros();
        for &j in subset {
            let rotated = rotation * shape[j];
            let q = rotated + translation;
            if q.z <= 0.0 {
                return (rotation, translation);
            }
            let inv_z = 1.0 / q.z;
            let residual = [q.x * inv_z - rays[j].x, q.y * inv_z - rays[j].y];
            // d(x/z)/dq and d(y/z)/dq; dq/dω = −[R s]×, dq/dT = I.
            let du = Vector3::new(inv_z, 0.0, -q.x * inv_z * inv_z);
            let dv = Vector3::new(0.0, inv_z, -q.y * inv_z * inv_z);
            for (value, d) in residual.iter().zip([du, dv]) {
                let omega = rotated.cross(&d);
                let row = Vector6::new(omega.x, omega.y, omega.z, d.x, d.y, d.z);
                jtj += row * row.transpose();
                jtr += *value * row;
            }
        }
        let mut improved = false;
        for _ in 0..6 {
            let mut system = jtj;
            for d in 0..6 {
                system[(d, d)] += damping * jtj[(d, d)].max(1e-12);
            }
            let Some(step) = system.cholesky().map(|ch| ch.solve(&(-jtr))) else {
                break;
            };
            let candidate_rotation =
                nalgebra::Rotation3::new(Vector3::new(step[0], step[1], step[2])).into_inner()
                    * rotation;
            let candidate_translation = translation + Vector3::new(step[3], step[4], step[5]);
            let candidate = cost(&candidate_rotation, &candidate_translation);
            if candidate <= current {
                (rotation, translation, current) =
                    (candidate_rotation, candidate_translation, candidate);
                damping = (damping * 0.3).max(1e-12);
                improved = true;
                break;
            }
            damping *= 10.0;
        }
        if !improved || current < 1e-24 {
            break;
        }
    }
    (rotation, translation)
}

/// The median of `values` where each counts with its weight (those of weight 0 not at
/// all); infinite when none has weight.
fn weighted_median(values: &[f64], weights: &[f64]) -> f64 {
    let mut pairs: Vec<(f64, f64)> = values
        .iter()
        .zip(weights)
        .filter(|(_, w)| **w > 0.0)
        .map(|(v, w)| (*v, *w))
        .collect();
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
    let half = pairs.iter().map(|p| p.1).sum::<f64>() / 2.0;
    let mut cumulative = 0.0;
    for (value, weight) in pairs {
        cumulative += weight;
        if cumulative >= half {
            return value;
        }
    }
    f64::INFINITY
}

/// The confidence-weighted median distance of the keypoints outside the hypothesis'
/// subset (those inside fit it by construction, and would shrink the median).
fn held_out_median(distances: &[f64], weights: &[f64], subset: &[usize]) -> f64 {
    let held_out: Vec<f64> = (0..weights.len())
        .map(|j| if subset.contains(&j) { 0.0 } else { weights[j] })
        .collect();
    weighted_median(distances, &held_out)
}

/// The scale from the confidence-weighted median distance of a fit to the inliers, with
/// the small-sample correction √(2m / (2m − p)) for the m inliers' 2m residual components
/// and p = 6 + modes parameters fitted to them.
fn median_scale(
    distances: &[f64],
    weights: &[f64],
    outliers: &[usize],
    model: &ShapeModel,
    robust: &RobustParams,
) -> f64 {
    let inliers = without(weights, outliers);
    let components = 2 * inliers.iter().filter(|w| **w > 0.0).count();
    let parameters = 6 + model.modes.len();
    let correction = if components > parameters {
        (components as f64 / (components - parameters) as f64).sqrt()
    } else {
        1.0
    };
    (correction * weighted_median(distances, &inliers) / MEDIAN_OF_2D_DISTANCE)
        .max(robust.min_scale_px)
}

/// Confidences times Tukey's biweight of the distances.
fn biweights(distances: &[f64], weights: &[f64], scale: f64, robust: &RobustParams) -> Vec<f64> {
    let limit = robust.tukey_constant * scale;
    distances
        .iter()
        .zip(weights)
        .map(|(d, w)| {
            if *w > 0.0 && *d < limit {
                w * (1.0 - (d / limit).powi(2)).powi(2)
            } else {
                0.0
            }
        })
        .collect()
}

fn outliers_of(reweighted: &[f64], weights: &[f64]) -> Vec<usize> {
    (0..weights.len())
        .filter(|&j| weights[j] > 0.0 && reweighted[j] <= 0.0)
        .collect()
}
