//! The weak perspective fit (intrinsics unknown):
//!
//! min over s, c, R̄, T̄ of ½ Σⱼ dⱼ ‖wⱼ − s·R̄·Sⱼ(c) − T̄‖² + ½ λ ‖c‖²
//!
//! with wⱼ the detected pixels, dⱼ their confidences, S(c) = B0 + Σ cᵢ Bᵢ the shape model,
//! R̄ a 2×3 matrix with orthonormal rows (the Stiefel manifold), s the scale, T̄ the 2D
//! translation. Block coordinate descent: closed forms for T̄ (weighted mean residual), s
//! (weighted least squares) and c (Tikhonov-regularised least squares); R̄ by a
//! majorise–minimise step on the manifold, R̄ ← polar(G + R̄(L·I − C)) with
//! G = s·Σ dⱼ aⱼ Sⱼᵀ, C = s²·Σ dⱼ Sⱼ Sⱼᵀ and L its largest eigenvalue, which never
//! increases the objective.
//!
//! Initialisation (Zhou et al.'s convex relaxation, mean shape): s·R̄ is replaced by a free
//! 2×3 matrix M with the spectral norm as regulariser,
//! min ½ Σⱼ dⱼ ‖w̄ⱼ − M·B̄0ⱼ‖² + μ‖M‖₂ on weighted-centred points, which is convex and
//! solved to its global optimum by accelerated proximal gradient (the spectral norm's
//! proximal operator through the projection of the singular values onto an ℓ1 ball);
//! then R̄ = polar(M) and s = the mean of M's singular values.

use nalgebra::{DMatrix, DVector, Matrix2x3, Matrix3, Vector2, Vector3};

use crate::pose::ShapeModel;
use crate::pose::linalg::{complete_rotation, polar_2x3};

/// A weak perspective fit.
#[derive(Debug, Clone, PartialEq)]
pub struct WeakPerspectiveFit {
    /// Scale, pixels per metre (for normalised coordinates, 1 / depth).
    pub scale: f64,
    /// The two orthonormal rows of the rotation.
    pub rotation_rows: Matrix2x3<f64>,
    /// The full rotation, model frame to camera frame (third row r1 × r2).
    pub rotation: Matrix3<f64>,
    /// 2D translation, pixels.
    pub translation: Vector2<f64>,
    /// Shape coefficients.
    pub coefficients: Vec<f64>,
    /// Confidence-weighted RMS reprojection residual, pixels.
    pub residual_px: f64,
    /// Iterations of block coordinate descent.
    pub iterations: usize,
}

/// Parameters of the fits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FitParams {
    /// Tikhonov weight λ on the shape coefficients.
    pub shape_regularisation: f64,
    /// Most iterations.
    pub max_iterations: usize,
    /// Stop when the objective changes by less than this fraction.
    pub tolerance: f64,
}

impl Default for FitParams {
    fn default() -> Self {
        Self {
            shape_regularisation: 1e-3,
            max_iterations: 1000,
            tolerance: 1e-14,
        }
    }
}

fn weighted_mean<const D: usize>(
    points: &[nalgebra::SVector<f64, D>],
    weights: &[f64],
) -> nalgebra::SVector<f64, D> {
    let total: f64 = weights.iter().sum::<f64>().max(f64::MIN_POSITIVE);
    points
        .iter()
        .zip(weights)
        .fold(nalgebra::SVector::<f64, D>::zeros(), |s, (p, w)| s + *w * p)
        / total
}

/// Projects a non-negative vector onto {x ≥ 0, Σx ≤ radius}.
fn project_simplex_ball(values: &[f64], radius: f64) -> Vec<f64> {
    if values.iter().sum::<f64>() <= radius {
        return values.to_vec();
    }
    let mut sorted = values.to_vec();
    sorted.sort_by(|a, b| b.total_cmp(a));
    let mut cumulative = 0.0;
    let mut theta = 0.0;
    for (i, v) in sorted.iter().enumerate() {
        cumulative += v;
        let t = (cumulative - radius) / (i + 1) as f64;
        if v - t > 0.0 {
            theta = t;
        }
    }
    values.iter().map(|v| (v - theta).max(0.0)).collect()
}

/// The global optimum of the convex relaxation (see the module documentation).
fn convex_initialisation(
    points: &[Vector2<f64>],
    mean_shape: &[Vector3<f64>],
    weights: &[f64],
) -> Matrix2x3<f64> {
    let w_centre = weighted_mean(points, weights);
    let b_centre = weighted_mean(mean_shape, weights);
    let w: Vec<Vector2<f64>> = points.iter().map(|p| p - w_centre).collect();
    let b: Vec<Vector3<f64>> = mean_shape.iter().map(|p| p - b_centre).collect();
    let mut bb = Matrix3::zeros();
    let mut wb = Matrix2x3::zeros();
    for ((wj, bj), d) in w.iter().zip(&b).zip(weights) {
        bb += *d * bj * bj.transpose();
        wb += *d * wj * bj.transpose();
    }
    let lipschitz = bb.symmetric_eigenvalues().max().max(f64::MIN_POSITIVE);
    let step = 1.0 / lipschitz;
    // A small spectral-norm weight: it breaks ties towards similar singular values (a
    // scaled rotation) without biasing well-posed problems.
    let mu = 1e-6 * wb.norm();
    let prox = |x: &Matrix2x3<f64>| -> Matrix2x3<f64> {
        let t = step * mu;
        if t <= 0.0 {
            return *x;
        }
        let svd = x.svd(true, true);
        let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
            return *x;
        };
        let sigma: Vec<f64> = svd.singular_values.iter().copied().collect();
        let projected = project_simplex_ball(&sigma.iter().map(|s| s / t).collect::<Vec<_>>(), 1.0);
        let shrunk: Vec<f64> = sigma
            .iter()
            .zip(&projected)
            .map(|(s, p)| s - t * p)
            .collect();
        u * nalgebra::Matrix2::from_diagonal(&Vector2::new(shrunk[0], shrunk[1])) * v_t
    };
    let (mut m, mut y, mut momentum) = (Matrix2x3::zeros(), Matrix2x3::zeros(), 1.0f64);
    for _ in 0..500 {
        let gradient = y * bb - wb;
        let next = prox(&(y - step * gradient));
        let next_momentum = f64::midpoint(1.0, (1.0 + 4.0 * momentum * momentum).sqrt());
        y = next + ((momentum - 1.0) / next_momentum) * (next - m);
        let change = (next - m).norm();
        m = next;
        momentum = next_momentum;
        if change <= 1e-15 * m.norm().max(1e-300) {
            break;
        }
    }
    m
}

/// Fits `model` to detected keypoints `points` (pixels, or normalised coordinates) with
/// confidences `weights` (0 ignores a keypoint).
#[must_use]
pub fn fit_weak_perspective(
    model: &ShapeModel,
    points: &[Vector2<f64>],
    weights: &[f64],
    params: &FitParams,
) -> WeakPerspectiveFit {
    let mean: Vec<Vector3<f64>> = model.shape(&[]);
    let m = convex_initialisation(points, &mean, weights);
    let rotation_rows = polar_2x3(&m);
    let svd = m.svd(false, false);
    let scale = svd.singular_values.mean().max(f64::MIN_POSITIVE);
    let translation =
        weighted_mean(points, weights) - scale * rotation_rows * weighted_mean(&mean, weights);
    let start = WeakPerspectiveStart {
        scale,
        rotation_rows,
        translation,
        coefficients: vec![0.0; model.modes.len()],
    };
    refine_weak_perspective(model, points, weights, params, start)
}

/// A weak perspective pose to start block coordinate descent from.
#[derive(Debug, Clone, PartialEq)]
pub struct WeakPerspectiveStart {
    /// Scale, pixels per metre.
    pub scale: f64,
    /// The two orthonormal rows of the rotation.
    pub rotation_rows: Matrix2x3<f64>,
    /// 2D translation, pixels.
    pub translation: Vector2<f64>,
    /// Shape coefficients (one per mode).
    pub coefficients: Vec<f64>,
}

/// Block coordinate descent of the weak perspective objective from `start`.
#[must_use]
pub fn refine_weak_perspective(
    model: &ShapeModel,
    points: &[Vector2<f64>],
    weights: &[f64],
    params: &FitParams,
    start: WeakPerspectiveStart,
) -> WeakPerspectiveFit {
    let n = points.len();
    let k = model.modes.len();
    let mean: Vec<Vector3<f64>> = model.shape(&[]);
    let WeakPerspectiveStart {
        mut scale,
        mut rotation_rows,
        mut translation,
        coefficients: mut c,
    } = start;
    let bases: Vec<Vec<Vector3<f64>>> = model
        .modes
        .iter()
        .map(|b| b.iter().map(|p| Vector3::from(*p)).collect())
        .collect();
    let objective = |s: f64, r: &Matrix2x3<f64>, t: &Vector2<f64>, c: &[f64]| -> f64 {
        let shape = model.shape(c);
        let data: f64 = (0..n)
            .map(|j| weights[j] * (points[j] - s * r * shape[j] - t).norm_squared())
            .sum();
        0.5 * data + 0.5 * params.shape_regularisation * c.iter().map(|x| x * x).sum::<f64>()
    };
    let mut previous = objective(scale, &rotation_rows, &translation, &c);
    let mut iterations = 0;
    for iteration in 0..params.max_iterations {
        iterations = iteration + 1;
        let shape = model.shape(&c);
        // T̄.
        let projected: Vec<Vector2<f64>> =
            shape.iter().map(|p| scale * rotation_rows * p).collect();
        let residuals: Vec<Vector2<f64>> =
            points.iter().zip(&projected).map(|(w, p)| w - p).collect();
        translation = weighted_mean(&residuals, weights);
        let a: Vec<Vector2<f64>> = points.iter().map(|w| w - translation).collect();
        // R̄: majorise–minimise steps on the Stiefel manifold.
        let mut g = Matrix2x3::zeros();
        let mut cc = Matrix3::zeros();
        for j in 0..n {
            g += weights[j] * scale * a[j] * shape[j].transpose();
            cc += weights[j] * scale * scale * shape[j] * shape[j].transpose();
        }
        let l = cc.symmetric_eigenvalues().max();
        for _ in 0..3 {
            rotation_rows = polar_2x3(&(g + rotation_rows * (Matrix3::identity() * l - cc)));
        }
        // s.
        let (mut numerator, mut denominator) = (0.0, 0.0);
        for j in 0..n {
            let p = rotation_rows * shape[j];
            numerator += weights[j] * a[j].dot(&p);
            denominator += weights[j] * p.norm_squared();
        }
        if denominator > 0.0 {
            scale = numerator / denominator;
        }
        // c.
        if k > 0 {
            let mut design = DMatrix::<f64>::zeros(2 * n, k);
            let mut target = DVector::<f64>::zeros(2 * n);
            for j in 0..n {
                let root = weights[j].sqrt();
                let r = a[j] - scale * rotation_rows * mean[j];
                target[2 * j] = root * r.x;
                target[2 * j + 1] = root * r.y;
                for i in 0..k {
                    let b = scale * rotation_rows * bases[i][j];
                    design[(2 * j, i)] = root * b.x;
                    design[(2 * j + 1, i)] = root * b.y;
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
        let current = objective(scale, &rotation_rows, &translation, &c);
        if (previous - current).abs() <= params.tolerance * previous.max(1e-300) {
            previous = current;
            break;
        }
        previous = current;
    }
    let total: f64 = weights.iter().sum::<f64>().max(f64::MIN_POSITIVE);
    let data = 2.0 * previous - params.shape_regularisation * c.iter().map(|x| x * x).sum::<f64>();
    WeakPerspectiveFit {
        scale,
        rotation: complete_rotation(&rotation_rows),
        rotation_rows,
        translation,
        coefficients: c,
        residual_px: (data.max(0.0) / total).sqrt(),
        iterations,
    }
}
