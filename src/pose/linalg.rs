//! Small dense linear algebra for the pose fits: polar factors, weighted Procrustes and
//! the geodesic rotation error.

use nalgebra::{Matrix2x3, Matrix3, Vector3};

/// The geodesic distance between rotations, Δ(R1, R2) = ‖log(R1ᵀR2)‖_F / √2: the angle of
/// the rotation between them, radians.
#[must_use]
pub fn rotation_error_rad(r1: &Matrix3<f64>, r2: &Matrix3<f64>) -> f64 {
    let relative = r1.transpose() * r2;
    // ‖log R‖_F = √2·θ with cos θ = (tr R − 1) / 2; atan2 keeps precision near 0 and π.
    let cos = (relative.trace() - 1.0) / 2.0;
    let axis = Vector3::new(
        relative[(2, 1)] - relative[(1, 2)],
        relative[(0, 2)] - relative[(2, 0)],
        relative[(1, 0)] - relative[(0, 1)],
    );
    let sin = axis.norm() / 2.0;
    sin.atan2(cos)
}

/// The 2×3 matrix with orthonormal rows nearest to `m` (its polar factor U·Vᵀ).
#[must_use]
pub fn polar_2x3(m: &Matrix2x3<f64>) -> Matrix2x3<f64> {
    let svd = m.svd(true, true);
    match (svd.u, svd.v_t) {
        (Some(u), Some(v_t)) => u * v_t,
        _ => Matrix2x3::new(1.0, 0.0, 0.0, 0.0, 1.0, 0.0),
    }
}

/// The rotation R and translation t minimising Σ wⱼ‖pⱼ − (R sⱼ + t)‖² (weighted Kabsch).
#[must_use]
pub fn weighted_procrustes(
    source: &[Vector3<f64>],
    target: &[Vector3<f64>],
    weights: &[f64],
) -> (Matrix3<f64>, Vector3<f64>) {
    let total: f64 = weights.iter().sum::<f64>().max(f64::MIN_POSITIVE);
    let centroid = |points: &[Vector3<f64>]| {
        points
            .iter()
            .zip(weights)
            .fold(Vector3::zeros(), |sum, (p, w)| sum + *w * p)
            / total
    };
    let (source_centre, target_centre) = (centroid(source), centroid(target));
    let mut covariance = Matrix3::zeros();
    for ((s, p), w) in source.iter().zip(target).zip(weights) {
        covariance += *w * (s - source_centre) * (p - target_centre).transpose();
    }
    let svd = covariance.svd(true, true);
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        return (Matrix3::identity(), target_centre - source_centre);
    };
    let v = v_t.transpose();
    let d = (v * u.transpose()).determinant().signum();
    let rotation = v * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d)) * u.transpose();
    (rotation, target_centre - rotation * source_centre)
}

/// Completes two orthonormal rows into a rotation (third row r1 × r2).
#[must_use]
pub fn complete_rotation(rows: &Matrix2x3<f64>) -> Matrix3<f64> {
    let r1 = Vector3::new(rows[(0, 0)], rows[(0, 1)], rows[(0, 2)]);
    let r2 = Vector3::new(rows[(1, 0)], rows[(1, 1)], rows[(1, 2)]);
    let r3 = r1.cross(&r2);
    Matrix3::from_rows(&[r1.transpose(), r2.transpose(), r3.transpose()])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_geodesic_error_is_the_rotation_angle() {
        for angle in [0.0, 1e-7, 0.3, 2.0, 3.1] {
            let r = nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), angle).into_inner();
            let e = rotation_error_rad(&Matrix3::identity(), &r);
            assert!((e - angle).abs() < 1e-12, "{angle}: {e}");
        }
    }
}
