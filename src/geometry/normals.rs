//! Normals for reconstructions whose files have none.

use std::collections::HashMap;

use glam::{Vec3, ivec3};

/// Area-weighted vertex normals of a triangle mesh (counter-clockwise faces are front
/// faces). Vertices on no face, or only on degenerate faces, get a zero normal.
#[must_use]
pub fn vertex_normals_from_faces(positions_m: &[Vec3], triangles: &[[u32; 3]]) -> Vec<Vec3> {
    let mut sums = vec![Vec3::ZERO; positions_m.len()];
    for triangle in triangles {
        let [a, b, c] = triangle.map(|i| i as usize);
        // The cross product's length is twice the area: summing it weights by area.
        let face = (positions_m[b] - positions_m[a]).cross(positions_m[c] - positions_m[a]);
        for index in [a, b, c] {
            sums[index] += face;
        }
    }
    sums.into_iter().map(Vec3::normalize_or_zero).collect()
}

/// How many neighbours a fitted point normal uses.
const NEIGHBOURS_PER_NORMAL: usize = 16;

/// Normals of a bare point cloud: the direction of least spread of each point's nearest
/// neighbours, oriented towards `viewpoint_m` (for ElasticFusion's world frame, the first
/// camera at the origin). Points with fewer than three neighbours get a zero normal.
#[must_use]
pub fn point_normals_from_neighbours(positions_m: &[Vec3], viewpoint_m: Vec3) -> Vec<Vec3> {
    if positions_m.len() < 3 {
        return vec![Vec3::ZERO; positions_m.len()];
    }
    let cell_m = cell_size_for_neighbours(positions_m, NEIGHBOURS_PER_NORMAL);
    let grid = grid_of(positions_m, cell_m);
    let key_of = |p: Vec3| (p / cell_m).floor().as_ivec3();
    positions_m
        .iter()
        .map(|&p| {
            let centre = key_of(p);
            let mut neighbours: Vec<(f32, Vec3)> = Vec::new();
            for dz in -1..=1 {
                for dy in -1..=1 {
                    for dx in -1..=1 {
                        if let Some(indices) = grid.get(&(centre + ivec3(dx, dy, dz))) {
                            neighbours.extend(indices.iter().map(|&i| {
                                let q = positions_m[i as usize];
                                (q.distance_squared(p), q)
                            }));
                        }
                    }
                }
            }
            if neighbours.len() > NEIGHBOURS_PER_NORMAL {
                neighbours
                    .select_nth_unstable_by(NEIGHBOURS_PER_NORMAL, |a, b| a.0.total_cmp(&b.0));
                neighbours.truncate(NEIGHBOURS_PER_NORMAL);
            }
            let normal = least_spread_direction(neighbours.iter().map(|n| n.1));
            if normal.dot(viewpoint_m - p) < 0.0 {
                -normal
            } else {
                normal
            }
        })
        .collect()
}

/// A grid cell size at which an occupied 3×3×3 block holds about `target` points,
/// assuming points sampled on surfaces (count per cell grows with the cell's area).
fn cell_size_for_neighbours(positions_m: &[Vec3], target: usize) -> f32 {
    let (lo, hi) = positions_m
        .iter()
        .fold((positions_m[0], positions_m[0]), |(lo, hi), p| {
            (lo.min(*p), hi.max(*p))
        });
    let mut cell_m = ((hi - lo).length() / (positions_m.len() as f32).cbrt()).max(1e-6);
    // A block of 27 cells on a surface covers about 9 cells' worth of points.
    let wanted_per_cell = (target as f32 / 9.0).max(1.0);
    for _ in 0..4 {
        let occupied = grid_of(positions_m, cell_m).len().max(1);
        let per_cell = positions_m.len() as f32 / occupied as f32;
        cell_m *= (wanted_per_cell / per_cell).sqrt().clamp(0.25, 4.0);
    }
    cell_m
}

fn grid_of(positions_m: &[Vec3], cell_m: f32) -> HashMap<glam::IVec3, Vec<u32>> {
    let mut grid: HashMap<glam::IVec3, Vec<u32>> = HashMap::new();
    for (i, p) in positions_m.iter().enumerate() {
        grid.entry((*p / cell_m).floor().as_ivec3())
            .or_default()
            .push(i as u32);
    }
    grid
}

/// Unit eigenvector of the smallest eigenvalue of the points' covariance; zero when fewer
/// than three points.
fn least_spread_direction(points: impl Iterator<Item = Vec3> + Clone) -> Vec3 {
    let count = points.clone().count();
    if count < 3 {
        return Vec3::ZERO;
    }
    let mean = points
        .clone()
        .fold(glam::DVec3::ZERO, |s, p| s + p.as_dvec3())
        / count as f64;
    let mut covariance = nalgebra::Matrix3::<f64>::zeros();
    for p in points {
        let d = p.as_dvec3() - mean;
        let d = nalgebra::Vector3::new(d.x, d.y, d.z);
        covariance += d * d.transpose();
    }
    let eigen = nalgebra::SymmetricEigen::new(covariance);
    let smallest = eigen.eigenvalues.imin();
    let v = eigen.eigenvectors.column(smallest);
    Vec3::new(v[0] as f32, v[1] as f32, v[2] as f32).normalize_or_zero()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_counter_clockwise_triangle_faces_plus_z() {
        let positions = [Vec3::ZERO, Vec3::X, Vec3::Y];
        let normals = vertex_normals_from_faces(&positions, &[[0, 1, 2]]);
        assert!(normals.iter().all(|n| n.abs_diff_eq(Vec3::Z, 1e-6)));
    }

    #[test]
    fn points_on_a_plane_get_the_plane_normal_facing_the_viewpoint() {
        let positions: Vec<Vec3> = (0..400)
            .map(|i| Vec3::new((i % 20) as f32 * 0.01, (i / 20) as f32 * 0.01, 1.0))
            .collect();
        let normals = point_normals_from_neighbours(&positions, Vec3::ZERO);
        for n in normals {
            assert!(n.abs_diff_eq(-Vec3::Z, 1e-4), "{n}");
        }
    }
}
