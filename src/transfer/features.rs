//! FPFH descriptors of an oriented cloud (Rusu et al. 2009, as Open3D computes them:
//! FORMATS.md; the pair features and histograms are [`crate::refine::fpfh`]'s), and how
//! much a descriptor says about the shape around its point.

use rayon::prelude::*;

use crate::refine::fpfh::{BINS, FPFH_LENGTH, Fpfh, fpfh, spfh};
use crate::transfer::cloud::{OrientedCloud, PointGrid};

/// The descriptor of every point of `cloud` from its neighbours within `radius_m`.
#[must_use]
pub fn cloud_descriptors(cloud: &OrientedCloud, radius_m: f64) -> Vec<Fpfh> {
    let grid = PointGrid::new(&cloud.points_m, radius_m);
    let points = &cloud.points_m;
    let neighbours_of = |i: usize| -> Vec<(u32, f64)> {
        let mut found = Vec::new();
        grid.for_each_within(points, points[i], radius_m, |j, d2| {
            if j as usize != i {
                found.push((j, d2));
            }
        });
        found.sort_unstable_by_key(|(j, _)| *j);
        found
    };
    let simple: Vec<Fpfh> = (0..points.len())
        .into_par_iter()
        .map(|i| {
            let neighbours: Vec<_> = neighbours_of(i)
                .iter()
                .map(|(j, _)| (points[*j as usize], cloud.normals[*j as usize]))
                .collect();
            spfh(points[i], cloud.normals[i], &neighbours)
        })
        .collect();
    (0..points.len())
        .into_par_iter()
        .map(|i| {
            let weighted: Vec<(f64, Fpfh)> = neighbours_of(i)
                .iter()
                .map(|(j, d2)| (*d2, simple[*j as usize]))
                .collect();
            fpfh(&simple[i], &weighted)
        })
        .collect()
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

#[cfg(test)]
mod tests {
    use glam::DVec3;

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
                cloud.normals.push(DVec3::new(-dx, -dy, 1.0).normalize());
            }
        }
        cloud
    }

    #[test]
    fn a_plane_has_no_salience_and_a_bump_has_some() {
        let plane = grid_cloud(|_, _| 0.0);
        let d = cloud_descriptors(&plane, 0.035);
        assert!(d.iter().all(|h| salience(h) < 1e-9));
        let bump =
            grid_cloud(|x, y| 0.03 * (-((x - 0.15).powi(2) + (y - 0.15).powi(2)) / 0.002).exp());
        let d = cloud_descriptors(&bump, 0.035);
        let at_flank = d[12 * 30 + 15];
        assert!(salience(&at_flank) > 0.3, "{}", salience(&at_flank));
        // Far from the bump, the surface is a plane again.
        assert!(salience(&d[0]) < 0.05, "{}", salience(&d[0]));
        // The same shape moved gives the same descriptors.
        let motion = glam::DAffine3::from_rotation_translation(
            glam::DQuat::from_rotation_y(0.7),
            DVec3::new(0.3, -1.0, 2.0),
        );
        let moved = cloud_descriptors(&bump.moved(&motion), 0.035);
        assert!(distance_squared(&moved[12 * 30 + 15], &at_flank) < 1e-6);
    }
}
