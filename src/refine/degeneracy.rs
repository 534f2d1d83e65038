//! Which directions of a point-to-plane ICP update the geometry constrains, judged one
//! direction at a time (after Zhang, Kaess & Singh 2016, "On degeneracy of
//! optimization-based state estimation problems").
//!
//! An update `ξ = (ω, t)` turns the estimated camera frame by `ω` about a pivot (the
//! centroid of the measured points) and moves it by `t`. In *scaled* units a rotation
//! counts as the displacement it causes at the lever arm `L` (the points' RMS distance from
//! the pivot): the Jacobian of a residual is `[((q − c) × n) / L, n]`. Divided by the sum of
//! the residual weights, the normal matrix then has eigenvalues between 0 and about 1 that
//! depend on neither the number of points nor the object's size nor its distance: the
//! eigenvalue of a translation direction `d` is the weighted mean of `(n·d)²` over the
//! correspondences, so 1 when every normal points along `d` and near 0 when the surface
//! slides freely along it (a plane, with the few degrees of normal noise a fused
//! reconstruction has). That eigenvalue is the direction's *strength*.
//!
//! A direction is constrained when its strength reaches the minimum; ICP moves the pose
//! only along constrained directions and keeps the trajectory's value along the others,
//! where the measured and the reconstructed surfaces cannot tell drift from the small
//! differences between them.

use nalgebra::{Matrix6, SymmetricEigen, Vector6};
use serde::{Deserialize, Serialize};

/// Whether an eigen-direction of the update is mostly a turn or mostly a shift.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DirectionKind {
    /// Mostly a translation along `axis_in_camera`.
    Translation,
    /// Mostly a rotation about `axis_in_camera` through the measured points' centroid.
    Rotation,
}

/// One of the six eigen-directions of an ICP update, as the last iteration saw it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DirectionStatus {
    /// Turn or shift.
    pub kind: DirectionKind,
    /// Unit axis of the dominant part, estimated camera frame (x right, y down, z forward).
    pub axis_in_camera: [f64; 3],
    /// Normalised eigenvalue (see the module's documentation): 0 free, 1 fully constrained.
    pub strength: f64,
    /// Whether ICP corrected the pose along this direction.
    pub corrected: bool,
}

/// The eigen-decomposition of one iteration's scaled normal matrix and what it allows.
pub struct Constraints {
    eigen: SymmetricEigen<f64, nalgebra::U6>,
    weight_sum: f64,
    min_strength: f64,
}

impl Constraints {
    /// Analyses `normal_matrix` (scaled units, summed over correspondences with weights
    /// adding up to `weight_sum`); `None` when it holds no information.
    #[must_use]
    pub fn new(normal_matrix: &Matrix6<f64>, weight_sum: f64, min_strength: f64) -> Option<Self> {
        if weight_sum.is_nan() || weight_sum <= 0.0 || normal_matrix.iter().any(|x| !x.is_finite())
        {
            return None;
        }
        Some(Self {
            eigen: SymmetricEigen::new(*normal_matrix),
            weight_sum,
            min_strength,
        })
    }

    fn strength(&self, i: usize) -> f64 {
        (self.eigen.eigenvalues[i] / self.weight_sum).max(0.0)
    }

    fn constrained(&self, i: usize) -> bool {
        self.strength(i) >= self.min_strength
    }

    /// How many of the six directions are constrained.
    #[must_use]
    pub fn constrained_count(&self) -> usize {
        (0..6).filter(|&i| self.constrained(i)).count()
    }

    /// The strength of the best-constrained direction.
    #[must_use]
    pub fn strongest(&self) -> f64 {
        (0..6).map(|i| self.strength(i)).fold(0.0, f64::max)
    }

    /// The Gauss-Newton step for right-hand side `rhs` (scaled units), solved along the
    /// constrained directions and zero along the others.
    #[must_use]
    pub fn step(&self, rhs: &Vector6<f64>) -> Vector6<f64> {
        let mut step = Vector6::zeros();
        for i in (0..6).filter(|&i| self.constrained(i)) {
            let direction = self.eigen.eigenvectors.column(i);
            step += direction * (direction.dot(rhs) / self.eigen.eigenvalues[i]);
        }
        step
    }

    /// `xi` (scaled units) with its parts along unconstrained directions removed.
    #[must_use]
    pub fn project(&self, xi: &Vector6<f64>) -> Vector6<f64> {
        let mut kept = Vector6::zeros();
        for i in (0..6).filter(|&i| self.constrained(i)) {
            let direction = self.eigen.eigenvectors.column(i);
            kept += direction * direction.dot(xi);
        }
        kept
    }

    /// The six directions, strongest first.
    #[must_use]
    pub fn statuses(&self) -> [DirectionStatus; 6] {
        let mut order: [usize; 6] = [0, 1, 2, 3, 4, 5];
        order.sort_by(|&a, &b| self.strength(b).total_cmp(&self.strength(a)));
        order.map(|i| {
            let v = self.eigen.eigenvectors.column(i);
            let rotation = nalgebra::Vector3::new(v[0], v[1], v[2]);
            let translation = nalgebra::Vector3::new(v[3], v[4], v[5]);
            let (kind, part) = if rotation.norm_squared() > translation.norm_squared() {
                (DirectionKind::Rotation, rotation)
            } else {
                (DirectionKind::Translation, translation)
            };
            let mut axis = part.normalize();
            // One sign per axis, so that reports compare: the largest component positive.
            let largest = axis
                .iter()
                .copied()
                .fold(0.0_f64, |a, b| if b.abs() > a.abs() { b } else { a });
            if largest < 0.0 {
                axis = -axis;
            }
            DirectionStatus {
                kind,
                axis_in_camera: [axis.x, axis.y, axis.z],
                strength: self.strength(i),
                corrected: self.constrained(i),
            }
        })
    }

    /// Weakest over strongest strength: 1 when every direction is constrained alike.
    #[must_use]
    pub fn conditioning(&self) -> f64 {
        let strongest = self.strongest();
        if strongest > 0.0 {
            (0..6)
                .map(|i| self.strength(i))
                .fold(f64::INFINITY, f64::min)
                / strongest
        } else {
            0.0
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The scaled normal matrix of unit-weight correspondences `(point − pivot, normal)`.
    fn normal_matrix(pairs: &[([f64; 3], [f64; 3])], lever_arm_m: f64) -> Matrix6<f64> {
        let mut h = Matrix6::zeros();
        for (p, n) in pairs {
            let p = nalgebra::Vector3::from(*p);
            let n = nalgebra::Vector3::from(*n);
            let m = p.cross(&n) / lever_arm_m;
            let j = Vector6::new(m.x, m.y, m.z, n.x, n.y, n.z);
            h += j * j.transpose();
        }
        h
    }

    #[test]
    fn a_plane_constrains_its_normal_and_its_two_tilts_only() {
        // A 20 × 20 grid on z = 0 with normal +z.
        let pairs: Vec<_> = (0..400)
            .map(|i| {
                let (x, y) = (f64::from(i % 20) - 9.5, f64::from(i / 20) - 9.5);
                ([x * 0.01, y * 0.01, 0.0], [0.0, 0.0, 1.0])
            })
            .collect();
        let lever = (2.0 * (0.01_f64 * 5.77).powi(2)).sqrt();
        let c = Constraints::new(&normal_matrix(&pairs, lever), 400.0, 0.02).unwrap();
        assert_eq!(c.constrained_count(), 3);
        let statuses = c.statuses();
        // z translation has strength 1; the two tilts share the lever arm's spread.
        assert_eq!(statuses[0].kind, DirectionKind::Translation);
        assert!((statuses[0].strength - 1.0).abs() < 1e-9);
        assert!(statuses[0].axis_in_camera[2] > 0.999);
        for s in &statuses[1..3] {
            assert_eq!(s.kind, DirectionKind::Rotation);
            assert!((s.strength - 0.5).abs() < 0.01, "{}", s.strength);
        }
        for s in &statuses[3..] {
            assert!(!s.corrected && s.strength < 1e-12);
        }
        // A step asked to slide along the plane does not; one along z does.
        let slide = c.step(&Vector6::new(0.0, 0.0, 0.0, 1.0, 0.0, 0.0));
        assert!(slide.norm() < 1e-12);
        let lift = c.step(&Vector6::new(0.0, 0.0, 0.0, 0.0, 0.0, 400.0));
        assert!((lift[5] - 1.0).abs() < 1e-9);
        // Projection keeps the constrained part of a motion.
        let kept = c.project(&Vector6::new(0.0, 0.0, 0.3, 0.2, 0.1, 0.05));
        assert!((kept - Vector6::new(0.0, 0.0, 0.0, 0.0, 0.0, 0.05)).norm() < 1e-9);
    }

    #[test]
    fn a_corner_of_three_faces_constrains_every_direction() {
        let mut pairs = Vec::new();
        for i in 0..100 {
            let (a, b) = (f64::from(i % 10) * 0.01, f64::from(i / 10) * 0.01);
            pairs.push(([a, b, 0.0], [0.0, 0.0, 1.0]));
            pairs.push(([a, 0.0, b], [0.0, 1.0, 0.0]));
            pairs.push(([0.0, a, b], [1.0, 0.0, 0.0]));
        }
        // Pivot at the centroid.
        let centroid = pairs.iter().fold([0.0; 3], |s, (p, _)| {
            [
                s[0] + p[0] / 300.0,
                s[1] + p[1] / 300.0,
                s[2] + p[2] / 300.0,
            ]
        });
        let centred: Vec<_> = pairs
            .iter()
            .map(|(p, n)| {
                (
                    [p[0] - centroid[0], p[1] - centroid[1], p[2] - centroid[2]],
                    *n,
                )
            })
            .collect();
        let lever = (centred
            .iter()
            .map(|(p, _)| p[0] * p[0] + p[1] * p[1] + p[2] * p[2])
            .sum::<f64>()
            / 300.0)
            .sqrt();
        let c = Constraints::new(&normal_matrix(&centred, lever), 300.0, 0.02).unwrap();
        assert_eq!(c.constrained_count(), 6);
        assert!(c.conditioning() > 0.05, "{}", c.conditioning());
    }

    #[test]
    fn an_empty_or_broken_matrix_holds_no_information() {
        assert!(Constraints::new(&Matrix6::zeros(), 0.0, 0.02).is_none());
        let mut h = Matrix6::identity();
        h[(0, 0)] = f64::NAN;
        assert!(Constraints::new(&h, 1.0, 0.02).is_none());
    }
}
