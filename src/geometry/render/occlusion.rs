//! Window renders draw their clusters nearest first and skip every cluster that is hidden
//! by what is drawn already: each pixel its box may touch holds a surface nearer than the
//! nearest point of the box. The image is the same as drawing every cluster (a skipped
//! cluster's surfaces would lose every pixel they reach), only sooner where surfaces
//! hide others: the far side of an object and what lies behind it.

use std::sync::atomic::{AtomicUsize, Ordering};

use glam::{Mat3, Vec3};
use rayon::prelude::*;

use super::triangles::{ceil, floor};
use super::{Cluster, NearestBuffer, Projection};

/// How much nearer than a cluster's box a drawn surface must be to hide the cluster, as
/// a fraction of the box's depth: far above the rounding of the depths the rasterisers
/// compute (about 1e-6), far below the gaps between a surface and what it hides.
const HIDING_MARGIN: f32 = 1e-3;

/// A cluster that may be seen, in drawing order.
struct Scheduled {
    /// The camera-frame depth of its box's nearest corner, metres.
    nearest_z_m: f32,
    /// The window pixels its box may touch, `[x0, x1, y0, y1]` inclusive (one pixel
    /// wider on every side than its bounds, against rounding, within the window);
    /// `None` when the box reaches behind the near plane or covers no pixel of the
    /// window (never skipped).
    pixels: Option<[usize; 4]>,
    /// Its position in the clusters.
    k: usize,
}

/// Draws each of `clusters` that may be seen with `draw` (given per-worker scratch from
/// `scratch`, the cluster's position and the cluster), nearest first, on the pool's
/// threads, skipping those hidden by what `nearest` holds when their turn comes; returns
/// how many it skipped.
pub(super) fn draw_nearest_first<S>(
    clusters: &[Cluster],
    rotation: Mat3,
    translation: Vec3,
    projection: &Projection,
    nearest: &NearestBuffer<'_>,
    scratch: impl Fn() -> S + Sync,
    draw: impl Fn(&mut S, usize, &Cluster) + Sync,
) -> usize {
    let mut order: Vec<Scheduled> = clusters
        .par_iter()
        .enumerate()
        .filter_map(|(k, cluster)| schedule(k, cluster, rotation, translation, projection))
        .collect();
    order.sort_unstable_by(|a, b| a.nearest_z_m.total_cmp(&b.nearest_z_m).then(a.k.cmp(&b.k)));
    let (next, skipped) = (AtomicUsize::new(0), AtomicUsize::new(0));
    let workers = rayon::current_num_threads().clamp(1, order.len().max(1));
    (0..workers).into_par_iter().with_max_len(1).for_each(|_| {
        let mut scratch = scratch();
        while let Some(item) = order.get(next.fetch_add(1, Ordering::Relaxed)) {
            if hidden(item, projection, nearest) {
                skipped.fetch_add(1, Ordering::Relaxed);
            } else {
                draw(&mut scratch, item.k, &clusters[item.k]);
            }
        }
    });
    skipped.into_inner()
}

/// Where `cluster` lands and how near it comes; `None` when no part of it may be seen.
fn schedule(
    k: usize,
    cluster: &Cluster,
    rotation: Mat3,
    translation: Vec3,
    projection: &Projection,
) -> Option<Scheduled> {
    let corners = cluster.corners_in_camera(rotation, translation);
    let bounds = Cluster::screen_bounds_of(&corners, projection)?;
    if !super::overlaps(bounds, 0.0, 0.0, projection.width, projection.height) {
        return None;
    }
    let nearest_z_m = corners.iter().map(|c| c.z).fold(f32::INFINITY, f32::min);
    let (width, height) = (projection.width as f32, projection.height as f32);
    let x0 = (ceil(bounds[0]) - 1.0).max(0.0);
    let x1 = (floor(bounds[2]) + 1.0).min(width - 1.0);
    let y0 = (ceil(bounds[1]) - 1.0).max(0.0);
    let y1 = (floor(bounds[3]) + 1.0).min(height - 1.0);
    let in_front = nearest_z_m > super::NEAR_PLANE_M;
    let pixels = (in_front && x0 <= x1 && y0 <= y1).then_some([
        x0 as usize,
        x1 as usize,
        y0 as usize,
        y1 as usize,
    ]);
    Some(Scheduled {
        nearest_z_m,
        pixels,
        k,
    })
}

/// Whether every pixel `item`'s box may touch already holds a surface nearer than the
/// box by [`HIDING_MARGIN`].
fn hidden(item: &Scheduled, projection: &Projection, nearest: &NearestBuffer<'_>) -> bool {
    let Some([x0, x1, y0, y1]) = item.pixels else {
        return false;
    };
    // Packed depth bits order like the depths (see `NearestBuffer`): a pixel is nearer
    // than `limit` when its packed value is below the limit's bits with face id 0.
    let limit = u64::from((item.nearest_z_m * (1.0 - HIDING_MARGIN)).to_bits()) << 32;
    let width = projection.width as usize;
    let nearer = |x: usize, y: usize| nearest.packed[y * width + x].load(Ordering::Relaxed) < limit;
    // The centre first: a cluster in view is usually seen there.
    if !nearer(usize::midpoint(x0, x1), usize::midpoint(y0, y1)) {
        return false;
    }
    (y0..=y1).all(|y| (x0..=x1).all(|x| nearer(x, y)))
}

#[cfg(test)]
mod tests {
    use std::sync::atomic::AtomicU64;

    use glam::{Mat3, Vec3};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use super::super::{
        ClusterIndex, EMPTY_PIXEL, NearestBuffer, PixelWindow, Projection, draw_primitives,
    };
    use super::draw_nearest_first;
    use crate::model::reconstruction::NormalSource;
    use crate::model::{Intrinsics, Reconstruction, ReconstructionKind};

    /// Jittered surfels facing the camera on a square of half-width `half_m` at depth
    /// `z_m`.
    fn square(half_m: f32, z_m: f32, rng: &mut ChaCha8Rng, into: &mut Reconstruction) {
        let steps = (2.0 * half_m / 0.005) as i32;
        for i in 0..=steps {
            for j in 0..=steps {
                let jitter = Vec3::new(
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                    0.0,
                );
                let p = Vec3::new(-half_m + 0.005 * i as f32, -half_m + 0.005 * j as f32, z_m);
                into.positions_m.push(p + 0.002 * jitter);
                into.normals.push(Vec3::new(0.0, 0.0, -1.0));
                if let Some(radii) = into.radii_m.as_mut() {
                    radii.push(0.006);
                }
            }
        }
    }

    #[test]
    fn hidden_clusters_are_skipped_and_the_image_is_the_same() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut scene = Reconstruction {
            kind: ReconstructionKind::Surfels,
            positions_m: Vec::new(),
            normals: Vec::new(),
            normal_source: NormalSource::File,
            colors_rgb: None,
            radii_m: Some(Vec::new()),
            triangles: Vec::new(),
        };
        // A near square, one wholly behind it, and a wide one farther back that shows
        // around it (half of it hidden).
        square(0.3, 1.0, &mut rng, &mut scene);
        square(0.2, 1.2, &mut rng, &mut scene);
        square(0.6, 1.4, &mut rng, &mut scene);
        // A tilted square through the near one: its clusters lie partly in front of it.
        let tilted = scene.positions_m.len();
        square(0.3, 1.1, &mut rng, &mut scene);
        let tilt_normal = Vec3::new(0.5, 0.0, -1.0).normalize_or_zero();
        for (p, n) in scene.positions_m[tilted..]
            .iter_mut()
            .zip(&mut scene.normals[tilted..])
        {
            p.z += 0.5 * p.x;
            *n = tilt_normal;
        }
        let camera = Intrinsics {
            fx_px: 300.0,
            fy_px: 300.0,
            cx_px: 159.5,
            cy_px: 119.5,
            width_px: 320,
            height_px: 240,
        };
        let projection = Projection::new(&camera, PixelWindow::full(&camera));
        let (rotation, translation) = (Mat3::IDENTITY, Vec3::ZERO);
        let to_camera = |p: Vec3| p;
        let discs = super::super::Discs {
            radii_m: scene.radii_m.as_deref(),
            front_only: false,
        };
        let buffer = || {
            (0..320 * 240)
                .map(|_| AtomicU64::new(EMPTY_PIXEL))
                .collect::<Vec<_>>()
        };
        let everything = buffer();
        let nearest = NearestBuffer {
            packed: &everything,
        };
        draw_primitives(
            &scene,
            discs,
            0..scene.positions_m.len() as u32,
            rotation,
            &to_camera,
            &projection,
            &nearest,
        );
        let index = ClusterIndex::new(&scene);
        let culled = buffer();
        let nearest = NearestBuffer { packed: &culled };
        let skipped = draw_nearest_first(
            index.window_clusters(),
            rotation,
            translation,
            &projection,
            &nearest,
            || (),
            |(), _, cluster| {
                draw_primitives(
                    &scene,
                    discs,
                    index.members(cluster).iter().copied(),
                    rotation,
                    &to_camera,
                    &projection,
                    &nearest,
                );
            },
        );
        let loaded = |b: &[AtomicU64]| {
            b.iter()
                .map(|p| p.load(std::sync::atomic::Ordering::Relaxed))
                .collect::<Vec<_>>()
        };
        assert_eq!(loaded(&everything), loaded(&culled));
        // The square behind the near one holds 81² surfels, about 25 clusters of 256, and
        // the near one hides about half of the wide one's 241².
        assert!(
            skipped >= 60,
            "{skipped} of {} clusters skipped",
            index.window_clusters().len()
        );
    }
}
