//! Snapping a clicked point to the surface feature a keypoint most likely means: the
//! nearest corner (a mesh vertex where three or more distinct face directions meet), else
//! the nearest point on a crease edge (two faces meeting at more than
//! [`CREASE_ANGLE_DEG`]), else the nearest vertex, within a radius of the click. Surfel
//! maps and point clouds snap to the nearest surfel or point.

use std::collections::BTreeMap;

use glam::{DVec3, Vec3};

use crate::geometry::surface_normal::map_triangles_near;
use crate::model::{Reconstruction, ReconstructionKind};

/// Faces meeting at more than this angle make a crease (an edge a keypoint can sit on),
/// degrees.
pub const CREASE_ANGLE_DEG: f64 = 20.0;

/// An edge's two ends and the normals of the faces along it.
type EdgeFaces = (Vec3, Vec3, Vec<Vec3>);

/// Vertices closer than this are one point of the surface, metres.
const WELD_M: f32 = 1e-4;

/// What a click snapped to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SnapKind {
    /// Three or more faces meet.
    Corner,
    /// Two faces meet at a crease.
    Edge,
    /// A vertex of the surface (no corner or crease near), or a surfel.
    Vertex,
}

impl SnapKind {
    /// The kind in words.
    #[must_use]
    pub fn words(self) -> &'static str {
        match self {
            Self::Corner => "corner",
            Self::Edge => "edge",
            Self::Vertex => "vertex",
        }
    }
}

/// A snapped point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Snap {
    /// Where, world frame, metres.
    pub position_m: DVec3,
    /// What it is.
    pub kind: SnapKind,
    /// How far from the click, metres.
    pub distance_m: f64,
}

/// The feature of `reconstruction` that a click at `point_m` most likely means, within
/// `radius_m`; `None` when nothing is that near.
#[must_use]
pub fn snap_to_feature(
    reconstruction: &Reconstruction,
    point_m: DVec3,
    radius_m: f64,
) -> Option<Snap> {
    let point = point_m.as_vec3();
    let radius = radius_m as f32;
    let p = &reconstruction.positions_m;
    let snap = |position: Vec3, kind| Snap {
        position_m: position.as_dvec3(),
        kind,
        distance_m: f64::from(position.distance(point)),
    };
    if reconstruction.kind != ReconstructionKind::Mesh {
        return p
            .iter()
            .filter(|q| q.distance(point) <= radius)
            .min_by(|a, b| a.distance(point).total_cmp(&b.distance(point)))
            .map(|q| snap(*q, SnapKind::Vertex));
    }
    // The triangles near the click, with their unit normals.
    let near: Vec<([u32; 3], Vec3)> =
        map_triangles_near(reconstruction, point, radius, |t, [a, b, c]| {
            Some((t, (b - a).cross(c - a).try_normalize()?))
        });
    let crease_cos = CREASE_ANGLE_DEG.to_radians().cos() as f32;
    // Vertices by position (meshes often repeat a corner's vertex once per face).
    let key = |v: u32| {
        let q = p[v as usize] / WELD_M;
        [q.x.round() as i64, q.y.round() as i64, q.z.round() as i64]
    };
    let mut at_vertex: BTreeMap<[i64; 3], (Vec3, Vec<Vec3>)> = BTreeMap::new();
    let mut at_edge: BTreeMap<([i64; 3], [i64; 3]), EdgeFaces> = BTreeMap::new();
    for (t, n) in &near {
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            at_vertex
                .entry(key(a))
                .or_insert_with(|| (p[a as usize], Vec::new()))
                .1
                .push(*n);
            let (ka, kb) = (key(a), key(b));
            let edge = if ka <= kb { (ka, kb) } else { (kb, ka) };
            at_edge
                .entry(edge)
                .or_insert_with(|| (p[a as usize], p[b as usize], Vec::new()))
                .2
                .push(*n);
        }
    }
    let distinct = |normals: &[Vec3]| {
        let mut directions: Vec<Vec3> = Vec::new();
        for n in normals {
            if directions.iter().all(|d| d.dot(*n) < crease_cos) {
                directions.push(*n);
            }
        }
        directions.len()
    };
    let nearest = |candidates: Vec<Vec3>, kind| {
        candidates
            .into_iter()
            .filter(|q| q.distance(point) <= radius)
            .min_by(|a, b| a.distance(point).total_cmp(&b.distance(point)))
            .map(|q| snap(q, kind))
    };
    let corners: Vec<Vec3> = at_vertex
        .values()
        .filter(|(_, normals)| distinct(normals) >= 3)
        .map(|(position, _)| *position)
        .collect();
    if let Some(corner) = nearest(corners, SnapKind::Corner) {
        return Some(corner);
    }
    let edge_points: Vec<Vec3> = at_edge
        .values()
        .filter(|(_, _, normals)| normals.len() >= 2 && distinct(normals) >= 2)
        .map(|(a, b, _)| closest_point_on_segment(point, *a, *b))
        .collect();
    if let Some(edge) = nearest(edge_points, SnapKind::Edge) {
        return Some(edge);
    }
    nearest(
        at_vertex.values().map(|(position, _)| *position).collect(),
        SnapKind::Vertex,
    )
}

/// The point of segment (a, b) nearest to `p`.
fn closest_point_on_segment(p: Vec3, a: Vec3, b: Vec3) -> Vec3 {
    let ab = b - a;
    let t = if ab.length_squared() > 0.0 {
        ((p - a).dot(ab) / ab.length_squared()).clamp(0.0, 1.0)
    } else {
        0.0
    };
    a + ab * t
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::BoxScene;

    #[test]
    fn clicks_near_a_box_snap_to_its_corner_its_edge_or_stay_on_its_face() {
        let scene = BoxScene::default();
        let mesh = scene.mesh(4);
        let (lo, hi) = (scene.box_min_m, scene.box_max_m);
        // On the top face, 8 mm and 6 mm from the corner's edges.
        let near_corner = DVec3::new(hi.x - 0.008, hi.y - 0.006, hi.z);
        let snap = snap_to_feature(&mesh, near_corner, 0.02).unwrap();
        assert_eq!(snap.kind, SnapKind::Corner);
        assert!(snap.position_m.distance(hi) < 1e-6, "{snap:?}");
        assert!((snap.distance_m - 0.01).abs() < 1e-6);
        // Mid-edge of the top face's front edge, 5 mm in: onto the edge.
        let near_edge = DVec3::new(f64::midpoint(lo.x, hi.x) + 0.003, hi.y - 0.005, hi.z);
        let snap = snap_to_feature(&mesh, near_edge, 0.02).unwrap();
        assert_eq!(snap.kind, SnapKind::Edge, "{snap:?}");
        assert!((snap.position_m.y - hi.y).abs() < 1e-6 && (snap.position_m.z - hi.z).abs() < 1e-6);
        assert!((snap.position_m.x - near_edge.x).abs() < 1e-6, "{snap:?}");
        // Nothing within the radius of a point in the air.
        assert!(snap_to_feature(&mesh, hi + DVec3::splat(0.1), 0.02).is_none());
    }
}
