//! The pose bench's baseline: OpenCV's `solvePnPRansac` with its defaults, reimplemented
//! (OpenCV is not installed here): EPnP (Lepetit, Moreno-Noguer and Fua 2009: four
//! control points, the null space of the 2n×12 projection system, betas for one, two and
//! three null vectors refined by Gauss–Newton on the control points' distances) on
//! samples of 5 points, inliers within 8 px, up to 100 iterations with the adaptive count
//! for 99% confidence, then EPnP on all inliers polished by Gauss–Newton on the
//! reprojection error (OpenCV's LM), on the rigid mean shape with uniform weights.

use kpa::model::Intrinsics;
use kpa::pose::ShapeModel;
use kpa::pose::full_perspective::refine_full_perspective;
use kpa::pose::linalg::weighted_procrustes;
use kpa::pose::weak_perspective::FitParams;
use nalgebra::{DMatrix, Matrix3, SMatrix, SVector, Vector2, Vector3, Vector4};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Reprojection threshold of an inlier, pixels (OpenCV's default).
const INLIER_PX: f64 = 8.0;
/// Most RANSAC iterations (OpenCV's default).
const MAX_ITERATIONS: usize = 100;
/// Points per sample (OpenCV's for EPnP).
const SAMPLE: usize = 5;

fn project(
    k: &Intrinsics,
    r: &Matrix3<f64>,
    t: &Vector3<f64>,
    p: &Vector3<f64>,
) -> Option<Vector2<f64>> {
    let q = r * p + t;
    (q.z > 0.0).then(|| Vector2::new(k.fx_px * q.x / q.z + k.cx_px, k.fy_px * q.y / q.z + k.cy_px))
}

/// EPnP on the given correspondences (at least 4).
pub fn epnp(
    world: &[Vector3<f64>],
    pixels: &[Vector2<f64>],
    k: &Intrinsics,
) -> Option<(Matrix3<f64>, Vector3<f64>)> {
    let n = world.len();
    if n < 4 {
        return None;
    }
    // Control points: the centroid and the principal axes scaled by their spread.
    let c0 = world.iter().fold(Vector3::zeros(), |s, p| s + p) / n as f64;
    let mut covariance = Matrix3::zeros();
    for p in world {
        covariance += (p - c0) * (p - c0).transpose();
    }
    covariance /= n as f64;
    let eigen = covariance.symmetric_eigen();
    let mut control = [c0; 4];
    for i in 0..3 {
        control[i + 1] = c0 + eigen.eigenvalues[i].max(1e-12).sqrt() * eigen.eigenvectors.column(i);
    }
    let basis = Matrix3::from_columns(&[control[1] - c0, control[2] - c0, control[3] - c0]);
    let inverse = basis.try_inverse()?;
    let alphas: Vec<Vector4<f64>> = world
        .iter()
        .map(|p| {
            let a = inverse * (p - c0);
            Vector4::new(1.0 - a.x - a.y - a.z, a.x, a.y, a.z)
        })
        .collect();
    let mut m = DMatrix::<f64>::zeros(2 * n, 12);
    for (i, (a, u)) in alphas.iter().zip(pixels).enumerate() {
        for j in 0..4 {
            m[(2 * i, 3 * j)] = a[j] * k.fx_px;
            m[(2 * i, 3 * j + 2)] = a[j] * (k.cx_px - u.x);
            m[(2 * i + 1, 3 * j + 1)] = a[j] * k.fy_px;
            m[(2 * i + 1, 3 * j + 2)] = a[j] * (k.cy_px - u.y);
        }
    }
    let mtm = SMatrix::<f64, 12, 12>::from_iterator((m.transpose() * &m).iter().copied());
    let eigen = mtm.symmetric_eigen();
    let mut order: Vec<usize> = (0..12).collect();
    order.sort_by(|a, b| eigen.eigenvalues[*a].total_cmp(&eigen.eigenvalues[*b]));
    let null: Vec<SVector<f64, 12>> = order[..4]
        .iter()
        .map(|&i| eigen.eigenvectors.column(i).into_owned())
        .collect();
    let pairs = [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)];
    let rho: Vec<f64> = pairs
        .iter()
        .map(|&(a, b)| (control[a] - control[b]).norm_squared())
        .collect();
    let point = |v: &SVector<f64, 12>, j: usize| Vector3::new(v[3 * j], v[3 * j + 1], v[3 * j + 2]);
    // L (6×10): each pair's squared distance as a quadratic form in the betas.
    let mut l = DMatrix::<f64>::zeros(6, 10);
    for (row, &(a, b)) in pairs.iter().enumerate() {
        let d: Vec<Vector3<f64>> = null.iter().map(|v| point(v, a) - point(v, b)).collect();
        let entries = [
            d[0].dot(&d[0]),
            2.0 * d[0].dot(&d[1]),
            d[1].dot(&d[1]),
            2.0 * d[0].dot(&d[2]),
            2.0 * d[1].dot(&d[2]),
            d[2].dot(&d[2]),
            2.0 * d[0].dot(&d[3]),
            2.0 * d[1].dot(&d[3]),
            2.0 * d[2].dot(&d[3]),
            d[3].dot(&d[3]),
        ];
        for (col, e) in entries.iter().enumerate() {
            l[(row, col)] = *e;
        }
    }
    let rho_vector = nalgebra::DVector::from_vec(rho.clone());
    let solve = |columns: &[usize]| -> Option<Vec<f64>> {
        let sub = DMatrix::from_fn(6, columns.len(), |r, c| l[(r, columns[c])]);
        let solution = sub.svd(true, true).solve(&rho_vector, 1e-12).ok()?;
        Some(solution.iter().copied().collect())
    };
    let mut candidates: Vec<[f64; 4]> = Vec::new();
    // One null vector (with all four products of the first): B11, B12, B13, B14.
    if let Some(b) = solve(&[0, 1, 3, 6]) {
        let sign = if b[0] < 0.0 { -1.0 } else { 1.0 };
        let b1 = (sign * b[0]).sqrt();
        if b1 > 0.0 {
            candidates.push([b1, sign * b[1] / b1, sign * b[2] / b1, sign * b[3] / b1]);
        }
    }
    // Two: B11, B12, B22.
    if let Some(b) = solve(&[0, 1, 2]) {
        let sign = if b[0] < 0.0 { -1.0 } else { 1.0 };
        let (b11, b12, b22) = (sign * b[0], sign * b[1], sign * b[2]);
        let b1 = b11.max(0.0).sqrt();
        let b2 = b22.max(0.0).sqrt() * if b12 < 0.0 { -1.0 } else { 1.0 };
        candidates.push([b1, b2, 0.0, 0.0]);
    }
    // Three: B11, B12, B22, B13, B23.
    if let Some(b) = solve(&[0, 1, 2, 3, 4]) {
        let sign = if b[0] < 0.0 { -1.0 } else { 1.0 };
        let (b11, b12, b22, b13) = (sign * b[0], sign * b[1], sign * b[2], sign * b[3]);
        let b1 = b11.max(0.0).sqrt();
        let b2 = b22.max(0.0).sqrt() * if b12 < 0.0 { -1.0 } else { 1.0 };
        let b3 = if b1 > 0.0 { b13 / b1 } else { 0.0 };
        candidates.push([b1, b2, b3, 0.0]);
    }
    let mut best: Option<(f64, Matrix3<f64>, Vector3<f64>)> = None;
    for betas in candidates {
        let betas = refine_betas(&l, &rho, betas);
        let mut x = SVector::<f64, 12>::zeros();
        for (beta, v) in betas.iter().zip(&null) {
            x += *beta * v;
        }
        let mut camera: Vec<Vector3<f64>> = alphas
            .iter()
            .map(|a| (0..4).fold(Vector3::zeros(), |s, j| s + a[j] * point(&x, j)))
            .collect();
        if camera.iter().map(|p| p.z).sum::<f64>() < 0.0 {
            for p in &mut camera {
                *p = -*p;
            }
        }
        let (r, t) = weighted_procrustes(world, &camera, &vec![1.0; n]);
        let error: f64 = world
            .iter()
            .zip(pixels)
            .map(|(p, u)| project(k, &r, &t, p).map_or(f64::INFINITY, |q| (q - u).norm()))
            .sum();
        if error.is_finite() && best.as_ref().is_none_or(|b| error < b.0) {
            best = Some((error, r, t));
        }
    }
    best.map(|(_, r, t)| (r, t))
}

/// Gauss–Newton on the betas: the control points' camera distances should equal their
/// world distances.
fn refine_betas(l: &DMatrix<f64>, rho: &[f64], mut betas: [f64; 4]) -> [f64; 4] {
    // L's columns: the products βa·βb in this order.
    const PRODUCTS: [(usize, usize); 10] = [
        (0, 0),
        (0, 1),
        (1, 1),
        (0, 2),
        (1, 2),
        (2, 2),
        (0, 3),
        (1, 3),
        (2, 3),
        (3, 3),
    ];
    for _ in 0..5 {
        let b = betas;
        let mut jacobian = DMatrix::<f64>::zeros(6, 4);
        let mut residual = nalgebra::DVector::<f64>::zeros(6);
        for row in 0..6 {
            let mut value = 0.0;
            for (p, &(x, y)) in PRODUCTS.iter().enumerate() {
                value += l[(row, p)] * b[x] * b[y];
                jacobian[(row, x)] += l[(row, p)] * b[y];
                jacobian[(row, y)] += l[(row, p)] * b[x];
            }
            residual[row] = rho[row] - value;
        }
        let Ok(step) = jacobian.svd(true, true).solve(&residual, 1e-12) else {
            break;
        };
        for i in 0..4 {
            betas[i] += step[i];
        }
    }
    betas
}

/// RANSAC + EPnP with OpenCV's defaults, then the polish on the inliers; uniform weights.
pub fn solve_pnp_ransac(
    model: &ShapeModel,
    pixels: &[Vector2<f64>],
    labelled: &[bool],
    k: &Intrinsics,
    seed: u64,
) -> Option<(Matrix3<f64>, Vector3<f64>)> {
    let world: Vec<Vector3<f64>> = model.shape(&[]);
    let usable: Vec<usize> = (0..pixels.len()).filter(|&j| labelled[j]).collect();
    if usable.len() < SAMPLE {
        return None;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let inliers_of = |r: &Matrix3<f64>, t: &Vector3<f64>| -> Vec<usize> {
        usable
            .iter()
            .copied()
            .filter(|&j| {
                project(k, r, t, &world[j]).is_some_and(|q| (q - pixels[j]).norm() < INLIER_PX)
            })
            .collect()
    };
    let mut best: Vec<usize> = Vec::new();
    let mut iterations = MAX_ITERATIONS;
    let mut iteration = 0;
    while iteration < iterations {
        iteration += 1;
        let mut sample: Vec<usize> = Vec::with_capacity(SAMPLE);
        while sample.len() < SAMPLE {
            let j = usable[rng.random_range(0..usable.len())];
            if !sample.contains(&j) {
                sample.push(j);
            }
        }
        let w: Vec<Vector3<f64>> = sample.iter().map(|&j| world[j]).collect();
        let p: Vec<Vector2<f64>> = sample.iter().map(|&j| pixels[j]).collect();
        let Some((r, t)) = epnp(&w, &p, k) else {
            continue;
        };
        let inliers = inliers_of(&r, &t);
        if inliers.len() > best.len() {
            best = inliers;
            let fraction = best.len() as f64 / usable.len() as f64;
            let miss = 1.0 - fraction.powi(SAMPLE as i32);
            if miss <= 0.0 {
                iterations = iteration;
            } else {
                let needed = (0.01f64.ln() / miss.ln()).ceil();
                if needed.is_finite() {
                    iterations = iterations.min(needed.max(1.0) as usize);
                }
            }
        }
    }
    if best.len() < SAMPLE {
        return None;
    }
    let w: Vec<Vector3<f64>> = best.iter().map(|&j| world[j]).collect();
    let p: Vec<Vector2<f64>> = best.iter().map(|&j| pixels[j]).collect();
    let (r, t) = epnp(&w, &p, k)?;
    let rigid = ShapeModel {
        modes: Vec::new(),
        ..model.clone()
    };
    let weights: Vec<f64> = (0..pixels.len())
        .map(|j| f64::from(u8::from(best.contains(&j))))
        .collect();
    let fit = refine_full_perspective(
        &rigid,
        pixels,
        &weights,
        k,
        &FitParams::default(),
        (r, t, Vec::new()),
    );
    Some((fit.rotation, fit.translation_m))
}
