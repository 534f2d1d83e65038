//! Splatting one oriented disc (a surfel): each pixel ray meets the disc's plane within
//! its radius, decided for runs of pixels side by side.

use super::triangles::{ceil, floor};
use glam::Vec3;

use super::{EMPTY_PIXEL, NEAR_PLANE_M, NearestBuffer, Projection};

/// Disc radius given to the points of a bare point cloud, metres.
pub const POINT_RADIUS_M: f32 = 0.002;

/// The radius disc `i` is drawn with, metres: its surfel's (`radii`, a surfel map's), or
/// [`POINT_RADIUS_M`] for a bare point cloud.
pub(super) fn disc_radius_m(radii: Option<&[f32]>, i: usize) -> f32 {
    radii.map_or(POINT_RADIUS_M, |r| r[i])
}

/// Pixels of a disc's row that [`draw_disc`] decides side by side.
pub(super) const DISC_LANES: usize = 4;

/// Draws an oriented disc (surfel) by intersecting each pixel ray with its plane.
pub(super) fn draw_disc(
    projection: &Projection,
    buffers: &NearestBuffer<'_>,
    centre: Vec3,
    normal: Vec3,
    radius: f32,
    id: u32,
) {
    if centre.z - radius < NEAR_PLANE_M || radius.is_nan() || radius <= 0.0 {
        return;
    }
    // The disc's tight bounding box is centre ± r·√(1 − n_i²) per axis; the image of the
    // box's corners bounds the image of the disc. A corner's x image depends on its x and
    // z only (and y on y and z): four values per axis, the same numbers as projecting all
    // eight corners.
    let extent = radius * (Vec3::ONE - normal * normal).max(Vec3::ZERO).map(f32::sqrt);
    let (near_z, far_z) = (centre.z - extent.z, centre.z + extent.z);
    let (mut min_x, mut max_x, mut min_y, mut max_y) = (f32::MAX, f32::MIN, f32::MAX, f32::MIN);
    for z in [near_z, far_z] {
        for side in [-1.0f32, 1.0] {
            let x = projection.fx * (centre.x + side * extent.x) / z + projection.cx;
            let y = projection.fy * (centre.y + side * extent.y) / z + projection.cy;
            min_x = min_x.min(x);
            max_x = max_x.max(x);
            min_y = min_y.min(y);
            max_y = max_y.max(y);
        }
    }
    let min_x = ceil(min_x).max(0.0);
    let max_x = floor(max_x).min(projection.width as f32 - 1.0);
    let min_y = ceil(min_y).max(0.0);
    let max_y = floor(max_y).min(projection.height as f32 - 1.0);
    if !(min_x <= max_x && min_y <= max_y) {
        return;
    }
    let plane_offset = normal.dot(centre);
    let radius_squared = radius * radius;
    let width = projection.width as usize;
    let (x0, x1) = (min_x as usize, max_x as usize);
    for py in min_y as usize..=max_y as usize {
        let ray_y = projection.ray_y[py];
        // The ray's y term of the facing, per row (summed as `normal.dot` sums).
        let facing_y = normal.y * ray_y;
        let row = py * width;
        // The row's pixels in runs of DISC_LANES, computed side by side (the compiler
        // turns each run into vector instructions); lanes past the box are not offered.
        for start in (x0..=x1).step_by(DISC_LANES) {
            // In range: the table runs DISC_LANES − 1 columns past the window.
            let rays = &projection.ray_x[start..start + DISC_LANES];
            let mut candidates = [EMPTY_PIXEL; DISC_LANES];
            for (candidate, &ray_x) in candidates.iter_mut().zip(rays) {
                let facing = normal.x * ray_x + facing_y + normal.z;
                let depth = plane_offset / facing;
                let offset = Vec3::new(ray_x * depth, ray_y * depth, depth) - centre;
                // Decided without branches (a disc's pixels are few, and which of them it
                // covers is hard to predict): the same tests as skipping each in turn.
                #[expect(
                    clippy::needless_bitwise_bool,
                    reason = "On purpose: no branch per test."
                )]
                let missed = (facing.abs() < 1e-6)
                    | (depth < NEAR_PLANE_M)
                    | (offset.length_squared() > radius_squared);
                if !missed {
                    *candidate = (u64::from(depth.to_bits()) << 32) | u64::from(id);
                }
            }
            for (px, &candidate) in (start..=x1).zip(&candidates) {
                buffers.offer_packed(row + px, candidate);
            }
        }
    }
}
