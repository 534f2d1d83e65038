//! Robust pose fits: detections that are simply wrong (a detector's confusion, another
//! object's keypoint) are found and left out by the fit itself, not only by their
//! confidence.
//!
//! 1. **Hypotheses** from subsets of four keypoints (all subsets when there are at most
//!    `max_hypotheses`, otherwise seeded draws with probability proportional to the
//!    confidence): the rigid mean shape posed by the least-squares affine camera through
//!    the subset (its polar factor and mean singular value), and for the full perspective
//!    fit a few Gauss–Newton steps of the perspective reprojection on the subset.
//! 2. **Scoring** in the manner of least median of squares, over the keypoints outside the
//!    subset (those inside fit it by construction, and would let every hypothesis score
//!    itself): the held-out distance below which lies as much held-out confidence as must
//!    be right when up to 40% of all the confidence is wrong, and again for up to 50%
//!    (`max_wrong_shares`): the best hypothesis under each is reweighted (step 3), and the
//!    one whose mixture explains the keypoints more likely wins. A right
//!    subset then scores a right keypoint's distance even where most of the held-out
//!    keypoints are wrong (four wrong of eleven are four of the seven held out, where the
//!    plain held-out median scored a wrong one and posed the object metres off).
//! 3. **Reweighting** by expectation-maximisation of a mixture: a right keypoint's distance
//!    from its projection is Gaussian (per-axis σ) at first, a wrong one lands anywhere in the
//!    detections' box (uniform). The best hypothesis' held-out keypoints give the first σ
//!    and share of right ones; then each round fits (shape modes included) with the
//!    confidences times each keypoint's probability of being right, and re-estimates σ
//!    (corrected for the parameters fitted, never below `min_scale_px`) and the share from
//!    all the keypoints. Since σ is estimated from a dozen keypoints, a right keypoint's
//!    distance is judged by the Student t it then follows (degrees of freedom: the residual
//!    components left after the fit), not by a Gaussian of the estimate: with a Gaussian,
//!    σ estimated low (1 px where it was 2) called right keypoints 5 px off wrong, and
//!    each one left out cost accuracy. σ is re-estimated as the t's maximum likelihood
//!    does (far keypoints weigh less), so the heavier tail does not let σ grow to take in
//!    the wrong ones. A keypoint more likely wrong than right is an outlier; the last fit
//!    leaves them out and weighs the others by the confidences times those probabilities (near 1 within a few σ, so
//!    with nothing wrong it is close to the plain fit, and exact on exact keypoints). Unlike a threshold in units of a scale estimated
//!    from a median (Tukey's biweight at 6σ before), the decision follows from how likely a
//!    distance is under each explanation, with σ from every right keypoint.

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
    /// The largest shares of the confidence that may be wrong with a right hypothesis
    /// still scoring as one: the best hypothesis under each is reweighted, and the one
    /// whose mixture explains the keypoints more likely wins. 0.4 alone (the plain median
    /// of the held-out keypoints failed with four wrong of eleven, which are four of the
    /// seven held out) lost the images where five of twelve were wrong, one in fifteen at
    /// 20% wrong detections; 0.5 alone lets a wrong hypothesis score on two lucky
    /// keypoints when the shape has modes the rigid hypotheses lack.
    pub max_wrong_shares: [f64; 2],
    /// Most expectation-maximisation rounds (each a fit and a re-estimate).
    pub rounds: usize,
    /// Seed of the subset draws.
    pub seed: u64,
}

impl Default for RobustParams {
    fn default() -> Self {
        Self {
            max_hypotheses: 60,
            min_scale_px: 1.0,
            max_wrong_shares: [0.4, 0.5],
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

/// The keypoints a hypothesis is posed from.
type Subset = [usize; SUBSET_SIZE];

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
    let mut best: BestPerShare<(Matrix3<f64>, Vector3<f64>)> = [None, None];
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
        let distances = distances_of(&rotation, &translation, &mean);
        keep_best(&mut best, &distances, weights, subset, robust, || {
            (rotation, translation)
        });
    }
    let start = |(rotation, translation): (Matrix3<f64>, Vector3<f64>)| FullPerspectiveFit {
        rotation,
        translation_m: translation,
        coefficients: vec![0.0; model.modes.len()],
        residual_px: f64::NAN,
        iterations: 0,
    };
    let refit = |fit: &FullPerspectiveFit, reweighted: &[f64]| {
        refine_full_perspective(
            model,
            pixels,
            reweighted,
            intrinsics,
            params,
            (fit.rotation, fit.translation_m, fit.coefficients.clone()),
        )
    };
    let mixture = Mixture::new(pixels, weights, 6 + model.modes.len(), robust);
    let Some(found) = mixture.reweight_best(
        best.map(|b| b.map(|b| b.map_start(start))),
        |fit: &FullPerspectiveFit| {
            distances_of(
                &fit.rotation,
                &fit.translation_m,
                &model.shape(&fit.coefficients),
            )
        },
        refit,
    ) else {
        let fit = fit_full_perspective(model, pixels, weights, intrinsics, params);
        return RobustFit {
            fit,
            outliers: Vec::new(),
            scale_px: f64::NAN,
        };
    };
    RobustFit {
        fit: refit(&found.state, &found.weights),
        outliers: found.outliers,
        scale_px: found.scale_px,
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
    let mut best: BestPerShare<WeakPerspectiveStart> = [None, None];
    for subset in subsets(&judged, weights, robust) {
        let Some(start) = affine_start(&mean, pixels, weights, &subset) else {
            continue;
        };
        let distances = distances_of(&start);
        keep_best(&mut best, &distances, weights, subset, robust, || {
            start.clone()
        });
    }
    let rigid = |mut start: WeakPerspectiveStart| {
        start.coefficients = vec![0.0; model.modes.len()];
        start
    };
    // Scale, rotation (3) and translation (2) of the image, and the shape coefficients.
    let mixture = Mixture::new(pixels, weights, 6 + model.modes.len(), robust);
    let Some(found) = mixture.reweight_best(
        best.map(|b| b.map(|b| b.map_start(rigid))),
        distances_of,
        |start: &WeakPerspectiveStart, reweighted: &[f64]| {
            let refined = refine_weak_perspective(model, pixels, reweighted, params, start.clone());
            WeakPerspectiveStart {
                scale: refined.scale,
                rotation_rows: refined.rotation_rows,
                translation: refined.translation,
                coefficients: refined.coefficients,
            }
        },
    ) else {
        return plain();
    };
    let fit = refine_weak_perspective(model, pixels, &found.weights, params, found.state);
    RobustFit {
        fit,
        outliers: found.outliers,
        scale_px: found.scale_px,
    }
}

/// The best-scoring hypothesis under one of [`RobustParams::max_wrong_shares`].
struct Best<S> {
    score: f64,
    start: S,
    subset: Subset,
    max_wrong_share: f64,
}

impl<S> Best<S> {
    fn map_start<T>(self, f: impl FnOnce(S) -> T) -> Best<T> {
        Best {
            score: self.score,
            start: f(self.start),
            subset: self.subset,
            max_wrong_share: self.max_wrong_share,
        }
    }
}

/// The best hypothesis under each of [`RobustParams::max_wrong_shares`], if any.
type BestPerShare<S> = [Option<Best<S>>; 2];

/// Scores a hypothesis (its keypoints' `distances`) under each wrong share and keeps it
/// where it beats the best so far; `start` makes its state only then.
fn keep_best<S>(
    best: &mut BestPerShare<S>,
    distances: &[f64],
    weights: &[f64],
    subset: Subset,
    robust: &RobustParams,
    start: impl Fn() -> S,
) {
    for (kept, share) in best.iter_mut().zip(robust.max_wrong_shares) {
        let score = held_out_score(distances, weights, &subset, share);
        if score.is_finite() && kept.as_ref().is_none_or(|b| score < b.score) {
            *kept = Some(Best {
                score,
                start: start(),
                subset,
                max_wrong_share: share,
            });
        }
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

/// A hypothesis' score: the distance of the held-out keypoint below which lies as much
/// held-out confidence as must be right when at most `max_wrong_share` of all the
/// confidence is wrong (at least the nearest held-out keypoint's); infinite when nothing
/// is held out. For a right subset it is a right keypoint's distance however the wrong
/// ones fall.
fn held_out_score(
    distances: &[f64],
    weights: &[f64],
    subset: &[usize],
    max_wrong_share: f64,
) -> f64 {
    let total: f64 = weights.iter().filter(|w| **w > 0.0).sum();
    let mut held_out: Vec<(f64, f64)> = (0..weights.len())
        .filter(|j| weights[*j] > 0.0 && !subset.contains(j))
        .map(|j| (distances[j], weights[j]))
        .collect();
    held_out.sort_by(|a, b| a.0.total_cmp(&b.0));
    let held_out_total: f64 = held_out.iter().map(|h| h.1).sum();
    let surely_right = held_out_total - max_wrong_share * total;
    let mut cumulative = 0.0;
    for (distance, weight) in held_out {
        cumulative += weight;
        if cumulative >= surely_right {
            return distance;
        }
    }
    f64::INFINITY
}

/// The state the reweighting ends in: the last fit's state, the keypoints judged wrong,
/// the noise scale, and the weights to fit a last time with (confidence × probability of
/// being right).
struct Reweighted<S> {
    state: S,
    outliers: Vec<usize>,
    scale_px: f64,
    weights: Vec<f64>,
    /// Of the keypoints under the last estimate (see [`Mixture::log_likelihood`]).
    log_likelihood: f64,
}

/// One expectation-maximisation's outcome: each keypoint's probability of being right,
/// σ, the share of right keypoints and the degrees of freedom of a right one's t.
struct Estimate {
    posterior: Vec<f64>,
    scale: f64,
    right: f64,
    dof: f64,
}

/// The mixture of right detections (Gaussian distances, per-axis σ) and wrong ones
/// (uniform over the detections' box) the reweighting estimates.
struct Mixture<'a> {
    weights: &'a [f64],
    /// Density of a wrong detection: one over the detections' box area, 1/px².
    wrong_density: f64,
    /// Parameters each fit estimates (for the small-sample correction of σ).
    fitted_parameters: usize,
    robust: &'a RobustParams,
}

/// The smallest box side the density of wrong detections assumes, pixels.
const MIN_BOX_SIDE_PX: f64 = 20.0;

/// Share of right detections the expectation-maximisation starts from.
const START_RIGHT_SHARE: f64 = 0.8;

impl<'a> Mixture<'a> {
    fn new(
        pixels: &[Vector2<f64>],
        weights: &'a [f64],
        fitted_parameters: usize,
        robust: &'a RobustParams,
    ) -> Self {
        let (mut lo, mut hi) = (
            Vector2::repeat(f64::INFINITY),
            Vector2::repeat(f64::NEG_INFINITY),
        );
        for (p, w) in pixels.iter().zip(weights) {
            if *w > 0.0 {
                lo = lo.inf(p);
                hi = hi.sup(p);
            }
        }
        let side = |d: f64| d.max(MIN_BOX_SIDE_PX);
        Self {
            weights,
            wrong_density: 1.0 / (side(hi.x - lo.x) * side(hi.y - lo.y)),
            fitted_parameters,
            robust,
        }
    }

    /// Each keypoint's probability of being right under σ `scale` and share `right`.
    fn posteriors(
        &self,
        distances: &[f64],
        counted: &[f64],
        scale: f64,
        right: f64,
        dof: f64,
    ) -> Vec<f64> {
        distances
            .iter()
            .zip(counted)
            .map(|(d, w)| {
                if *w <= 0.0 || !d.is_finite() {
                    return 0.0;
                }
                let explained = right * right_density(*d, scale, dof);
                explained / (explained + (1.0 - right) * self.wrong_density)
            })
            .collect()
    }

    /// Expectation-maximisation of σ and the share of right keypoints among those with a
    /// positive weight in `counted`, from `scale`; `fitted` parameters were fitted to them.
    fn estimate(&self, distances: &[f64], counted: &[f64], scale: f64, fitted: usize) -> Estimate {
        let mut scale = scale.max(self.robust.min_scale_px);
        let mut right = START_RIGHT_SHARE;
        let mut dof = f64::INFINITY;
        let mut posterior = self.posteriors(distances, counted, scale, right, dof);
        for _ in 0..EM_STEPS {
            let (mut count, mut weight, mut squared, mut total) = (0.0, 0.0, 0.0, 0.0);
            for ((d, w), p) in distances.iter().zip(counted).zip(&posterior) {
                if *w > 0.0 && d.is_finite() {
                    count += p;
                    weight += w * p;
                    let latent = if dof.is_finite() {
                        (dof + 2.0) / (dof + d * d / (scale * scale))
                    } else {
                        1.0
                    };
                    squared += w * p * latent * d * d;
                    total += w;
                }
            }
            if weight <= 0.0 {
                break;
            }
            // 2 residual components per keypoint, `fitted` of them explained by the fit.
            let components = 2.0 * count;
            let correction = if components > fitted as f64 + 1.0 {
                components / (components - fitted as f64)
            } else {
                1.0
            };
            scale = (correction * squared / (2.0 * weight))
                .sqrt()
                .max(self.robust.min_scale_px);
            right = (weight / total).clamp(MIN_RIGHT_SHARE, MAX_RIGHT_SHARE);
            dof = (components - fitted as f64).max(1.0);
            posterior = self.posteriors(distances, counted, scale, right, dof);
        }
        Estimate {
            posterior,
            scale,
            right,
            dof,
        }
    }

    /// The log-likelihood of the keypoints' `distances` under an estimated mixture, each
    /// keypoint weighted by its confidence.
    fn log_likelihood(&self, distances: &[f64], estimate: &Estimate) -> f64 {
        let Estimate {
            scale, right, dof, ..
        } = *estimate;
        distances
            .iter()
            .zip(self.weights)
            .filter(|(_, w)| **w > 0.0)
            .map(|(d, w)| {
                let explained = if d.is_finite() {
                    right * right_density(*d, scale, dof)
                } else {
                    0.0
                };
                w * (explained + (1.0 - right) * self.wrong_density).ln()
            })
            .sum()
    }

    /// Reweights from each distinct best hypothesis and keeps the outcome whose mixture
    /// explains the keypoints more likely (both fit as many parameters); `None` without
    /// any hypothesis.
    fn reweight_best<S>(
        &self,
        best: BestPerShare<S>,
        distances_of: impl Fn(&S) -> Vec<f64>,
        refit: impl Fn(&S, &[f64]) -> S,
    ) -> Option<Reweighted<S>> {
        let [first, second] = best;
        let second = second.filter(|s| first.as_ref().is_none_or(|f| f.subset != s.subset));
        [first, second]
            .into_iter()
            .flatten()
            .map(|b| self.reweight(b, &distances_of, &refit))
            .reduce(|a, b| {
                if b.log_likelihood > a.log_likelihood {
                    b
                } else {
                    a
                }
            })
    }

    /// Fits with the confidences times the probabilities of being right until the outliers
    /// repeat or `rounds` fits were made, starting from the best hypothesis `start`, whose
    /// held-out keypoints give the first estimate (the subset's count as right).
    fn reweight<S>(
        &self,
        best: Best<S>,
        distances_of: impl Fn(&S) -> Vec<f64>,
        refit: impl Fn(&S, &[f64]) -> S,
    ) -> Reweighted<S> {
        let Best {
            start,
            subset,
            max_wrong_share,
            ..
        } = best;
        let held_out = without(self.weights, &subset);
        let mut distances = distances_of(&start);
        let first_scale = held_out_score(&distances, self.weights, &subset, max_wrong_share)
            / MEDIAN_OF_2D_DISTANCE;
        let mut estimate = self.estimate(&distances, &held_out, first_scale, 0);
        for &j in &subset {
            estimate.posterior[j] = 1.0;
        }
        let mut state = start;
        let mut outliers = self.outliers_of(&estimate.posterior);
        for _ in 0..self.robust.rounds {
            let reweighted = self.times(&estimate.posterior);
            state = refit(&state, &reweighted);
            distances = distances_of(&state);
            estimate = self.estimate(
                &distances,
                self.weights,
                estimate.scale,
                self.fitted_parameters,
            );
            let now = self.outliers_of(&estimate.posterior);
            if now == outliers {
                break;
            }
            outliers = now;
        }
        let log_likelihood = self.log_likelihood(&distances, &estimate);
        let posterior = estimate.posterior;
        Reweighted {
            // The outliers are left out of the last fit: the t's tail gives a wrong keypoint
            // a small weight that would otherwise pull an exact fit off.
            weights: self.times(
                &posterior
                    .iter()
                    .map(|p| if *p < 0.5 { 0.0 } else { *p })
                    .collect::<Vec<f64>>(),
            ),
            state,
            outliers,
            scale_px: estimate.scale,
            log_likelihood,
        }
    }

    fn times(&self, posterior: &[f64]) -> Vec<f64> {
        self.weights
            .iter()
            .zip(posterior)
            .map(|(w, p)| w * p)
            .collect()
    }

    /// The keypoints with a positive confidence more likely wrong than right.
    fn outliers_of(&self, posterior: &[f64]) -> Vec<usize> {
        (0..self.weights.len())
            .filter(|&j| self.weights[j] > 0.0 && posterior[j] < 0.5)
            .collect()
    }
}

/// The density of a right keypoint's distance `d` from its projection (per-axis σ
/// `scale`, pixels): a two-dimensional Student t with `dof` degrees of freedom, or a
/// Gaussian where `dof` is infinite.
fn right_density(d: f64, scale: f64, dof: f64) -> f64 {
    let variance = scale * scale;
    let shape = if dof.is_finite() {
        (1.0 + d * d / (dof * variance)).powf(-(dof + 2.0) / 2.0)
    } else {
        (-d * d / (2.0 * variance)).exp()
    };
    shape / (std::f64::consts::TAU * variance)
}

/// Expectation-maximisation steps per estimate.
const EM_STEPS: usize = 20;
/// Bounds of the estimated share of right keypoints (neither explanation may vanish).
const MIN_RIGHT_SHARE: f64 = 0.05;
/// See [`MIN_RIGHT_SHARE`].
const MAX_RIGHT_SHARE: f64 = 0.99;
