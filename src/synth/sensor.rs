//! A structured-light depth sensor's errors, applied to exact rendered depth:
//! - axial noise σ(z) = 1.2 mm + 1.9 mm·(z − 0.4 m)² (Nguyen, Izadi and Lovell 2012, Kinect);
//! - disparity quantisation: z = f·b/d with d rounded to 1/8 pixel, baseline b = 7.5 cm;
//! - holes where the surface is seen at a grazing angle (probability rising from 0 at
//!   cos θ = 0.35 to 1 at cos θ = 0.15, θ between the ray and the normal), at depth edges
//!   (the far side of a jump over 4 cm loses its pixel with probability 0.6) and 0.5%
//!   random dropouts;
//! - nothing beyond [`MAX_RANGE_M`] or nearer than [`MIN_RANGE_M`].

use glam::Vec3;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::synth::random::normal;

/// Farthest measured depth, metres.
pub const MAX_RANGE_M: f32 = 4.0;
/// Nearest measured depth, metres.
pub const MIN_RANGE_M: f32 = 0.3;
/// Projector–camera baseline, metres.
pub const BASELINE_M: f64 = 0.075;

/// Axial noise standard deviation at depth `z`, metres.
#[must_use]
pub fn axial_sigma_m(depth_m: f64) -> f64 {
    0.0012 + 0.0019 * (depth_m - 0.4).powi(2)
}

/// Turns exact depth (and the camera-frame normals and rays behind it) into a sensor
/// reading.
#[must_use]
pub fn measure(
    exact_depth_m: &[f32],
    normals_in_camera: &[Vec3],
    width_px: usize,
    fx_px: f64,
    cx_px: f64,
    cy_px: f64,
    rng: &mut ChaCha8Rng,
) -> Vec<f32> {
    let height_px = exact_depth_m.len() / width_px;
    let mut measured = vec![0.0f32; exact_depth_m.len()];
    for v in 0..height_px {
        for u in 0..width_px {
            let i = v * width_px + u;
            let z = exact_depth_m[i];
            // Draw every random number for every pixel so that streams stay aligned.
            let (noise, drop_grazing, drop_edge, drop_random): (f64, f64, f64, f64) =
                (normal(rng), rng.random(), rng.random(), rng.random());
            if !(MIN_RANGE_M..=MAX_RANGE_M).contains(&z) {
                continue;
            }
            let ray = Vec3::new(
                ((u as f64 - cx_px) / fx_px) as f32,
                ((v as f64 - cy_px) / fx_px) as f32,
                1.0,
            )
            .normalize_or_zero();
            let cos_theta = f64::from(normals_in_camera[i].dot(-ray).abs());
            let p_grazing = ((0.35 - cos_theta) / 0.2).clamp(0.0, 1.0);
            let far_side_of_edge =
                [(-1i64, 0i64), (1, 0), (0, -1), (0, 1)]
                    .iter()
                    .any(|&(du, dv)| {
                        let (uu, vv) = (u as i64 + du, v as i64 + dv);
                        if uu < 0 || vv < 0 || uu >= width_px as i64 || vv >= height_px as i64 {
                            return false;
                        }
                        let other = exact_depth_m[vv as usize * width_px + uu as usize];
                        other == 0.0 || z - other > 0.04
                    });
            if drop_grazing < p_grazing
                || (far_side_of_edge && drop_edge < 0.6)
                || drop_random < 0.005
            {
                continue;
            }
            let noisy = f64::from(z) + axial_sigma_m(f64::from(z)) * noise;
            let disparity = fx_px * BASELINE_M / noisy;
            let quantised = (disparity * 8.0).round() / 8.0;
            if quantised > 0.0 {
                measured[i] = (fx_px * BASELINE_M / quantised) as f32;
            }
        }
    }
    measured
}

/// Unit direction towards the scenes' light, world frame (z up): a light above and to
/// one side that stays where it is while the camera moves, as a room's lights do.
pub const LIGHT_TOWARDS_WORLD: Vec3 = Vec3::new(0.3509, -0.2506, 0.9023);

/// Lambert-shaded colour with sensor noise: albedo × (0.35 + 0.65·max(0, n·l)) + N(0, 1.5),
/// with `light_in_camera` the unit direction towards the light in the camera's frame (so
/// that a surface's shade does not change with the viewpoint).
#[must_use]
pub fn shade_rgb(
    albedo: &[[u8; 3]],
    normals_in_camera: &[Vec3],
    hit: &[bool],
    light_in_camera: Vec3,
    rng: &mut ChaCha8Rng,
) -> Vec<u8> {
    let light = light_in_camera;
    let mut rgb = Vec::with_capacity(albedo.len() * 3);
    for i in 0..albedo.len() {
        let base = if hit[i] {
            let lambert = normals_in_camera[i].dot(light).max(0.0);
            albedo[i].map(|c| f64::from(c) * (0.35 + 0.65 * f64::from(lambert)))
        } else {
            [40.0, 40.0, 45.0]
        };
        for c in base {
            rgb.push((c + 1.5 * normal(rng)).round().clamp(0.0, 255.0) as u8);
        }
    }
    rgb
}
