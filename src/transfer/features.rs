//! FPFH descriptors of an oriented cloud (Rusu et al. 2009, as Open3D computes them:
//! FORMATS.md; the pair features and histograms are [`crate::refine::fpfh`]'s), and how
//! much a descriptor says about the shape around its point.

use glam::DVec3;
use rayon::prelude::*;

use crate::refine::fpfh::{BINS, FPFH_LENGTH, Fpfh, fpfh, spfh};
use crate::transfer::cloud::{OrientedCloud, PointGrid};

/// Neighbours facing away (normals more than 120° apart: the other side of a thin wall
/// or slab, not a face meeting this one at an edge) are left out of a point's
/// neighbourhood: a surface's features are its own side's.
fn same_side(a: DVec3, b: DVec3) -> bool {
    a.dot(b) > -0.5
}

/// A point is locally flat when every neighbour within [`LOCAL_OF_RADIUS`] of the
/// descriptor radius has a normal within about 8° of its own...
const FLAT_NORMAL_COSINE: f64 = 0.99;
/// ...and lies within this share of that reach of the point's tangent plane.
const FLAT_OFFSET: f64 = 0.1;
/// The reach of the flatness test, as a share of the descriptor radius.
const LOCAL_OF_RADIUS: f64 = 0.4;

/// The descriptors of a cloud's points that are not on a plane.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SalientFeatures {
    /// Indices into the cloud, ascending.
    pub indices: Vec<u32>,
    /// Their descriptors.
    pub descriptors: Vec<Fpfh>,
}

/// Whether each point's close neighbourhood is a plane (see [`FLAT_NORMAL_COSINE`]).
fn locally_flat(cloud: &OrientedCloud, reach_m: f64) -> Vec<bool> {
    let grid = PointGrid::new(&cloud.points_m, reach_m);
    let (points, normals) = (&cloud.points_m, &cloud.normals);
    (0..points.len())
        .into_par_iter()
        .map(|i| {
            let mut flat = true;
            grid.for_each_within(points, points[i], reach_m, |j, _| {
                let j = j as usize;
                if same_side(normals[i], normals[j])
                    && (normals[i].dot(normals[j]) < FLAT_NORMAL_COSINE
                        || (points[j] - points[i]).dot(normals[i]).abs() > FLAT_OFFSET * reach_m)
                {
                    flat = false;
                }
            });
            flat
        })
        .collect()
}

/// The FPFH descriptors, from neighbours within `radius_m`, of the points of `cloud` whose
/// [`salience`] reaches `min_salience`. Only points where the surface is locally curved or
/// creased are described: elsewhere (floor, walls, table tops, the middle of a box's face)
/// a descriptor says little, and most of a scene is there.
#[must_use]
pub fn salient_descriptors(
    cloud: &OrientedCloud,
    radius_m: f64,
    min_salience: f64,
) -> SalientFeatures {
    let (points, normals) = (&cloud.points_m, &cloud.normals);
    let flat = locally_flat(cloud, LOCAL_OF_RADIUS * radius_m);
    let grid = PointGrid::new(points, radius_m);
    let neighbours_of = |i: usize| -> Vec<(u32, f64)> {
        let mut found = Vec::new();
        grid.for_each_within(points, points[i], radius_m, |j, d2| {
            if j as usize != i && same_side(normals[i], normals[j as usize]) {
                found.push((j, d2));
            }
        });
        found.sort_unstable_by_key(|(j, _)| *j);
        found
    };
    // Described: the points at a curved place or a crease; needed: their neighbours'
    // simple histograms too.
    let candidates: Vec<usize> = (0..points.len()).filter(|&i| !flat[i]).collect();
    let mut needed: Vec<bool> = flat.iter().map(|f| !f).collect();
    for &i in &candidates {
        grid.for_each_within(points, points[i], radius_m, |j, _| {
            needed[j as usize] = true;
        });
    }
    let slots: Vec<usize> = (0..points.len()).filter(|&i| needed[i]).collect();
    let mut slot_of = vec![u32::MAX; points.len()];
    for (slot, &i) in slots.iter().enumerate() {
        slot_of[i] = slot as u32;
    }
    let simple: Vec<Fpfh> = slots
        .par_iter()
        .map(|&i| {
            let neighbours: Vec<_> = neighbours_of(i)
                .iter()
                .map(|(j, _)| (points[*j as usize], normals[*j as usize]))
                .collect();
            spfh(points[i], normals[i], &neighbours)
        })
        .collect();
    let described: Vec<(u32, Fpfh)> = candidates
        .par_iter()
        .filter_map(|&i| {
            let weighted: Vec<(f64, Fpfh)> = neighbours_of(i)
                .iter()
                .map(|(j, d2)| (*d2, simple[slot_of[*j as usize] as usize]))
                .collect();
            let descriptor = fpfh(&simple[slot_of[i] as usize], &weighted);
            (salience(&descriptor) >= min_salience).then_some((i as u32, descriptor))
        })
        .collect();
    SalientFeatures {
        indices: described.iter().map(|(i, _)| *i).collect(),
        descriptors: described.into_iter().map(|(_, d)| d).collect(),
    }
}

/// How far a descriptor is from a plane's, 0–1: a plane puts every pair feature in the
/// middle bin of each of the three blocks (parallel normals, the offset along the
/// surface); edges, corners and curved surfaces spread them. Descriptors near 0 match any
/// flat patch of a scene and are useless as correspondences.
#[must_use]
pub fn salience(descriptor: &Fpfh) -> f64 {
    let total: f64 = descriptor.iter().sum();
    if total <= 0.0 {
        return 0.0;
    }
    let middle = BINS / 2;
    let flat: f64 = (0..3).map(|block| descriptor[block * BINS + middle]).sum();
    (1.0 - flat / total).clamp(0.0, 1.0)
}

/// Squared L2 distance between two descriptors.
#[must_use]
pub fn distance_squared(a: &Fpfh, b: &Fpfh) -> f64 {
    (0..FPFH_LENGTH).map(|i| (a[i] - b[i]).powi(2)).sum()
}

/// [`distance_squared`] when it is below `bound`; `None` as soon as the partial sum over
/// the first of the descriptor's three histograms (or the first two) reaches it. The same
/// value as [`distance_squared`] where it returns one: the terms are added in the same
/// order.
#[must_use]
pub fn distance_squared_below(a: &Fpfh, b: &Fpfh, bound: f64) -> Option<f64> {
    let mut sum = 0.0;
    for chunk in 0..3 {
        for i in chunk * FPFH_LENGTH / 3..(chunk + 1) * FPFH_LENGTH / 3 {
            sum += (a[i] - b[i]).powi(2);
        }
        if sum >= bound {
            return None;
        }
    }
    Some(sum)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid_cloud(height: impl Fn(f64, f64) -> f64) -> OrientedCloud {
        let mut cloud = OrientedCloud::default();
        for i in 0..30 {
            for j in 0..30 {
                let (x, y) = (f64::from(i) * 0.01, f64::from(j) * 0.01);
                let e = 1e-4;
                let dx = (height(x + e, y) - height(x - e, y)) / (2.0 * e);
                let dy = (height(x, y + e) - height(x, y - e)) / (2.0 * e);
                cloud.points_m.push(DVec3::new(x, y, height(x, y)));
                cloud
                    .normals
                    .push(DVec3::new(-dx, -dy, 1.0).normalize_or_zero());
            }
        }
        cloud
    }

    #[test]
    fn a_plane_has_no_salient_points_and_a_bump_has_some() {
        let plane = grid_cloud(|_, _| 0.0);
        assert!(salient_descriptors(&plane, 0.035, 0.01).indices.is_empty());
        let bump =
            grid_cloud(|x, y| 0.03 * (-((x - 0.15).powi(2) + (y - 0.15).powi(2)) / 0.002).exp());
        let found = salient_descriptors(&bump, 0.035, 0.3);
        let flank = 12 * 30 + 15;
        let at = found.indices.iter().position(|&i| i == flank).unwrap();
        assert!(salience(&found.descriptors[at]) > 0.3);
        // Far from the bump, the surface is a plane again: not salient.
        assert!(!found.indices.contains(&0));
        // The same shape moved gives the same descriptors.
        let motion = glam::DAffine3::from_rotation_translation(
            glam::DQuat::from_rotation_y(0.7),
            DVec3::new(0.3, -1.0, 2.0),
        );
        let moved = salient_descriptors(&bump.moved(&motion), 0.035, 0.3);
        assert_eq!(moved.indices, found.indices);
        assert!(distance_squared(&moved.descriptors[at], &found.descriptors[at]) < 1e-6);
    }
}
