//! A truncated signed distance volume in sparse voxel blocks (Curless & Levoy 1996, stored
//! as Nießner et al.'s voxel hashing does): only the 8³-voxel blocks near a measured
//! surface exist, so memory grows with the surface, not with the room.
//!
//! Each voxel holds the weighted mean of the truncated projective distance
//! `clamp((d − z) / truncation, −1, 1)` between the measured depth `d` at the pixel the
//! voxel's centre projects to and the centre's own depth `z` (positive in front of the
//! surface, negative behind it), its weight, and a weighted mean colour near the surface.
//! Voxels farther than the truncation behind a measured surface are left alone: nothing
//! was seen there.

use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};

use glam::{DAffine3, DVec2, DVec3, IVec3};
use rayon::prelude::*;

use crate::model::{DepthImage, Intrinsics, RgbImage};

/// Voxels along each side of a block.
pub const BLOCK_SIDE: i32 = 8;
/// Voxels in a block.
pub const BLOCK_VOXELS: usize = (BLOCK_SIDE * BLOCK_SIDE * BLOCK_SIDE) as usize;
/// Pixels between the samples that decide which blocks a frame reaches (a block is
/// several centimetres wide; one sample per 4×4 pixels reaches every block the frame
/// sees at any depth kpa uses).
const ALLOCATION_STRIDE_PX: usize = 4;

/// One voxel.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Voxel {
    /// Weighted mean truncated distance, in units of the truncation (−1 … 1).
    pub sdf: f32,
    /// Sum of the weights of the measurements (capped); 0: never observed.
    pub weight: f32,
    /// Weighted mean colour.
    pub color: [u8; 3],
    /// Weight of the colour (measurements within the truncation with a colour image,
    /// capped at 255).
    pub color_weight: u8,
}

struct Block {
    /// Block coordinates (global voxel of its first voxel / 8).
    coordinate: IVec3,
    voxels: Vec<Voxel>,
    /// The last frame that reached the block.
    stamp: u32,
}

/// What fusion needs to know.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TsdfParams {
    /// Voxel edge, metres.
    pub voxel_m: f64,
    /// Truncation distance, metres.
    pub truncation_m: f64,
    /// Measurements beyond this depth are not fused, metres.
    pub max_depth_m: f64,
    /// Measurements nearer than this are not fused, metres (sensor minimum range).
    pub min_depth_m: f64,
    /// The largest weight a voxel accumulates (later frames keep some influence).
    pub max_weight: f32,
}

impl TsdfParams {
    /// Parameters for voxel edge `voxel_m` and fusion range `max_depth_m`: a truncation of
    /// four voxels (at least 1 cm), the sensors' 0.2 m minimum range, weights capped at 64.
    #[must_use]
    pub fn new(voxel_m: f64, max_depth_m: f64) -> Self {
        Self {
            voxel_m,
            truncation_m: (4.0 * voxel_m).max(0.01),
            max_depth_m,
            min_depth_m: 0.2,
            max_weight: 64.0,
        }
    }
}

/// A fast hash of block coordinates (multiply and rotate per word, as rustc's FxHash):
/// raycasting looks blocks up millions of times a frame, and the keys are not chosen by
/// an adversary.
#[derive(Debug, Default, Clone, Copy)]
pub struct BlockHasher(u64);

impl BlockHasher {
    const SEED: u64 = 0x51_7c_c1_b7_27_22_0a_95;

    fn add(&mut self, word: u64) {
        self.0 = (self.0.rotate_left(5) ^ word).wrapping_mul(Self::SEED);
    }
}

impl Hasher for BlockHasher {
    fn write(&mut self, bytes: &[u8]) {
        for &byte in bytes {
            self.add(u64::from(byte));
        }
    }

    fn write_i32(&mut self, value: i32) {
        self.add(u64::from(value.cast_unsigned()));
    }

    fn finish(&self) -> u64 {
        self.0
    }
}

/// The volume.
pub struct TsdfVolume {
    params: TsdfParams,
    index: HashMap<IVec3, usize, BuildHasherDefault<BlockHasher>>,
    blocks: Vec<Block>,
    frames: u32,
}

/// The block holding global voxel `voxel`, and the voxel's index inside it.
#[must_use]
pub fn block_of(voxel: IVec3) -> (IVec3, usize) {
    let block = voxel.div_euclid(IVec3::splat(BLOCK_SIDE));
    let local = voxel - block * BLOCK_SIDE;
    (block, local_index(local))
}

/// Index of local voxel coordinates (each 0..8) inside a block: x fastest.
#[must_use]
pub fn local_index(local: IVec3) -> usize {
    (local.x + BLOCK_SIDE * (local.y + BLOCK_SIDE * local.z)) as usize
}

impl TsdfVolume {
    /// An empty volume.
    #[must_use]
    pub fn new(params: TsdfParams) -> Self {
        Self {
            params,
            index: HashMap::default(),
            blocks: Vec::new(),
            frames: 0,
        }
    }

    /// The parameters.
    #[must_use]
    pub fn params(&self) -> &TsdfParams {
        &self.params
    }

    /// Blocks allocated.
    #[must_use]
    pub fn block_count(&self) -> usize {
        self.blocks.len()
    }

    /// Bytes the voxels take.
    #[must_use]
    pub fn voxel_bytes(&self) -> usize {
        self.blocks.len() * BLOCK_VOXELS * std::mem::size_of::<Voxel>()
    }

    /// The centre of global voxel `voxel`, world frame, metres.
    #[must_use]
    pub fn voxel_centre_m(&self, voxel: IVec3) -> DVec3 {
        (voxel.as_dvec3() + DVec3::splat(0.5)) * self.params.voxel_m
    }

    /// The global voxel whose cell holds world point `p`.
    fn voxel_at(&self, p: DVec3) -> IVec3 {
        (p / self.params.voxel_m).floor().as_ivec3()
    }

    /// The voxel at global coordinates `voxel`, when its block exists.
    #[must_use]
    pub fn voxel(&self, voxel: IVec3) -> Option<&Voxel> {
        let (block, index) = block_of(voxel);
        let &at = self.index.get(&block)?;
        Some(&self.blocks[at].voxels[index])
    }

    /// The voxels of block `block` (block coordinates), when it exists.
    #[must_use]
    pub fn block(&self, block: IVec3) -> Option<&[Voxel]> {
        let &at = self.index.get(&block)?;
        Some(&self.blocks[at].voxels)
    }

    /// Every block: its coordinates (global voxel of its first voxel / 8) and voxels, in
    /// the order they were allocated.
    pub fn blocks(&self) -> impl Iterator<Item = (IVec3, &[Voxel])> {
        self.blocks
            .iter()
            .map(|b| (b.coordinate, b.voxels.as_slice()))
    }

    /// Fuses one depth frame (and its colour, registered to it) taken at
    /// `world_from_camera`.
    pub fn integrate(
        &mut self,
        depth: &DepthImage,
        color: Option<&RgbImage>,
        intrinsics: &Intrinsics,
        world_from_camera: &DAffine3,
    ) {
        self.frames += 1;
        let stamp = self.frames;
        let p = self.params;
        // Which blocks the frame reaches: those along each sampled ray within the
        // truncation of the measured surface.
        let step_m = p.voxel_m * f64::from(BLOCK_SIDE) * 0.5;
        let mut reached = Vec::new();
        for v in (0..depth.height_px).step_by(ALLOCATION_STRIDE_PX) {
            for u in (0..depth.width_px).step_by(ALLOCATION_STRIDE_PX) {
                let Some(d) = depth.at(u, v).map(f64::from) else {
                    continue;
                };
                if d < p.min_depth_m || d > p.max_depth_m {
                    continue;
                }
                let pixel = DVec2::new(f64::from(u), f64::from(v));
                let mut t = (d - p.truncation_m).max(p.min_depth_m * 0.5);
                while t <= d + p.truncation_m {
                    let world = world_from_camera.transform_point3(intrinsics.unproject(pixel, t));
                    reached.push(self.voxel_at(world).div_euclid(IVec3::splat(BLOCK_SIDE)));
                    t += step_m;
                }
            }
        }
        for block in reached {
            let next = self.blocks.len();
            let at = *self.index.entry(block).or_insert(next);
            if at == next {
                self.blocks.push(Block {
                    coordinate: block,
                    voxels: vec![Voxel::default(); BLOCK_VOXELS],
                    stamp: 0,
                });
            }
            self.blocks[at].stamp = stamp;
        }
        let camera_from_world = world_from_camera.inverse();
        let voxel_m = p.voxel_m;
        self.blocks
            .par_iter_mut()
            .filter(|block| block.stamp == stamp)
            .for_each(|block| {
                let origin = block.coordinate * BLOCK_SIDE;
                for (i, voxel) in block.voxels.iter_mut().enumerate() {
                    let i = i as i32;
                    let local = IVec3::new(
                        i % BLOCK_SIDE,
                        (i / BLOCK_SIDE) % BLOCK_SIDE,
                        i / (BLOCK_SIDE * BLOCK_SIDE),
                    );
                    let centre = ((origin + local).as_dvec3() + DVec3::splat(0.5)) * voxel_m;
                    let in_camera = camera_from_world.transform_point3(centre);
                    if in_camera.z < p.min_depth_m * 0.5 {
                        continue;
                    }
                    let Some(pixel) = intrinsics.project(in_camera) else {
                        continue;
                    };
                    let (u, v) = (pixel.x.round(), pixel.y.round());
                    if u < 0.0 || v < 0.0 {
                        continue;
                    }
                    let (u, v) = (u as u32, v as u32);
                    let Some(d) = depth.at(u, v).map(f64::from) else {
                        continue;
                    };
                    if d < p.min_depth_m || d > p.max_depth_m {
                        continue;
                    }
                    let distance = d - in_camera.z;
                    if distance < -p.truncation_m {
                        continue;
                    }
                    let sdf = (distance / p.truncation_m).min(1.0) as f32;
                    let weight = voxel.weight;
                    voxel.sdf = (voxel.sdf * weight + sdf) / (weight + 1.0);
                    voxel.weight = (weight + 1.0).min(p.max_weight);
                    if distance.abs() < p.truncation_m
                        && let Some(rgb) = color
                        && u < rgb.width_px
                        && v < rgb.height_px
                    {
                        let at = 3 * (v * rgb.width_px + u) as usize;
                        let cw = f32::from(voxel.color_weight);
                        for c in 0..3 {
                            let mean = (f32::from(voxel.color[c]) * cw
                                + f32::from(rgb.rgb[at + c]))
                                / (cw + 1.0);
                            voxel.color[c] = mean.round() as u8;
                        }
                        voxel.color_weight = (cw + 1.0).min(p.max_weight) as u8;
                    }
                }
            });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_flat_wall_fuses_to_distances_that_cross_zero_at_the_wall() {
        let k = Intrinsics {
            fx_px: 100.0,
            fy_px: 100.0,
            cx_px: 31.5,
            cy_px: 23.5,
            width_px: 64,
            height_px: 48,
        };
        let depth = DepthImage {
            width_px: 64,
            height_px: 48,
            depth_m: vec![1.0; 64 * 48],
        };
        let mut volume = TsdfVolume::new(TsdfParams::new(0.01, 3.0));
        volume.integrate(&depth, None, &k, &DAffine3::IDENTITY);
        assert!(volume.block_count() > 0);
        // Along the optical axis: positive in front of the wall, negative just behind.
        let at = |z_m: f64| {
            volume
                .voxel(volume.voxel_at(DVec3::new(0.0, 0.0, z_m)))
                .copied()
        };
        let front = at(0.985).unwrap();
        let back = at(1.015).unwrap();
        assert!(
            (front.weight - 1.0).abs() < f32::EPSILON && front.sdf > 0.0,
            "{front:?}"
        );
        assert!(back.sdf < 0.0, "{back:?}");
        // Voxel centres lie at (i + 0.5) cm: (1.0 − 0.985) / 0.04 = 0.375.
        assert!((front.sdf - 0.375).abs() < 1e-5, "{}", front.sdf);
        assert!((back.sdf + 0.375).abs() < 1e-5, "{}", back.sdf);
        // Far behind the truncation nothing was allocated or written.
        assert!(at(1.2).is_none_or(|v| v.weight == 0.0));
    }
}
