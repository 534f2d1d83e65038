//! The object frame kpa defines from an object's 3D keypoints, used by the BOP poses and
//! the keypoint shape model: origin at the keypoints' centroid; axes the principal
//! directions of the keypoints (x the largest spread, z the smallest), each signed so that
//! x points towards the first keypoint and y towards the second (when not perpendicular
//! to them), z = x × y. With fewer than three keypoints, or collinear ones, the axes are
//! the world's.

use glam::{DAffine3, DMat3, DVec3};

/// `world_from_object` for keypoints given in the world frame.
#[must_use]
pub fn world_from_object(keypoints_m: &[DVec3]) -> DAffine3 {
    if keypoints_m.is_empty() {
        return DAffine3::IDENTITY;
    }
    let centroid = keypoints_m.iter().copied().sum::<DVec3>() / keypoints_m.len() as f64;
    if keypoints_m.len() < 3 {
        return DAffine3::from_translation(centroid);
    }
    let mut covariance = nalgebra::Matrix3::<f64>::zeros();
    for p in keypoints_m {
        let d = *p - centroid;
        let d = nalgebra::Vector3::new(d.x, d.y, d.z);
        covariance += d * d.transpose();
    }
    let eigen = nalgebra::SymmetricEigen::new(covariance);
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| eigen.eigenvalues[b].total_cmp(&eigen.eigenvalues[a]));
    let axis = |k: usize| {
        let c = eigen.eigenvectors.column(order[k]);
        DVec3::new(c[0], c[1], c[2]).normalize_or_zero()
    };
    if eigen.eigenvalues[order[1]] <= 1e-12 * eigen.eigenvalues[order[0]].max(1e-300) {
        return DAffine3::from_translation(centroid);
    }
    let sign_towards = |v: DVec3, target: DVec3| {
        if v.dot(target - centroid) < 0.0 {
            -v
        } else {
            v
        }
    };
    let x = sign_towards(axis(0), keypoints_m[0]);
    let y = sign_towards(axis(1), keypoints_m[1]);
    let z = x.cross(y);
    DAffine3::from_mat3_translation(DMat3::from_cols(x, y, z), centroid)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_frame_is_rigid_and_moves_with_the_object() {
        let points = [
            DVec3::new(0.3, 0.0, 0.0),
            DVec3::new(0.0, 0.1, 0.0),
            DVec3::new(-0.3, 0.0, 0.02),
            DVec3::new(0.0, -0.1, 0.05),
        ];
        let frame = world_from_object(&points);
        assert!((frame.matrix3.determinant() - 1.0).abs() < 1e-9);
        let motion = DAffine3::from_rotation_translation(
            glam::DQuat::from_rotation_z(0.7),
            DVec3::new(1.0, 2.0, 3.0),
        );
        let moved: Vec<DVec3> = points.iter().map(|p| motion.transform_point3(*p)).collect();
        let frame_moved = world_from_object(&moved);
        assert!(frame_moved.abs_diff_eq(motion * frame, 1e-9));
    }
}
