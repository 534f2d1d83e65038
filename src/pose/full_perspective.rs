//! The full perspective fit (intrinsics known):
//!
//! min over Z, c, R, T of ½ Σⱼ dⱼ ‖zⱼ·ŵⱼ − (R·Sⱼ(c) + T)‖² + ½ λ ‖c‖²
//!
//! with ŵⱼ = K⁻¹(uⱼ, vⱼ, 1) the detected keypoints in normalised coordinates and zⱼ their
//! depths. Block coordinate descent: closed form for each depth (zⱼ = ŵⱼ·(R Sⱼ + T) / ‖ŵⱼ‖²),
//! weighted Procrustes for R and T, least squares for c. Initialised from the weak
//! perspective fit on the normalised coordinates (R from its two rows, T = (T̄/s, 1/s)).
//! Block coordinate descent converges slowly along the depth; its result is polished by
//! damped Gauss–Newton on the confidence-weighted reprojection error (pixels) over R, T
//! and c, which shares its minimum when the keypoints fit exactly and is the usual
//! gold-standard criterion otherwise.

use nalgebra::{DMatrix, DVector, Matrix3, Vector2, Vector3};

use crate::model::Intrinsics;
use crate::pose::ShapeModel;
use crate::pose::linalg::weighted_procrustes;
use crate::pose::weak_perspective::{FitParams, fit_weak_perspective};

/// A full perspective fit.
#[derive(Debug, Clone, PartialEq)]
pub struct FullPerspectiveFit {
    /// Rotation, model frame to camera frame.
    pub rotation: Matrix3<f64>,
    /// Translation of the model origin in the camera frame, metres.
    pub translation_m: Vector3<f64>,
    /// Shape coefficients.
    pub coefficients: Vec<f64>,
    /// Confidence-weighted RMS reprojection error, pixels.
    pub residual_px: f64,
    /// Iterations of block coordinate descent.
    pub iterations: usize,
}

/// Fits `model` to detected pixels with confidences, for a camera with `intrinsics`.
#[must_use]
pub fn fit_full_perspective(
    model: &ShapeModel,
    pixels: &[Vector2<f64>],
    weights: &[f64],
    intrinsics: &Intrinsics,
    params: &FitParams,
) -> FullPerspectiveFit {
    let n = pixels.len();
    let k = model.modes.len();
    let rays: Vec<Vector3<f64>> = pixels
        .iter()
        .map(|p| {
            Vector3::new(
                (p.x - intrinsics.cx_px) / intrinsics.fx_px,
                (p.y - intrinsics.cy_px) / intrinsics.fy_px,
                1.0,
            )
        })
        .collect();
    let normalised: Vec<Vector2<f64>> = rays.iter().map(|r| Vector2::new(r.x, r.y)).collect();
    let weak = fit_weak_perspective(model, &normalised, weights, params);
    let mut rotation = weak.rotation;
    let depth = 1.0 / weak.scale.max(1e-9);
    let mut translation = Vector3::new(
        weak.translation.x * depth,
        weak.translation.y * depth,
        depth,
    );
    let mut c = weak.coefficients.clone();
    let mean = model.shape(&[]);
    let bases: Vec<Vec<Vector3<f64>>> = model
        .modes
        .iter()
        .map(|b| b.iter().map(|p| Vector3::from(*p)).collect())
        .collect();
    let mut previous = f64::INFINITY;
    let mut iterations = 0;
    for iteration in 0..params.max_iterations {
        iterations = iteration + 1;
        let shape = model.shape(&c);
        // Z.
        let targets: Vec<Vector3<f64>> = (0..n)
            .map(|j| {
                let q = rotation * shape[j] + translation;
                rays[j] * (rays[j].dot(&q) / rays[j].norm_squared())
            })
            .collect();
        // R, T.
        (rotation, translation) = weighted_procrustes(&shape, &targets, weights);
        // c.
        if k > 0 {
            let mut design = DMatrix::<f64>::zeros(3 * n, k);
            let mut target = DVector::<f64>::zeros(3 * n);
            for j in 0..n {
                let root = weights[j].sqrt();
                let r = targets[j] - translation - rotation * mean[j];
                for axis in 0..3 {
                    target[3 * j + axis] = root * r[axis];
                    for i in 0..k {
                        design[(3 * j + axis, i)] = root * (rotation * bases[i][j])[axis];
                    }
                }
            }
            let normal = design.transpose() * &design
                + DMatrix::identity(k, k) * params.shape_regularisation;
            if let Some(solution) = normal
                .cholesky()
                .map(|ch| ch.solve(&(design.transpose() * target)))
            {
                c = solution.iter().copied().collect();
            }
        }
        let shape = model.shape(&c);
        let current: f64 = (0..n)
            .map(|j| weights[j] * (targets[j] - rotation * shape[j] - translation).norm_squared())
            .sum::<f64>()
            + params.shape_regularisation * c.iter().map(|x| x * x).sum::<f64>();
        if previous.is_finite()
            && ((previous - current).abs() <= params.tolerance * previous.max(1e-300))
            || current == 0.0
        {
            break;
        }
        previous = current;
    }
    let mut fit = refine_full_perspective(
        model,
        pixels,
        weights,
        intrinsics,
        params,
        (rotation, translation, c),
    );
    fit.iterations = iterations;
    fit
}

/// Polishes a full perspective pose `start` (rotation, translation in metres, shape
/// coefficients) by damped Gauss–Newton on the weighted reprojection error; the
/// reported iterations are 0.
#[must_use]
pub fn refine_full_perspective(
    model: &ShapeModel,
    pixels: &[Vector2<f64>],
    weights: &[f64],
    intrinsics: &Intrinsics,
    params: &FitParams,
    start: (Matrix3<f64>, Vector3<f64>, Vec<f64>),
) -> FullPerspectiveFit {
    let n = pixels.len();
    let bases: Vec<Vec<Vector3<f64>>> = model
        .modes
        .iter()
        .map(|b| b.iter().map(|p| Vector3::from(*p)).collect())
        .collect();
    let (rotation, translation, c) = polish(
        model, &bases, pixels, weights, intrinsics, params, start.0, start.1, start.2,
    );
    let shape = model.shape(&c);
    let (mut squared, mut total) = (0.0, 0.0);
    for j in 0..n {
        let q = rotation * shape[j] + translation;
        if q.z > 0.0 {
            let u = intrinsics.fx_px * q.x / q.z + intrinsics.cx_px;
            let v = intrinsics.fy_px * q.y / q.z + intrinsics.cy_px;
            squared += weights[j] * ((u - pixels[j].x).powi(2) + (v - pixels[j].y).powi(2));
            total += weights[j];
        }
    }
    FullPerspectiveFit {
        rotation,
        translation_m: translation,
        coefficients: c,
        residual_px: (squared / total.max(f64::MIN_POSITIVE)).sqrt(),
        iterations: 0,
    }
}

/// Weighted reprojection residuals (2 per keypoint, pixels) and the Tikhonov terms.
#[expect(
    clippy::too_many_arguments,
    reason = "The fit's inputs and state, each used once."
)]
fn reprojection_cost(
    model: &ShapeModel,
    pixels: &[Vector2<f64>],
    weights: &[f64],
    intrinsics: &Intrinsics,
    lambda: f64,
    rotation: &Matrix3<f64>,
    translation: &Vector3<f64>,
    c: &[f64],
) -> f64 {
    let shape = model.shape(c);
    let mut cost = lambda * c.iter().map(|x| x * x).sum::<f64>();
    for j in 0..pixels.len() {
        let q = rotation * shape[j] + translation;
        if q.z <= 0.0 {
            return f64::INFINITY;
        }
        let u = intrinsics.fx_px * q.x / q.z + intrinsics.cx_px - pixels[j].x;
        let v = intrinsics.fy_px * q.y / q.z + intrinsics.cy_px - pixels[j].y;
        cost += weights[j] * (u * u + v * v);
    }
    cost
}

#[expect(
    clippy::too_many_arguments,
    reason = "The fit's state, passed through once."
)]
fn polish(
    model: &ShapeModel,
    bases: &[Vec<Vector3<f64>>],
    pixels: &[Vector2<f64>],
    weights: &[f64],
    intrinsics: &Intrinsics,
    params: &FitParams,
    mut rotation: Matrix3<f64>,
    mut translation: Vector3<f64>,
    mut c: Vec<f64>,
) -> (Matrix3<f64>, Vector3<f64>, Vec<f64>) {
    let (n, k) = (pixels.len(), c.len());
    let unknowns = 6 + k;
    let lambda = params.shape_regularisation;
    let mut cost = reprojection_cost(
        model,
        pixels,
        weights,
        intrinsics,
        lambda,
        &rotation,
        &translation,
        &c,
    );
    let mut damping = 1e-6;
    for _ in 0..50 {
        let shape = model.shape(&c);
        let mut jtj = DMatrix::<f64>::zeros(unknowns, unknowns);
        let mut jtr = DVector::<f64>::zeros(unknowns);
        for j in 0..n {
            let rotated = rotation * shape[j];
            let q = rotated + translation;
            let (fx, fy) = (intrinsics.fx_px, intrinsics.fy_px);
            let residual = [
                fx * q.x / q.z + intrinsics.cx_px - pixels[j].x,
                fy * q.y / q.z + intrinsics.cy_px - pixels[j].y,
            ];
            let projection = nalgebra::Matrix2x3::new(
                fx / q.z,
                0.0,
                -fx * q.x / (q.z * q.z),
                0.0,
                fy / q.z,
                -fy * q.y / (q.z * q.z),
            );
            // d q / d ω = −[R s]×, d q / d T = I, d q / d cᵢ = R Bᵢⱼ.
            let mut dq = nalgebra::DMatrix::<f64>::zeros(3, unknowns);
            let skew = rotated.cross_matrix();
            for row in 0..3 {
                for col in 0..3 {
                    dq[(row, col)] = -skew[(row, col)];
                }
                dq[(row, 3 + row)] = 1.0;
            }
            for i in 0..k {
                let b = rotation * bases[i][j];
                for row in 0..3 {
                    dq[(row, 6 + i)] = b[row];
                }
            }
            let projection = DMatrix::from_fn(2, 3, |r, col| projection[(r, col)]);
            let jacobian = projection * dq;
            for (r, value) in residual.iter().enumerate() {
                let row = jacobian.row(r);
                jtj += weights[j] * row.transpose() * row;
                jtr += weights[j] * value * row.transpose();
            }
        }
        for i in 0..k {
            jtj[(6 + i, 6 + i)] += lambda;
            jtr[6 + i] += lambda * c[i];
        }
        let mut improved = false;
        for _ in 0..10 {
            let mut system = jtj.clone();
            for d in 0..unknowns {
                system[(d, d)] += damping * jtj[(d, d)].max(1e-12);
            }
            let Some(step) = system.cholesky().map(|ch| ch.solve(&(-&jtr))) else {
                break;
            };
            let omega = Vector3::new(step[0], step[1], step[2]);
            let candidate_rotation = nalgebra::Rotation3::new(omega).into_inner() * rotation;
            let candidate_translation = translation + Vector3::new(step[3], step[4], step[5]);
            let candidate_c: Vec<f64> = c
                .iter()
                .enumerate()
                .map(|(i, ci)| ci + step[6 + i])
                .collect();
            let candidate = reprojection_cost(
                model,
                pixels,
                weights,
                intrinsics,
                lambda,
                &candidate_rotation,
                &candidate_translation,
                &candidate_c,
            );
            if candidate <= cost {
                let converged = step.norm() < 1e-13;
                (rotation, translation, c, cost) = (
                    candidate_rotation,
                    candidate_translation,
                    candidate_c,
                    candidate,
                );
                damping = (damping * 0.3).max(1e-12);
                improved = !converged;
                break;
            }
            damping *= 10.0;
        }
        if !improved {
            break;
        }
    }
    (rotation, translation, c)
}
