//! The surface normal of a reconstruction at a point on (or near) it: what a keypoint gets
//! when its annotation has no normal.
//!
//! For a mesh: the normal of the nearest triangle; when several triangles are nearest
//! within [`TIE_DISTANCE_M`] (a keypoint on an edge or a corner), their area-weighted
//! mean, which bisects the corner. For surfel maps and point clouds: the normal of the
//! nearest surfel, or the mean of those tied within the same distance.

use glam::Vec3;
use rayon::prelude::*;

use crate::model::{Reconstruction, ReconstructionKind};

/// Surfaces this much farther than the nearest still count as nearest, metres.
pub const TIE_DISTANCE_M: f32 = 0.001;

/// The closest point of triangle (a, b, c) to p (Ericson, Real-Time Collision Detection 5.1.5).
#[must_use]
pub fn closest_point_on_triangle(p: Vec3, a: Vec3, b: Vec3, c: Vec3) -> Vec3 {
    let (ab, ac, ap) = (b - a, c - a, p - a);
    let (d1, d2) = (ab.dot(ap), ac.dot(ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return a;
    }
    let bp = p - b;
    let (d3, d4) = (ab.dot(bp), ac.dot(bp));
    if d3 >= 0.0 && d4 <= d3 {
        return b;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return a + ab * (d1 / (d1 - d3));
    }
    let cp = p - c;
    let (d5, d6) = (ab.dot(cp), ac.dot(cp));
    if d6 >= 0.0 && d5 <= d6 {
        return c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return a + ac * (d2 / (d2 - d6));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        return b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)));
    }
    let denominator = 1.0 / (va + vb + vc);
    a + ab * (vb * denominator) + ac * (vc * denominator)
}

/// `f` of each triangle (its index and corners) whose nearest point lies within
/// `radius_m` of `point_m`, in parallel, in triangle order; the triangles `f` returns
/// `None` for are left out.
pub fn map_triangles_near<T: Send>(
    reconstruction: &Reconstruction,
    point_m: Vec3,
    radius_m: f32,
    f: impl Fn([u32; 3], [Vec3; 3]) -> Option<T> + Sync,
) -> Vec<T> {
    let p = &reconstruction.positions_m;
    reconstruction
        .triangles
        .par_iter()
        .with_min_len(8192)
        .filter_map(|t| {
            let [a, b, c] = t.map(|i| p[i as usize]);
            if closest_point_on_triangle(point_m, a, b, c).distance(point_m) > radius_m {
                return None;
            }
            f(*t, [a, b, c])
        })
        .collect()
}

/// The outward unit normal of the surface nearest to `point_m`, with the distance to that
/// surface; `None` for an empty reconstruction or one without usable normals there.
#[must_use]
pub fn surface_normal_near(reconstruction: &Reconstruction, point_m: Vec3) -> Option<(Vec3, f32)> {
    // (distance, weighted normal) of every primitive; then keep the nearest and its ties.
    let candidates: Vec<(f32, Vec3)> = match reconstruction.kind {
        ReconstructionKind::Mesh => reconstruction
            .triangles
            .par_iter()
            .with_min_len(8192)
            .map(|t| {
                let [a, b, c] = t.map(|i| reconstruction.positions_m[i as usize]);
                let distance = closest_point_on_triangle(point_m, a, b, c).distance(point_m);
                // The cross product's length is twice the area: an area-weighted normal.
                (distance, (b - a).cross(c - a))
            })
            .collect(),
        ReconstructionKind::Surfels | ReconstructionKind::PointCloud => reconstruction
            .positions_m
            .par_iter()
            .zip(reconstruction.normals.par_iter())
            .map(|(p, n)| (p.distance(point_m), *n))
            .collect(),
    };
    let nearest = candidates.iter().map(|c| c.0).fold(f32::INFINITY, f32::min);
    if !nearest.is_finite() {
        return None;
    }
    let sum = candidates
        .iter()
        .filter(|c| c.0 <= nearest + TIE_DISTANCE_M)
        .fold(Vec3::ZERO, |s, c| s + c.1);
    let normal = sum.normalize_or_zero();
    (normal != Vec3::ZERO).then_some((normal, nearest))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::BoxScene;

    #[test]
    fn closest_points_on_a_triangle() {
        let (a, b, c) = (Vec3::ZERO, Vec3::X, Vec3::Y);
        let inside = closest_point_on_triangle(Vec3::new(0.2, 0.2, 1.0), a, b, c);
        assert!(
            inside.abs_diff_eq(Vec3::new(0.2, 0.2, 0.0), 1e-6),
            "{inside}"
        );
        assert_eq!(
            closest_point_on_triangle(Vec3::new(-1.0, -1.0, 0.0), a, b, c),
            a
        );
        assert_eq!(
            closest_point_on_triangle(Vec3::new(0.5, -1.0, 0.0), a, b, c),
            Vec3::new(0.5, 0.0, 0.0)
        );
        let on_hypotenuse = closest_point_on_triangle(Vec3::new(1.0, 1.0, 0.0), a, b, c);
        assert!(on_hypotenuse.abs_diff_eq(Vec3::new(0.5, 0.5, 0.0), 1e-6));
    }

    #[test]
    fn a_box_corner_gets_the_bisector_and_a_face_point_the_face_normal() {
        let scene = BoxScene::default();
        let mesh = scene.mesh(1);
        let top_corner = scene.box_max_m.as_vec3();
        let (normal, distance) = surface_normal_near(&mesh, top_corner).unwrap();
        assert!(distance < 1e-6);
        // The corner of three faces with equal-area halves: the (1, 1, 1) diagonal, tilted
        // by the faces' unequal areas, but in the positive octant.
        assert!(
            normal.x > 0.2 && normal.y > 0.2 && normal.z > 0.2,
            "{normal}"
        );
        let on_top = Vec3::new(0.0, 0.0, scene.box_max_m.z as f32 + 0.002);
        let (normal, _) = surface_normal_near(&mesh, on_top).unwrap();
        assert!(normal.abs_diff_eq(Vec3::Z, 1e-6), "{normal}");
    }
}
