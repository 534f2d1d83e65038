//! Rigid poses. A pose is always named for what it maps: `world_from_camera` takes a point
//! in the camera frame to the world frame, so `point_in_world = world_from_camera *
//! point_in_camera` reads right.
//!
//! ```
//! use glam::DVec3;
//! // TUM line "t tx ty tz qx qy qz qw": a camera 1 m along world x, not rotated.
//! let world_from_camera = kpa::model::pose_from_tum([1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]).unwrap();
//! assert_eq!(world_from_camera.transform_point3(DVec3::ZERO), DVec3::new(1.0, 0.0, 0.0));
//! ```

use glam::{DAffine3, DMat3, DQuat, DVec3};

/// How far a quaternion's norm may be from 1 before it is rejected rather than normalised.
/// Files written with 4 decimals have norms off by ~1e-4; a norm off by more than 1% means
/// the columns are not a quaternion.
pub const QUATERNION_NORM_TOLERANCE: f64 = 1e-2;

/// How far RᵀR may be from the identity (max abs entry) for a 4×4 pose to count as rigid.
pub const ROTATION_ORTHONORMALITY_TOLERANCE: f64 = 1e-3;

/// Why numbers do not form a rigid pose.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PoseError {
    /// A value is NaN or infinite (trackers write `-inf` or `nan` when they lose track).
    #[error("pose has non-finite values")]
    NonFinite,
    /// The quaternion's norm is far from 1.
    #[error("quaternion norm {norm:.6} is far from 1 (tolerance {QUATERNION_NORM_TOLERANCE})")]
    QuaternionNorm {
        /// The norm found.
        norm: f64,
    },
    /// The 3×3 block of a matrix pose is not a rotation.
    #[error(
        "rotation block is not orthonormal with determinant +1 (max |RᵀR − I| = {deviation:.2e}, det = {determinant:.4})"
    )]
    NotRotation {
        /// Largest absolute entry of RᵀR − I.
        deviation: f64,
        /// Determinant of the block.
        determinant: f64,
    },
    /// The last row of a 4×4 matrix is not `0 0 0 1`.
    #[error("last row of the 4×4 matrix is {0:?}, expected [0, 0, 0, 1]")]
    LastRow([f64; 4]),
}

/// Builds `world_from_camera` from a TUM/ElasticFusion translation and quaternion
/// `(qx, qy, qz, qw)`; small norm errors are normalised away.
pub fn pose_from_tum(
    translation: [f64; 3],
    quaternion_xyzw: [f64; 4],
) -> Result<DAffine3, PoseError> {
    if translation
        .iter()
        .chain(&quaternion_xyzw)
        .any(|v| !v.is_finite())
    {
        return Err(PoseError::NonFinite);
    }
    let q = DQuat::from_array(quaternion_xyzw);
    let norm = q.length();
    if (norm - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
        return Err(PoseError::QuaternionNorm { norm });
    }
    Ok(DAffine3::from_rotation_translation(
        q / norm,
        DVec3::from_array(translation),
    ))
}

/// Builds a pose from a row-major 4×4 matrix, checking that it is rigid.
pub fn pose_from_matrix_rows(rows: [[f64; 4]; 4]) -> Result<DAffine3, PoseError> {
    if rows.iter().flatten().any(|v| !v.is_finite()) {
        return Err(PoseError::NonFinite);
    }
    let last = rows[3];
    if (last[0].abs() + last[1].abs() + last[2].abs() + (last[3] - 1.0).abs()) > 1e-9 {
        return Err(PoseError::LastRow(last));
    }
    let rotation = DMat3::from_cols(
        DVec3::new(rows[0][0], rows[1][0], rows[2][0]),
        DVec3::new(rows[0][1], rows[1][1], rows[2][1]),
        DVec3::new(rows[0][2], rows[1][2], rows[2][2]),
    );
    let gram = rotation.transpose() * rotation - DMat3::IDENTITY;
    let deviation = gram
        .to_cols_array()
        .iter()
        .fold(0.0_f64, |m, v| m.max(v.abs()));
    let determinant = rotation.determinant();
    if deviation > ROTATION_ORTHONORMALITY_TOLERANCE || determinant <= 0.0 {
        return Err(PoseError::NotRotation {
            deviation,
            determinant,
        });
    }
    Ok(DAffine3::from_mat3_translation(
        rotation,
        DVec3::new(rows[0][3], rows[1][3], rows[2][3]),
    ))
}

/// The quaternion `(qx, qy, qz, qw)` and translation of a rigid pose, as TUM lines store it.
#[must_use]
pub fn pose_to_tum(pose: &DAffine3) -> ([f64; 3], [f64; 4]) {
    let q = DQuat::from_mat3(&pose.matrix3).normalize();
    // A canonical sign keeps files stable.
    let q = if q.w < 0.0 { -q } else { q };
    (pose.translation.to_array(), q.to_array())
}

/// A pose as a row-major 4×4 matrix, as kpa's JSON files write poses.
#[must_use]
pub fn pose_to_rows(pose: &DAffine3) -> [[f64; 4]; 4] {
    let m = glam::DMat4::from(*pose);
    std::array::from_fn(|r| m.row(r).to_array())
}

/// A pose from a row-major 4×4 matrix written by [`pose_to_rows`] (not checked for
/// rigidity; use [`pose_from_matrix_rows`] for input from users).
#[must_use]
pub fn pose_from_rows(rows: &[[f64; 4]; 4]) -> DAffine3 {
    DAffine3::from_mat4(glam::DMat4::from_cols_array_2d(rows).transpose())
}
