//! The fused model as a camera at a pose sees it: each pixel's ray marched through the
//! truncated signed distance volume to its first zero crossing from outside (in front)
//! to inside (behind the surface), with the surface normal from the distance field's
//! gradient and the fused colour's intensity. Frame-to-model tracking aligns each new
//! frame to this view at the previous pose, as KinectFusion does.

use glam::{DAffine3, DVec2, DVec3, IVec3};
use rayon::prelude::*;

use crate::model::Intrinsics;
use crate::reconstruct::tsdf::{BLOCK_SIDE, TsdfVolume, Voxel, block_of};

/// One pixel of the model's view, world frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModelPoint {
    /// The surface point, metres.
    pub position_m: DVec3,
    /// Outward unit normal.
    pub normal: DVec3,
    /// Fused intensity, 0–1 (0.5 where no colour was fused).
    pub intensity: f32,
    /// The fusion weight of the voxel at the point (about the frames that saw it).
    pub weight: f32,
}

/// The model raycast at one pose.
#[derive(Debug, Clone)]
pub struct ModelView {
    /// The camera it was cast from (the image's intrinsics scaled to the view's size).
    pub intrinsics: Intrinsics,
    /// Camera to world.
    pub world_from_camera: DAffine3,
    /// Row-major points, `None` where the ray met no surface.
    pub points: Vec<Option<ModelPoint>>,
}

impl ModelView {
    /// The point at view pixel (u, v).
    #[must_use]
    pub fn at(&self, u: u32, v: u32) -> Option<&ModelPoint> {
        if u >= self.intrinsics.width_px || v >= self.intrinsics.height_px {
            return None;
        }
        self.points[(v * self.intrinsics.width_px + u) as usize].as_ref()
    }
}

/// `intrinsics` for an image `step` times smaller in each direction (pixel centres
/// kept: pixel (u, v) of the small image is pixel (step·u, step·v) of the full one).
#[must_use]
pub fn scaled_intrinsics(intrinsics: &Intrinsics, step: u32) -> Intrinsics {
    let s = f64::from(step);
    Intrinsics {
        fx_px: intrinsics.fx_px / s,
        fy_px: intrinsics.fy_px / s,
        cx_px: intrinsics.cx_px / s,
        cy_px: intrinsics.cy_px / s,
        width_px: intrinsics.width_px.div_ceil(step),
        height_px: intrinsics.height_px.div_ceil(step),
    }
}

/// Looks voxels up, remembering the last block found (a ray's consecutive samples mostly
/// lie in one block).
struct VoxelReader<'a> {
    volume: &'a TsdfVolume,
    cached: Option<(IVec3, Option<&'a [Voxel]>)>,
}

impl<'a> VoxelReader<'a> {
    fn new(volume: &'a TsdfVolume) -> Self {
        Self {
            volume,
            cached: None,
        }
    }

    fn voxel(&mut self, voxel: IVec3) -> Option<&'a Voxel> {
        let (block, index) = block_of(voxel);
        let voxels = match self.cached {
            Some((at, voxels)) if at == block => voxels,
            _ => {
                let voxels = self.volume.block(block);
                self.cached = Some((block, voxels));
                voxels
            }
        };
        voxels.map(|v| &v[index]).filter(|v| v.weight > 0.0)
    }

    /// The distance field (truncation units) at world point `p`, trilinear between the
    /// eight voxel centres around it; `None` unless all eight were observed.
    fn sdf(&mut self, p: DVec3) -> Option<f64> {
        let g = p / self.volume.params().voxel_m - DVec3::splat(0.5);
        let base = g.floor();
        let f = g - base;
        let base = base.as_ivec3();
        let mut value = 0.0;
        for corner in 0..8 {
            let offset = IVec3::new(corner & 1, (corner >> 1) & 1, (corner >> 2) & 1);
            let voxel = self.voxel(base + offset)?;
            let w = |axis: i32, t: f64| if axis == 1 { t } else { 1.0 - t };
            value += w(offset.x, f.x) * w(offset.y, f.y) * w(offset.z, f.z) * f64::from(voxel.sdf);
        }
        Some(value)
    }

    /// The distance field at the voxel whose cell holds `p` (one look-up: enough to
    /// step through free space).
    fn nearest(&mut self, p: DVec3) -> Option<f64> {
        let voxel = (p / self.volume.params().voxel_m).floor().as_ivec3();
        self.voxel(voxel).map(|v| f64::from(v.sdf))
    }

    fn gradient(&mut self, p: DVec3) -> Option<DVec3> {
        let h = self.volume.params().voxel_m;
        let mut g = DVec3::ZERO;
        for axis in 0..3 {
            let mut d = DVec3::ZERO;
            d[axis] = h;
            g[axis] = self.sdf(p + d)? - self.sdf(p - d)?;
        }
        g.try_normalize()
    }

    fn weight(&mut self, p: DVec3) -> f32 {
        let voxel = (p / self.volume.params().voxel_m).floor().as_ivec3();
        self.voxel(voxel).map_or(0.0, |v| v.weight)
    }

    fn intensity(&mut self, p: DVec3) -> f32 {
        let voxel = (p / self.volume.params().voxel_m).floor().as_ivec3();
        self.voxel(voxel)
            .filter(|v| v.color_weight > 0)
            .map_or(0.5, |v| {
                let [r, g, b] = v.color.map(f32::from);
                (0.299 * r + 0.587 * g + 0.114 * b) / 255.0
            })
    }
}

/// Casts the model from `world_from_camera` through every pixel of `intrinsics`, between
/// the volume's minimum and maximum fusion depths.
#[must_use]
pub fn raycast(
    volume: &TsdfVolume,
    intrinsics: &Intrinsics,
    world_from_camera: &DAffine3,
) -> ModelView {
    raycast_near(volume, intrinsics, world_from_camera, None)
}

/// Rays start this much nearer than the nearest surface the hint saw around their
/// pixel, metres.
pub const HINT_MARGIN_M: f64 = 0.25;

/// Half the side of the window of hint pixels a ray's start is taken from.
const HINT_RADIUS_PX: usize = 2;

/// [`raycast`], with the view cast a moment before (`hint`, same intrinsics, a nearby
/// pose) to skip free space: a ray starts [`HINT_MARGIN_M`] short of the nearest
/// surface the hint saw within a few pixels of it (from the new camera centre), and
/// marches the whole range where the hint saw nothing there.
#[must_use]
pub fn raycast_near(
    volume: &TsdfVolume,
    intrinsics: &Intrinsics,
    world_from_camera: &DAffine3,
    hint: Option<&ModelView>,
) -> ModelView {
    let starts = hint
        .filter(|h| {
            (h.intrinsics.width_px, h.intrinsics.height_px)
                == (intrinsics.width_px, intrinsics.height_px)
        })
        .map(|h| nearest_hint_distances(h, world_from_camera.translation));
    let params = *volume.params();
    let truncation = params.truncation_m;
    let block_m = params.voxel_m * f64::from(BLOCK_SIDE);
    let origin = world_from_camera.translation;
    let points = (0..intrinsics.height_px)
        .into_par_iter()
        .flat_map_iter(|v| {
            let mut reader = VoxelReader::new(volume);
            (0..intrinsics.width_px)
                .map(|u| {
                    let pixel = DVec2::new(f64::from(u), f64::from(v));
                    let direction_camera = intrinsics.unproject(pixel, 1.0);
                    // Distance along the ray per metre of depth.
                    let per_depth = direction_camera.length();
                    let direction = world_from_camera
                        .transform_vector3(direction_camera)
                        .normalize_or_zero();
                    let near_m = params.min_depth_m * per_depth;
                    let start_m = starts
                        .as_ref()
                        .and_then(|s| s[(v * intrinsics.width_px + u) as usize])
                        .map_or(near_m, |d| (d - HINT_MARGIN_M).max(near_m));
                    march(
                        &mut reader,
                        origin,
                        direction,
                        start_m,
                        params.max_depth_m * per_depth,
                        truncation,
                        block_m,
                    )
                })
                .collect::<Vec<_>>()
        })
        .collect();
    ModelView {
        intrinsics: *intrinsics,
        world_from_camera: *world_from_camera,
        points,
    }
}

/// Per pixel of `hint`, the distance from `origin` to the nearest point it holds within
/// [`HINT_RADIUS_PX`] pixels (a separable minimum filter); `None` where it holds none.
fn nearest_hint_distances(hint: &ModelView, origin: DVec3) -> Vec<Option<f64>> {
    let (w, h) = (
        hint.intrinsics.width_px as usize,
        hint.intrinsics.height_px as usize,
    );
    let distances: Vec<Option<f64>> = hint
        .points
        .iter()
        .map(|p| p.as_ref().map(|p| p.position_m.distance(origin)))
        .collect();
    let nearer = |a: Option<f64>, b: Option<f64>| match (a, b) {
        (Some(a), Some(b)) => Some(a.min(b)),
        (a, b) => a.or(b),
    };
    let mut rows = vec![None; w * h];
    for v in 0..h {
        for u in 0..w {
            let (from, to) = (
                u.saturating_sub(HINT_RADIUS_PX),
                (u + HINT_RADIUS_PX).min(w - 1),
            );
            rows[v * w + u] = (from..=to).map(|x| distances[v * w + x]).fold(None, nearer);
        }
    }
    let mut out = vec![None; w * h];
    for v in 0..h {
        let (from, to) = (
            v.saturating_sub(HINT_RADIUS_PX),
            (v + HINT_RADIUS_PX).min(h - 1),
        );
        for u in 0..w {
            out[v * w + u] = (from..=to).map(|y| rows[y * w + u]).fold(None, nearer);
        }
    }
    out
}

/// Marches one ray from `start_m` to `end_m` (distances along it): steps of most of the
/// distance the field promises in front of the surface, half a block where nothing was
/// observed, until the nearest voxel's distance turns from positive to negative; the
/// crossing is then placed by the trilinear field at the two samples.
fn march(
    reader: &mut VoxelReader<'_>,
    origin: DVec3,
    direction: DVec3,
    start_m: f64,
    end_m: f64,
    truncation_m: f64,
    block_m: f64,
) -> Option<ModelPoint> {
    let voxel_m = reader.volume.params().voxel_m;
    let mut t = start_m;
    let mut previous: Option<(f64, f64)> = None;
    while t < end_m {
        let p = origin + direction * t;
        match reader.nearest(p) {
            None => {
                previous = None;
                t += if reader.cached.is_some_and(|(_, v)| v.is_none()) {
                    block_m * 0.5
                } else {
                    voxel_m
                };
            }
            Some(sdf) => {
                if sdf < 0.0 {
                    // Behind a surface from the start: on until the field turns positive.
                    let Some((t0, sdf0)) = previous else {
                        t += voxel_m;
                        continue;
                    };
                    // The crossing between the two samples, from the interpolated field
                    // where all their voxels were observed.
                    let (sdf0, sdf) = match (reader.sdf(origin + direction * t0), reader.sdf(p)) {
                        (Some(a), Some(b)) if a > 0.0 && b < 0.0 => (a, b),
                        _ => (sdf0, sdf),
                    };
                    let t_hit = t0 + (t - t0) * sdf0 / (sdf0 - sdf);
                    let hit = origin + direction * t_hit;
                    let normal = reader.gradient(hit)?;
                    // Seen from behind (entering through the back of a surface): no hit.
                    if normal.dot(direction) > 0.0 {
                        return None;
                    }
                    return Some(ModelPoint {
                        position_m: hit,
                        normal,
                        intensity: reader.intensity(hit),
                        weight: reader.weight(hit),
                    });
                }
                previous = Some((t, sdf));
                t += (sdf * truncation_m * 0.8).max(voxel_m * 0.5);
            }
        }
    }
    None
}
