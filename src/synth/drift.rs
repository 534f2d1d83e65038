//! SLAM-like trajectory drift: a smooth random walk in the camera frame whose largest
//! translation and rotation over the sequence are chosen in 1–3 cm and 0.5–2°, plus
//! per-frame jitter (0.3 mm, 0.02°). Frame 0 has no drift. The estimated pose is
//! `world_from_camera_true · drift(t)`.

use glam::{DAffine3, DQuat, DVec3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::synth::random::normal;

/// Range of the largest drift translation, metres.
pub const DRIFT_TRANSLATION_M: (f64, f64) = (0.01, 0.03);
/// Range of the largest drift rotation, degrees.
pub const DRIFT_ROTATION_DEG: (f64, f64) = (0.5, 2.0);
/// Per-frame jitter standard deviation, metres.
pub const JITTER_TRANSLATION_M: f64 = 0.0003;
/// Per-frame jitter standard deviation, degrees.
pub const JITTER_ROTATION_DEG: f64 = 0.02;

/// A random walk of `frames` 3-vectors, smoothed over ~`smoothing` frames, starting at 0,
/// scaled so that its largest norm is `peak`.
fn smooth_walk(frames: usize, smoothing: f64, peak: f64, rng: &mut ChaCha8Rng) -> Vec<DVec3> {
    let steps: Vec<DVec3> = (0..frames)
        .map(|_| DVec3::new(normal(rng), normal(rng), normal(rng)))
        .collect();
    let radius = (3.0 * smoothing).ceil() as i64;
    let smoothed: Vec<DVec3> = (0..frames as i64)
        .map(|i| {
            let mut sum = DVec3::ZERO;
            let mut weight = 0.0;
            for k in -radius..=radius {
                if let Some(step) = usize::try_from(i + k).ok().and_then(|j| steps.get(j)) {
                    let w = (-0.5 * (k as f64 / smoothing).powi(2)).exp();
                    sum += w * *step;
                    weight += w;
                }
            }
            sum / weight
        })
        .collect();
    let mut walk = Vec::with_capacity(frames);
    let mut position = DVec3::ZERO;
    for (i, step) in smoothed.iter().enumerate() {
        if i > 0 {
            position += *step;
        }
        walk.push(position);
    }
    let largest = walk.iter().map(|p| p.length()).fold(0.0, f64::max);
    if largest > 0.0 {
        for p in &mut walk {
            *p *= peak / largest;
        }
    }
    walk
}

/// The drift of each frame, as a camera-frame rigid transform.
#[must_use]
pub fn drift(frames: usize, rng: &mut ChaCha8Rng) -> Vec<DAffine3> {
    let peak_translation = rng.random_range(DRIFT_TRANSLATION_M.0..DRIFT_TRANSLATION_M.1);
    let peak_rotation = rng
        .random_range(DRIFT_ROTATION_DEG.0..DRIFT_ROTATION_DEG.1)
        .to_radians();
    let smoothing = (frames as f64 / 12.0).max(2.0);
    let translations = smooth_walk(frames, smoothing, peak_translation, rng);
    let rotations = smooth_walk(frames, smoothing, peak_rotation, rng);
    translations
        .into_iter()
        .zip(rotations)
        .enumerate()
        .map(|(i, (t, r))| {
            let (jitter_t, jitter_r) = if i == 0 {
                (DVec3::ZERO, DVec3::ZERO)
            } else {
                (
                    JITTER_TRANSLATION_M * DVec3::new(normal(rng), normal(rng), normal(rng)),
                    JITTER_ROTATION_DEG.to_radians()
                        * DVec3::new(normal(rng), normal(rng), normal(rng)),
                )
            };
            DAffine3::from_rotation_translation(DQuat::from_scaled_axis(r + jitter_r), t + jitter_t)
        })
        .collect()
}
