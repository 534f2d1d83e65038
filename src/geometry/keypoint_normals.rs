//! The surface around a keypoint as its normal test sees it: the distinct directions the
//! reconstruction faces within a radius of the keypoint. Keypoints sit on corners and
//! edges, where one normal (the nearest triangle's, or the face a click hit) belongs to
//! one face only; that face can be edge-on while the corner is in plain view. The paper's
//! test `v·n > τ` is applied to every direction here, and the keypoint is occluded by its
//! own surface only when the surface faces away everywhere around it.
//!
//! Each triangle (or surfel) whose nearest point lies within the radius contributes its
//! normal, weighted by its area inside the radius (triangles: the part of the ball's disc
//! in their plane that they cover, sampled; surfels: their disc area, or 1 without
//! radii), so that a face merely touching the ball's rim counts for nothing. Normals within
//! [`CLUSTER_ANGLE_DEG`] of each other form one direction; directions with less than
//! [`MIN_SHARE`] of the total weight are noise (a reconstruction's rough patch) and are
//! dropped.

use glam::{DVec3, Vec3};
use rayon::prelude::*;

use crate::geometry::surface_normal::{closest_point_on_triangle, map_triangles_near};
use crate::model::{Reconstruction, ReconstructionKind};

/// Normals this close in angle are one direction of the surface, degrees.
pub const CLUSTER_ANGLE_DEG: f64 = 20.0;

/// A direction with less than this share of the surface's weight around the keypoint is
/// dropped as noise.
pub const MIN_SHARE: f64 = 0.08;

/// Rings and sectors of the polar grid that measures a triangle's area inside the ball.
const DISC_RINGS: usize = 4;
const DISC_SECTORS: usize = 12;

/// A primitive of the reconstruction near a point, with its distance to the point.
enum Near {
    /// A triangle's corners.
    Triangle([Vec3; 3]),
    /// A surfel (or point): its index, its normal and its radius, when known.
    Surfel {
        index: u32,
        normal: Vec3,
        radius_m: Option<f32>,
    },
}

/// The primitives within `radius_m` of `point`, with their distances, in one scan of the
/// reconstruction.
fn gather(reconstruction: &Reconstruction, point: Vec3, radius_m: f32) -> Vec<(f32, Near)> {
    match reconstruction.kind {
        ReconstructionKind::Mesh => {
            map_triangles_near(reconstruction, point, radius_m, |_, corners| {
                let [a, b, c] = corners;
                let distance = closest_point_on_triangle(point, a, b, c).distance(point);
                Some((distance, Near::Triangle(corners)))
            })
        }
        ReconstructionKind::Surfels | ReconstructionKind::PointCloud => reconstruction
            .positions_m
            .par_iter()
            .enumerate()
            .with_min_len(8192)
            .filter_map(|(i, centre)| {
                let distance = centre.distance(point);
                (distance <= radius_m).then(|| {
                    let surfel = Near::Surfel {
                        index: i as u32,
                        normal: reconstruction.normals.get(i).copied().unwrap_or(Vec3::ZERO),
                        radius_m: reconstruction
                            .radii_m
                            .as_ref()
                            .and_then(|r| r.get(i))
                            .copied(),
                    };
                    (distance, surfel)
                })
            })
            .collect(),
    }
}

/// The spacing of the surface among `near` within `radius_m`: the median shortest edge
/// of the triangles (long thin triangles along a flat side do not make a surface
/// coarse), or the median surfel radius; `None` where nothing is that near, or for
/// points without radii.
fn resolution_m(near: &[(f32, Near)], radius_m: f32) -> Option<f64> {
    let mut spacings: Vec<f32> = near
        .iter()
        .filter(|(d, _)| *d <= radius_m)
        .filter_map(|(_, primitive)| match primitive {
            Near::Triangle([a, b, c]) => {
                Some(a.distance(*b).min(b.distance(*c)).min(c.distance(*a)))
            }
            Near::Surfel { radius_m, .. } => *radius_m,
        })
        .collect();
    if spacings.is_empty() {
        return None;
    }
    spacings.sort_by(f32::total_cmp);
    Some(f64::from(spacings[spacings.len() / 2]))
}

/// The distinct directions of the surface among `near` within `radius_m` of `point`.
fn directions(near: &[(f32, Near)], point: Vec3, radius_m: f64) -> Vec<DVec3> {
    let radius = radius_m as f32;
    let weighted: Vec<(f64, DVec3)> = near
        .iter()
        .filter(|(d, _)| *d <= radius)
        .filter_map(|(distance, primitive)| match primitive {
            Near::Triangle([a, b, c]) => {
                let normal = (*b - *a).cross(*c - *a).try_normalize()?;
                let area = area_inside(point, radius, *a, *b, *c, normal);
                (area > 0.0).then(|| (area, normal.as_dvec3()))
            }
            Near::Surfel {
                normal,
                radius_m: disc,
                ..
            } => {
                let normal = normal.as_dvec3().try_normalize()?;
                // The disc's area, times about the part of it inside the ball.
                let weight = disc.map_or(1.0, |disc| {
                    let disc = f64::from(disc).max(1e-6);
                    let inside =
                        ((radius_m - f64::from(*distance)) / (2.0 * disc) + 0.5).clamp(0.0, 1.0);
                    disc * disc * inside
                });
                (weight > 0.0).then_some((weight, normal))
            }
        })
        .collect();
    cluster(weighted)
}

/// The distinct outward directions of the surface within `radius_m` of `point_m`, unit
/// length, heaviest first; empty when no surface is that near.
#[must_use]
pub fn surface_directions_near(
    reconstruction: &Reconstruction,
    point_m: DVec3,
    radius_m: f64,
) -> Vec<DVec3> {
    let point = point_m.as_vec3();
    directions(
        &gather(reconstruction, point, radius_m as f32),
        point,
        radius_m,
    )
}

/// The surface around a keypoint as the visibility tests read it.
#[derive(Debug, Clone, PartialEq)]
pub struct KeypointSurface {
    /// The distinct outward directions the surface faces around the keypoint, unit
    /// length, heaviest first (see [`keypoint_surface`]).
    pub directions: Vec<DVec3>,
    /// The surfels of a surfel map whose discs come within the directions' radius of
    /// the keypoint (centre distance minus disc radius), sorted: the keypoint's own
    /// surface. Its discs overhang the surface's edges by up to their radius and, seen at
    /// a grazing angle, cover a keypoint just behind an edge by as much as the distance
    /// to that edge (see [`crate::geometry::visibility::PreparedKeypoint::overhangs`]).
    /// Empty for meshes, whose triangles end where the surface does.
    pub own_surfels: Vec<u32>,
    /// The radius the directions were gathered within, metres.
    pub radius_m: f64,
}

/// The surface the tests of a keypoint at `point_m` read, from one scan of the
/// reconstruction. The directions' radius is at least `min_radius_m` (a click's offset
/// from the corner it meant); on a coarser surface twice its local spacing there (the
/// median shortest edge or surfel radius within `min_radius_m`), at most twice
/// `min_radius_m` (a coarse mesh's big faces reach the keypoint whatever the radius).
#[must_use]
pub fn keypoint_surface(
    reconstruction: &Reconstruction,
    point_m: DVec3,
    min_radius_m: f64,
) -> KeypointSurface {
    let point = point_m.as_vec3();
    let near = gather(reconstruction, point, (2.0 * min_radius_m) as f32);
    let radius_m = resolution_m(&near, min_radius_m as f32).map_or(min_radius_m, |r| {
        (2.0 * r).clamp(min_radius_m, 2.0 * min_radius_m)
    });
    let mut own_surfels: Vec<u32> = near
        .iter()
        .filter_map(|(distance, primitive)| match primitive {
            Near::Surfel {
                index,
                radius_m: disc,
                ..
            } => (f64::from(*distance - disc.unwrap_or(0.0)) <= radius_m).then_some(*index),
            Near::Triangle(_) => None,
        })
        .collect();
    own_surfels.sort_unstable();
    KeypointSurface {
        directions: directions(&near, point, radius_m),
        own_surfels,
        radius_m,
    }
}

/// The area of triangle (a, b, c) inside the ball of `radius` around `point`: the ball
/// cuts the triangle's plane in a disc, and the disc is sampled on a polar grid (rings
/// of equal area), each sample counting when it lies in the triangle. Exact in the
/// limit for any triangle size, small or much larger than the ball.
fn area_inside(point: Vec3, radius: f32, a: Vec3, b: Vec3, c: Vec3, normal: Vec3) -> f64 {
    let height = (point - a).dot(normal);
    let disc_radius_sq = radius * radius - height * height;
    if disc_radius_sq <= 0.0 {
        return 0.0;
    }
    let disc_radius = disc_radius_sq.sqrt();
    let centre = point - normal * height;
    let u = (b - a).normalize_or_zero();
    let v = normal.cross(u);
    let (v0, v1) = (b - a, c - a);
    let (d00, d01, d11) = (v0.dot(v0), v0.dot(v1), v1.dot(v1));
    let denominator = d00 * d11 - d01 * d01;
    if denominator <= 0.0 {
        return 0.0;
    }
    let in_triangle = |q: Vec3| {
        let v2 = q - a;
        let (d20, d21) = (v2.dot(v0), v2.dot(v1));
        let beta = (d11 * d20 - d01 * d21) / denominator;
        let gamma = (d00 * d21 - d01 * d20) / denominator;
        beta >= 0.0 && gamma >= 0.0 && beta + gamma <= 1.0
    };
    let (mut inside, mut total) = (0usize, 0usize);
    for ring in 0..DISC_RINGS {
        // Rings of equal area: radius ∝ √((ring + ½) / rings).
        let r = disc_radius * ((ring as f32 + 0.5) / DISC_RINGS as f32).sqrt();
        for step in 0..DISC_SECTORS {
            let angle = std::f32::consts::TAU * (step as f32 + 0.5 * (ring % 2) as f32)
                / DISC_SECTORS as f32;
            let q = centre + r * (angle.cos() * u + angle.sin() * v);
            inside += usize::from(in_triangle(q));
            total += 1;
        }
    }
    std::f64::consts::PI * f64::from(disc_radius_sq) * inside as f64 / total as f64
}

/// Groups weighted normals into directions (greedy, heaviest first), drops the light
/// ones, and returns their unit means, heaviest first.
fn cluster(mut weighted: Vec<(f64, DVec3)>) -> Vec<DVec3> {
    weighted.sort_by(|a, b| b.0.total_cmp(&a.0));
    let cos_limit = CLUSTER_ANGLE_DEG.to_radians().cos();
    let mut clusters: Vec<(f64, DVec3, DVec3)> = Vec::new(); // weight, first, weighted sum
    for (weight, normal) in weighted {
        match clusters
            .iter_mut()
            .find(|(_, first, _)| first.dot(normal) >= cos_limit)
        {
            Some((w, _, sum)) => {
                *w += weight;
                *sum += weight * normal;
            }
            None => clusters.push((weight, normal, weight * normal)),
        }
    }
    let total: f64 = clusters.iter().map(|c| c.0).sum();
    let mut kept: Vec<(f64, DVec3)> = clusters
        .into_iter()
        .filter(|(w, ..)| total > 0.0 && *w >= MIN_SHARE * total)
        .filter_map(|(w, _, sum)| Some((w, sum.try_normalize()?)))
        .collect();
    kept.sort_by(|a, b| b.0.total_cmp(&a.0));
    kept.into_iter().map(|(_, n)| n).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::BoxScene;

    #[test]
    fn a_box_corner_has_three_directions_an_edge_two_and_a_face_one() {
        let scene = BoxScene::default();
        let mesh = scene.mesh(4);
        let (lo, hi) = (scene.box_min_m, scene.box_max_m);
        let radius = 0.01;
        let corner = surface_directions_near(&mesh, hi, radius);
        assert_eq!(corner.len(), 3, "{corner:?}");
        for axis in [DVec3::X, DVec3::Y, DVec3::Z] {
            assert!(corner.iter().any(|n| n.dot(axis) > 0.999), "{corner:?}");
        }
        let edge = DVec3::new(f64::midpoint(lo.x, hi.x), hi.y, hi.z);
        let directions = surface_directions_near(&mesh, edge, radius);
        assert_eq!(directions.len(), 2, "{directions:?}");
        let face = DVec3::new(f64::midpoint(lo.x, hi.x), f64::midpoint(lo.y, hi.y), hi.z);
        let directions = surface_directions_near(&mesh, face, radius);
        assert_eq!(directions.len(), 1);
        assert!(directions[0].dot(DVec3::Z) > 0.999);
        assert!(surface_directions_near(&mesh, hi + DVec3::splat(0.05), radius).is_empty());
    }
}
