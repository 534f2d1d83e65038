//! The trajectory's clock against the depth images'.
//!
//! A motion-capture system or an external tracker stamps its poses on its own clock. An
//! offset of a few tens of milliseconds puts every pose where the camera was a moment
//! before or after its image was taken: in a fast sweep, several pixels everywhere. The
//! shared TUM fr1/rpy frames fit best with poses about 17 ms early. The offset is
//! estimated from the depth images alone, with no model and no refinement. Each sampled
//! frame's depth is moved into the frame about a third of a second later, with both
//! poses looked up at each candidate offset, and compared with that frame's own depth.
//! The offset with the least disagreement (the mean over the pairs' points, each
//! truncated) wins.

use glam::{DAffine3, DVec2, DVec3};
use rayon::prelude::*;
use serde::Serialize;

use crate::io::sequence::Sequence;
use crate::io::trajectory::read_tum_trajectory;
use crate::model::{DepthImage, Intrinsics};

/// How the offset is searched for.
#[derive(Debug, Clone, Copy)]
pub struct ClockParams {
    /// Offsets from −this to +this are tried, seconds.
    pub search_s: f64,
    /// Between offsets tried, seconds.
    pub step_s: f64,
    /// Frame pairs compared, at most.
    pub pairs: usize,
    /// Time between the two frames of a pair, at least, seconds.
    pub baseline_s: f64,
    /// Every this many pixels of the first frame's depth, in each direction, are moved.
    pub pixel_step: u32,
    /// Disagreements are counted up to this (occlusions, the edges of surfaces), metres.
    pub outlier_m: f64,
}

impl Default for ClockParams {
    fn default() -> Self {
        Self {
            search_s: 0.05,
            step_s: 0.002,
            pairs: 24,
            baseline_s: 0.3,
            pixel_step: 8,
            outlier_m: 0.05,
        }
    }
}

/// What the depth images say about the trajectory's clock.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ClockEstimate {
    /// The offset that fits best, seconds: added to an image's timestamp to find its pose
    /// (`trajectory_offset_s`).
    pub best_offset_s: f64,
    /// The offset the sequence uses now, seconds.
    pub offset_in_use_s: f64,
    /// Depth disagreement at `best_offset_s`, metres: the mean over the frame pairs and
    /// their points, each point's at most [`ClockParams::outlier_m`].
    pub disagreement_at_best_m: f64,
    /// The same at `offset_in_use_s`, metres.
    pub disagreement_in_use_m: f64,
    /// Frame pairs compared.
    pub pairs: usize,
    /// Whether the offset should be changed: the best fits clearly better (by a tenth),
    /// lies at least two steps from the one in use, and inside the range searched.
    pub suggests_change: bool,
}

impl ClockEstimate {
    /// What to tell the user when the estimate suggests another offset: the value to set
    /// in `sequence.toml`, and the evidence.
    #[must_use]
    pub fn advice(&self) -> Option<String> {
        self.suggests_change.then(|| {
            format!(
                "the depth images agree best with the poses {:+.1} ms from their timestamps (depth disagreement between frames {:.1} mm there, {:.1} mm at {:+.1} ms, {} frame pairs): the trajectory's clock looks offset; set trajectory_offset_s = {:.4} in sequence.toml",
                self.best_offset_s * 1e3,
                self.disagreement_at_best_m * 1e3,
                self.disagreement_in_use_m * 1e3,
                self.offset_in_use_s * 1e3,
                self.pairs,
                self.best_offset_s
            )
        })
    }
}

/// Why the clock could not be estimated.
#[derive(Debug, thiserror::Error)]
pub enum ClockError {
    /// The trajectory file did not read.
    #[error(transparent)]
    Trajectory(#[from] crate::io::FileError),
    /// A depth image did not decode.
    #[error(transparent)]
    Depth(#[from] crate::io::sequence::FrameError),
}

/// Estimates the trajectory's clock offset of `sequence`; `None` when its poses come
/// from no timestamped trajectory file or too few frame pairs have poses at every offset
/// tried.
pub fn estimate_trajectory_offset(
    sequence: &Sequence,
    params: &ClockParams,
) -> Result<Option<ClockEstimate>, ClockError> {
    let Some(summary) = &sequence.trajectory else {
        return Ok(None);
    };
    let Some(path) = &summary.path else {
        return Ok(None);
    };
    let trajectory = read_tum_trajectory(path)?;
    let steps = (params.search_s / params.step_s).round() as i64;
    let in_use = summary.offset_s;
    // Candidate offsets about the one in use; the one in use among them.
    let offsets: Vec<f64> = (-steps..=steps)
        .map(|k| in_use + k as f64 * params.step_s)
        .collect();
    let pose = |t: f64| trajectory.at(t, summary.max_difference_s);
    let pairs = frame_pairs(sequence, params, &offsets, &pose);
    if pairs.len() < 3 {
        return Ok(None);
    }
    let k = sequence.intrinsics.value;
    // Each pair's disagreement at every offset, its two images dropped as soon as it is
    // done (a few dozen decoded images at once would double the export's memory).
    let per_pair: Vec<Vec<Option<f64>>> = pairs
        .par_iter()
        .map(|&(i, j)| -> Result<Vec<Option<f64>>, ClockError> {
            let pair = PairDepth {
                times_s: [
                    sequence.frames[i].depth_timestamp_s,
                    sequence.frames[j].depth_timestamp_s,
                ],
                points: sampled_points(&sequence.load_depth(i)?, &k, params.pixel_step),
                second: sequence.load_depth(j)?,
            };
            Ok(offsets
                .iter()
                .map(|&offset| {
                    let world_from_first = pose(pair.times_s[0] + offset)?;
                    let world_from_second = pose(pair.times_s[1] + offset)?;
                    let second_from_first = world_from_second.inverse() * world_from_first;
                    mean_disagreement_m(&pair, &second_from_first, &k, params.outlier_m)
                })
                .collect())
        })
        .collect::<Result<_, _>>()?;
    // The mean over pairs (the pairs where the camera moves fast say the most), at the
    // offsets where every pair can be compared.
    let curve: Vec<f64> = (0..offsets.len())
        .map(|o| {
            per_pair
                .iter()
                .map(|pair| pair[o])
                .collect::<Option<Vec<f64>>>()
                .map_or(f64::INFINITY, |values| {
                    values.iter().sum::<f64>() / values.len() as f64
                })
        })
        .collect();
    let centre = steps as usize;
    let (best, _) = curve
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))
        .unwrap_or((centre, &f64::INFINITY));
    let best_offset_s = refined_minimum(&offsets, &curve, best);
    let interior = best > 0 && best + 1 < curve.len();
    Ok(Some(ClockEstimate {
        best_offset_s,
        offset_in_use_s: in_use,
        disagreement_at_best_m: curve[best],
        disagreement_in_use_m: curve[centre],
        pairs: per_pair.len(),
        suggests_change: interior
            && best.abs_diff(centre) >= 2
            && curve[best] <= 0.9 * curve[centre],
    }))
}

/// One frame pair's depth: the first frame's sampled points (its camera frame), the
/// second frame's image, and both depth timestamps.
struct PairDepth {
    times_s: [f64; 2],
    points: Vec<DVec3>,
    second: DepthImage,
}

/// Up to `params.pairs` frame pairs, spread over the sequence, each at least
/// `params.baseline_s` apart and with poses at every offset.
fn frame_pairs(
    sequence: &Sequence,
    params: &ClockParams,
    offsets: &[f64],
    pose: &(dyn Fn(f64) -> Option<DAffine3> + Sync),
) -> Vec<(usize, usize)> {
    let frames = &sequence.frames;
    let usable = |i: usize| {
        frames[i].unusable.is_none()
            && offsets
                .iter()
                .all(|o| pose(frames[i].depth_timestamp_s + o).is_some())
    };
    let mut candidates = Vec::new();
    for i in 0..frames.len() {
        let t = frames[i].depth_timestamp_s;
        let Some(j) =
            (i + 1..frames.len()).find(|&j| frames[j].depth_timestamp_s - t >= params.baseline_s)
        else {
            break;
        };
        candidates.push((i, j));
    }
    let every = candidates.len().div_ceil(params.pairs.max(1)).max(1);
    candidates
        .into_iter()
        .step_by(every)
        .filter(|&(i, j)| usable(i) && usable(j))
        .collect()
}

/// The measured points of `depth` every `step` pixels, camera frame.
fn sampled_points(depth: &DepthImage, k: &Intrinsics, step: u32) -> Vec<DVec3> {
    let mut points = Vec::new();
    for v in (0..depth.height_px).step_by(step as usize) {
        for u in (0..depth.width_px).step_by(step as usize) {
            if let Some(d) = depth.at(u, v) {
                points.push(k.unproject(DVec2::new(f64::from(u), f64::from(v)), f64::from(d)));
            }
        }
    }
    points
}

/// The mean of |predicted − measured| depth, each at most `outlier_m`, over the first
/// frame's points that land on a measured pixel of the second frame; `None` when fewer
/// than a hundred land. (A median hides the change: most points lie on surfaces that a
/// small timing error barely moves, and the fit shows at the edges and the near
/// surfaces, which a truncated mean counts. On the shared TUM frames the median's best
/// offset was 12 ms early, the mean's 17 ms, where ICP's corrections are smallest.)
fn mean_disagreement_m(
    pair: &PairDepth,
    second_from_first: &DAffine3,
    k: &Intrinsics,
    outlier_m: f64,
) -> Option<f64> {
    let errors: Vec<f64> = pair
        .points
        .iter()
        .filter_map(|p| {
            let q = second_from_first.transform_point3(*p);
            let pixel = k.project(q)?;
            let (u, v) = (pixel.x.round(), pixel.y.round());
            if u < 0.0 || v < 0.0 {
                return None;
            }
            let measured = pair.second.at(u as u32, v as u32)?;
            Some((q.z - f64::from(measured)).abs().min(outlier_m))
        })
        .collect();
    if errors.len() < 100 {
        return None;
    }
    Some(errors.iter().sum::<f64>() / errors.len() as f64)
}

/// The minimum of the parabola through the curve's lowest sample and its two
/// neighbours, within a step of the sample; the sample itself at the range's ends.
fn refined_minimum(offsets: &[f64], curve: &[f64], best: usize) -> f64 {
    if best == 0 || best + 1 >= curve.len() {
        return offsets[best];
    }
    let (a, b, c) = (curve[best - 1], curve[best], curve[best + 1]);
    let denominator = a - 2.0 * b + c;
    if !denominator.is_finite() || denominator <= 0.0 {
        return offsets[best];
    }
    let shift = (0.5 * (a - c) / denominator).clamp(-1.0, 1.0);
    offsets[best] + shift * (offsets[best + 1] - offsets[best])
}
