//! Object-level point-to-plane ICP between a frame's measured depth and the
//! reconstruction rendered at the frame's estimated pose (Chen & Medioni 1992, with the
//! projective association of KinectFusion).
//!
//! Source: measured points of the frame (camera frame of the true, unknown pose) whose
//! world position lies in the object's region dilated by `crop_margin_m`. Target: the
//! rendered reconstruction (camera frame of the estimated pose) inside the object's region,
//! with its face normals. Each iteration moves the source points by the current estimate,
//! projects them into the rendered view and pairs each with the surface seen at that pixel.
//! The residual is `(T·p − q)·n`; each step solves the 6×6 normal equations
//! `JᵀWJ ξ = −JᵀW r` with `J = [((p − c) × n) / L, n]` (rotations about the measured
//! points' centroid `c`, scaled by their lever arm `L`) and Huber weights `W`, only along
//! the directions the geometry constrains ([`crate::refine::degeneracy`]): sliding along a
//! plane or a plane with a few small bumps, or turning about a cylinder's axis, keeps the
//! trajectory's value instead of fitting the small differences between the measured and
//! the reconstructed surface.
//!
//! The result `T` maps the true camera frame to the estimated one, so
//! `world_from_camera_corrected = world_from_camera_estimated · T`.

use glam::{DAffine3, DMat3, DVec3, Vec3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::geometry::render::{NO_FACE, PixelWindow, RenderedView};
use crate::model::{DepthImage, Intrinsics};
use crate::refine::degeneracy::{Constraints, DirectionStatus};

/// ICP parameters (metres and degrees).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct IcpParams {
    /// Most iterations.
    pub max_iterations: usize,
    /// Pairs farther apart than this are not correspondences in the first iteration,
    /// metres; the limit shrinks by 20% each iteration down to `min_correspondence_m`.
    pub max_correspondence_m: f64,
    /// The smallest correspondence limit, metres.
    pub min_correspondence_m: f64,
    /// Residuals beyond this are down-weighted (Huber), metres.
    pub huber_m: f64,
    /// The measured crop is the object region grown by this, metres (covers the drift).
    pub crop_margin_m: f64,
    /// At most about this many measured points are aligned (the window is sampled on a
    /// regular grid coarse enough to stay under it).
    pub max_source_points: usize,
    /// Stop when a step moves less than this, metres (a rotation counting as the
    /// displacement it causes at the measured points' lever arm).
    pub convergence: f64,
    /// Stop when the truncated cost at the smallest correspondence limit has not fallen
    /// below its lowest for this many iterations: on real depth the association often
    /// cycles among states 10-100 µm apart (a tenth of a pixel) and never meets
    /// `convergence` (the RealSense tabletop's open box ran 96 of 138 alignments to
    /// `max_iterations`, one in an exact cycle of 15 iterations).
    pub stall_iterations: usize,
    /// Fewer correspondences than this: failure.
    pub min_correspondences: usize,
    /// A fitness (correspondences / source points) below this: failure.
    pub min_fitness: f64,
    /// A correction larger than this is implausible: failure, metres.
    pub max_correction_m: f64,
    /// A rotation larger than this is implausible: failure, degrees.
    pub max_correction_deg: f64,
    /// An inlier RMSE above this: failure, metres.
    pub max_rmse_m: f64,
    /// A direction of the update with a strength below this is left as the trajectory has
    /// it (see [`crate::refine::degeneracy`]): 0.001 is a surface whose normals tilt about
    /// 1.8° RMS along it. (0.01 freezes directions the barrel and the crate constrain:
    /// their medians grow by 0.17 and 0.03 px, and no real recording gains.) When no
    /// direction reaches it, ICP fails.
    pub min_direction_strength: f64,
    /// A correction that moves the keypoints by more than this, pixels, is checked by
    /// aligning each half of the measured points on its own (split across the points'
    /// longest extent, each started from the whole's answer): when the halves put the
    /// keypoints more than this apart, the correction must be at least
    /// `1 / max_half_disagreement` times larger than their disagreement.
    pub max_half_spread_px: f64,
    /// See `max_half_spread_px`: the largest disagreement between the halves, as a
    /// fraction of the correction, that still counts as agreement.
    pub max_half_disagreement: f64,
    /// A correction that moves the keypoints by more than `max_half_spread_px` is also
    /// checked against the scene around the object: the measured points between the
    /// region grown by `crop_margin_m` and the region grown by this, metres, must fit the
    /// model no worse at the corrected pose than at the trajectory's, and, aligned on
    /// their own from the correction, agree with it by the halves' rule or complete it
    /// where the object leaves a direction free ([`crate::refine::neighbourhood`]). A camera pose error moves the whole image; a
    /// correction the scene around disagrees with fits something else (a model smeared
    /// over several poses, distorted depth, poses taken at another time than the depth).
    /// At most `crop_margin_m` turns the check off.
    pub neighbourhood_reach_m: f64,
    /// See `neighbourhood_reach_m`: how much worse (truncated cost, as a fraction) the
    /// scene around must fit the corrected pose than the trajectory's, or than its own
    /// alignment, before it refuses the correction; smaller differences are noise (a
    /// flat table around the object fits a pose moved along it as well).
    pub neighbourhood_tolerance: f64,
    /// The target is rendered with one pixel per `target_pixel_step`² image pixels
    /// ([`crate::model::Intrinsics::coarser`]): 2 draws a quarter of the pixels, and a
    /// point-to-plane residual hardly changes when its partner moves along the surface
    /// (slightly less accurate all the same; 1, the default, renders every pixel).
    pub target_pixel_step: u32,
}

impl Default for IcpParams {
    fn default() -> Self {
        Self {
            max_iterations: 50,
            max_correspondence_m: 0.08,
            min_correspondence_m: 0.01,
            huber_m: 0.005,
            crop_margin_m: 0.05,
            max_source_points: 4000,
            convergence: 1e-6,
            stall_iterations: 5,
            min_correspondences: 150,
            min_fitness: 0.25,
            max_correction_m: 0.1,
            max_correction_deg: 10.0,
            max_rmse_m: 0.012,
            min_direction_strength: 0.001,
            max_half_spread_px: 1.0,
            max_half_disagreement: 0.5,
            neighbourhood_reach_m: 0.4,
            neighbourhood_tolerance: 0.05,
            target_pixel_step: 1,
        }
    }
}

/// A successful alignment.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct IcpResult {
    /// Maps the true camera frame to the estimated camera frame.
    #[serde(skip)]
    pub estimated_from_true: DAffine3,
    /// Correspondences / source points at the end.
    pub fitness: f64,
    /// RMSE of the point-to-plane residuals of the correspondences, metres.
    pub inlier_rmse_m: f64,
    /// Iterations run.
    pub iterations: usize,
    /// Correspondences at the end.
    pub correspondences: usize,
    /// Source points used.
    pub source_points: usize,
    /// Whether the trajectory's pose was kept because it fits the measured surface at
    /// least as well as ICP's answer ([`truncated_cost`]); `estimated_from_true` is then
    /// the identity.
    pub kept_trajectory_pose: bool,
    /// Weakest over strongest direction strength of the last iteration (1: every
    /// direction constrained alike).
    pub conditioning: f64,
    /// How many of the six directions were corrected (the others keep the trajectory's
    /// pose).
    pub corrected_directions: usize,
    /// The six directions of the update, strongest first, and which were corrected.
    pub directions: [DirectionStatus; 6],
    /// Whether the alignment started from the previous frame's correction (see
    /// [`crate::refine::object_level::refine_object`]) instead of searching from the
    /// trajectory's pose.
    #[serde(default)]
    pub warm_started: bool,
    /// What the scene around the object made of the correction
    /// ([`crate::refine::neighbourhood`]).
    #[serde(default)]
    pub neighbourhood: NeighbourhoodVerdict,
}

/// What the scene around the object made of an accepted correction.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NeighbourhoodVerdict {
    /// Not judged: the correction was too small to check, the scene around too small to
    /// judge, or the answer lay within a pixel of a correction the scene bore out earlier
    /// in the run.
    #[default]
    Unchecked,
    /// Checked, and borne out.
    BorneOut,
    /// Its own alignment fitted it clearly better, along directions the object's
    /// measured surface leaves free (a box seen face-on, a keyboard's repeating keys):
    /// the pose it found was taken (the fitness, RMSE and directions stay those of the
    /// object's own alignment).
    Completed,
}

/// Why ICP gave up; the frame keeps its estimated pose.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, thiserror::Error)]
#[serde(rename_all = "snake_case", tag = "reason")]
pub enum IcpFailure {
    /// Not enough measured or rendered points in the object's region.
    #[error("too few points: {found} correspondences, {needed} needed")]
    TooFewPoints {
        /// Found.
        found: usize,
        /// Needed.
        needed: usize,
    },
    /// Too few of the measured points found a partner.
    #[error("low fitness {fitness:.2} (minimum {minimum})")]
    LowFitness {
        /// Reached.
        fitness: f64,
        /// Required.
        minimum: f64,
    },
    /// The correction is larger than any plausible drift.
    #[error("implausible correction of {translation_m:.3} m and {rotation_deg:.2}°")]
    ImplausibleCorrection {
        /// Translation.
        translation_m: f64,
        /// Rotation.
        rotation_deg: f64,
    },
    /// The geometry constrains no direction of the drift well enough to correct it.
    #[error(
        "degenerate geometry: the best-constrained direction has strength {strongest:.3}, \
         below {minimum}"
    )]
    Degenerate {
        /// The strongest direction's strength.
        strongest: f64,
        /// Required.
        minimum: f64,
    },
    /// The two halves of the object's region, aligned on their own, move the keypoints
    /// differently by more than the correction can be trusted with: the measured surface
    /// differs from the reconstruction by more than a rigid motion (sensor distortion, a
    /// model that smears several poses, a periodic pattern), and the correction would fit
    /// that difference rather than the drift.
    #[error(
        "the region's halves disagree: they move the keypoints {spread_px:.1} px apart, \
         for a correction of {correction_px:.1} px"
    )]
    Inconsistent {
        /// Mean distance between the keypoints as each half moves them, pixels.
        spread_px: f64,
        /// Mean keypoint move of the whole region's correction, pixels.
        correction_px: f64,
    },
    /// The scene around the object, aligned on its own from the correction, moves the
    /// keypoints elsewhere by more than the correction can be trusted with: the
    /// correction is no camera pose error (which would move the whole image alike) but
    /// fits a difference between the object's measured surface and the model.
    #[error(
        "the scene around disagrees: it moves the keypoints {spread_px:.1} px away from \
         the correction of {correction_px:.1} px"
    )]
    NeighbourhoodDisagrees {
        /// Mean distance between the keypoints as the object's correction and the
        /// scene's alignment move them, pixels.
        spread_px: f64,
        /// Mean keypoint move of the object's correction, pixels.
        correction_px: f64,
    },
    /// The measured surfaces around the object fit the model worse at the corrected pose
    /// than at the trajectory's: a camera pose error would have moved them too, so the
    /// correction fits something the object's surface alone shows.
    #[error(
        "the scene around fits worse: {corrected_rms_m:.4} m at the correction against \
         {start_rms_m:.4} m at the trajectory's pose (truncated RMS)"
    )]
    NeighbourhoodFitsWorse {
        /// Truncated RMS point-to-plane residual of the scene around at the trajectory's
        /// pose, metres.
        start_rms_m: f64,
        /// The same at the corrected pose, metres.
        corrected_rms_m: f64,
    },
    /// The surfaces do not fit after alignment.
    #[error("inlier RMSE {rmse_m:.4} m above {maximum_m} m")]
    HighRmse {
        /// Reached.
        rmse_m: f64,
        /// Allowed.
        maximum_m: f64,
    },
}

/// What ICP needs of the rendered reconstruction.
pub struct IcpTarget<'a> {
    /// The reconstruction rendered at the estimated pose over a window.
    pub view: &'a RenderedView,
    /// Unit normal of each face (or surfel) in the estimated camera frame.
    pub face_normals_in_camera: &'a (dyn Fn(u32) -> Vec3 + Sync),
    /// Whether a point of the estimated camera frame is inside the object's region.
    pub in_region: &'a (dyn Fn(DVec3) -> bool + Sync),
    /// Whether a point of the estimated camera frame is inside the dilated region.
    pub in_dilated_region: &'a (dyn Fn(DVec3) -> bool + Sync),
}

/// The measured points ICP aligns: back-projected pixels of `measured` inside `window` (the
/// object's window grown by the drift margin) on a grid giving at most about
/// `max_points`, kept when inside the dilated region.
#[must_use]
pub fn source_points(
    measured: &DepthImage,
    intrinsics: &Intrinsics,
    target: &IcpTarget<'_>,
    window: PixelWindow,
    max_points: usize,
) -> Vec<DVec3> {
    let w = window;
    let stride = ((w.len() as f64 / max_points.max(1) as f64).sqrt().ceil() as u32).max(1);
    let mut points = Vec::new();
    for v in (w.v0..w.v0 + w.height).step_by(stride as usize) {
        for u in (w.u0..w.u0 + w.width).step_by(stride as usize) {
            if let Some(d) = measured.at(u, v) {
                let p = intrinsics
                    .unproject(glam::DVec2::new(f64::from(u), f64::from(v)), f64::from(d));
                if (target.in_dilated_region)(p) {
                    points.push(p);
                }
            }
        }
    }
    points
}

/// The centroid of the source points and their RMS distance from it, metres (at least
/// 1 cm): the pivot of the update's rotations and the lever arm that converts them to
/// displacements, so that the six directions of a step are comparable.
fn pivot_and_lever_arm(source: &[DVec3]) -> (DVec3, f64) {
    if source.is_empty() {
        return (DVec3::ZERO, 1.0);
    }
    let centroid = source.iter().copied().sum::<DVec3>() / source.len() as f64;
    let spread = source
        .iter()
        .map(|p| p.distance_squared(centroid))
        .sum::<f64>()
        / source.len() as f64;
    (centroid, spread.sqrt().max(0.01))
}

/// The source points split in two at the median of their longest extent (the principal
/// axis of their spread): two halves that see different parts of the surface.
#[must_use]
pub fn split_halves(source: &[DVec3]) -> (Vec<DVec3>, Vec<DVec3>) {
    let (centroid, _) = pivot_and_lever_arm(source);
    let mut covariance = DMat3::ZERO;
    for p in source {
        let d = *p - centroid;
        covariance += DMat3::from_cols(d * d.x, d * d.y, d * d.z);
    }
    let m = nalgebra::Matrix3::from_fn(|r, c| covariance.col(c)[r]);
    let eigen = nalgebra::SymmetricEigen::new(m);
    let largest = eigen.eigenvalues.imax();
    let axis = eigen.eigenvectors.column(largest);
    let axis = DVec3::new(axis[0], axis[1], axis[2]);
    let mut along: Vec<f64> = source.iter().map(|p| (*p - centroid).dot(axis)).collect();
    let mut sorted = along.clone();
    sorted.sort_by(f64::total_cmp);
    let median = sorted.get(sorted.len() / 2).copied().unwrap_or(0.0);
    let (mut low, mut high) = (Vec::new(), Vec::new());
    for (p, a) in source.iter().zip(along.drain(..)) {
        if a < median {
            low.push(*p);
        } else {
            high.push(*p);
        }
    }
    (low, high)
}

/// Normal matrix, right-hand side, correspondences, squared residuals and weights of one
/// pass (scaled units, see [`crate::refine::degeneracy`]).
type Sums = (
    nalgebra::Matrix6<f64>,
    nalgebra::Vector6<f64>,
    usize,
    f64,
    f64,
);

/// The rigid motion of a scaled update `xi` (rotation part times the lever arm, then the
/// translation) about `pivot`: `x ↦ R (x − pivot) + pivot + t`.
fn motion(xi: &nalgebra::Vector6<f64>, pivot: DVec3, lever_arm_m: f64) -> DAffine3 {
    let omega = DVec3::new(xi[0], xi[1], xi[2]) / lever_arm_m;
    let rotation = DMat3::from_quat(glam::DQuat::from_scaled_axis(omega));
    let t = DVec3::new(xi[3], xi[4], xi[5]);
    DAffine3::from_mat3_translation(rotation, pivot + t - rotation * pivot)
}

/// The scaled update of `transform` about `pivot` (the inverse of [`motion`]).
fn update_of(transform: &DAffine3, pivot: DVec3, lever_arm_m: f64) -> nalgebra::Vector6<f64> {
    let omega = glam::DQuat::from_mat3(&transform.matrix3).to_scaled_axis() * lever_arm_m;
    let t = transform.transform_point3(pivot) - pivot;
    nalgebra::Vector6::new(omega.x, omega.y, omega.z, t.x, t.y, t.z)
}

/// `x.round()` (half away from zero) without a call into libm (x86-64's baseline has no
/// rounding instruction, and ICP rounds twice per point and iteration). Exact for
/// |x| < 2⁵²; beyond, it saturates, which the window's bounds reject anyway.
fn round(x: f64) -> f64 {
    let whole = x as i64 as f64;
    let rest = x - whole;
    if rest >= 0.5 {
        whole + 1.0
    } else if rest <= -0.5 {
        whole - 1.0
    } else {
        whole
    }
}

/// The surface seen in the rendered view where point `q` (estimated camera frame)
/// projects: its normal and the point-to-plane residual, when it lies within
/// `max_distance_m` of `q` and inside the object's region.
fn partner(
    q: DVec3,
    intrinsics: &Intrinsics,
    target: &IcpTarget<'_>,
    max_distance_m: f64,
) -> Option<(DVec3, f64)> {
    let view = target.view;
    let window = view.window;
    let pixel = intrinsics.project(q)?;
    let (u, v) = (round(pixel.x), round(pixel.y));
    if u < f64::from(window.u0) || v < f64::from(window.v0) {
        return None;
    }
    let (u, v) = (u as u32, v as u32);
    if u >= window.u0 + window.width || v >= window.v0 + window.height {
        return None;
    }
    let index = ((v - window.v0) * window.width + (u - window.u0)) as usize;
    let face = view.face_ids[index];
    let depth = view.depth_m[index];
    if face == NO_FACE || depth <= 0.0 {
        return None;
    }
    let on_model = intrinsics.unproject(
        glam::DVec2::new(f64::from(u), f64::from(v)),
        f64::from(depth),
    );
    if (q - on_model).length() > max_distance_m || !(target.in_region)(on_model) {
        return None;
    }
    let normal = (target.face_normals_in_camera)(face).as_dvec3();
    Some((normal, (q - on_model).dot(normal)))
}

/// How badly `source` moved by `estimated_from_true` fits the target: the mean over all
/// source points of the squared point-to-plane residual, truncated at `limit_m` (a point
/// without a partner within `limit_m` counts as `limit_m`²). Unlike ICP's own sums it
/// compares poses fairly, whatever they pair.
#[must_use]
pub fn truncated_cost(
    source: &[DVec3],
    intrinsics: &Intrinsics,
    target: &IcpTarget<'_>,
    estimated_from_true: &DAffine3,
    limit_m: f64,
) -> f64 {
    let cap = limit_m * limit_m;
    let sum: f64 = source
        .par_chunks(512)
        .map(|chunk| {
            chunk
                .iter()
                .map(|p| {
                    let q = estimated_from_true.transform_point3(*p);
                    partner(q, intrinsics, target, limit_m).map_or(cap, |(_, r)| (r * r).min(cap))
                })
                .sum::<f64>()
        })
        .collect::<Vec<f64>>()
        .iter()
        .sum();
    sum / source.len().max(1) as f64
}

/// Watches an alignment's truncated cost for a stall: no new lowest for a number of
/// iterations in a row.
struct Stall {
    lowest: f64,
    since_lowest: usize,
    patience: usize,
}

impl Stall {
    fn new(patience: usize) -> Self {
        Self {
            lowest: f64::INFINITY,
            since_lowest: 0,
            patience,
        }
    }

    /// Records this iteration's cost; true once `patience` iterations in a row brought no
    /// new lowest.
    fn stalled(&mut self, cost: f64) -> bool {
        if cost < self.lowest {
            self.lowest = cost;
            self.since_lowest = 0;
            return false;
        }
        self.since_lowest += 1;
        self.since_lowest >= self.patience
    }
}

/// Aligns `source` (measured, true camera frame) to the rendered target; `intrinsics`
/// is the camera the target was rendered with (the image's or a coarser one).
pub fn align(
    source: &[DVec3],
    intrinsics: &Intrinsics,
    target: &IcpTarget<'_>,
    params: &IcpParams,
) -> Result<IcpResult, IcpFailure> {
    align_from(source, intrinsics, target, params, DAffine3::IDENTITY)
}

/// [`align`] started from `start` (an `estimated_from_true` found before) instead of
/// the estimated pose; only the change from `start` is limited to the constrained
/// directions.
pub fn align_from(
    source: &[DVec3],
    intrinsics: &Intrinsics,
    target: &IcpTarget<'_>,
    params: &IcpParams,
    start: DAffine3,
) -> Result<IcpResult, IcpFailure> {
    let mut estimated_from_true = start;
    let mut iterations = 0;
    let mut last = (0usize, 0.0f64);
    let (pivot, lever_arm_m) = pivot_and_lever_arm(source);
    let mut constraints = None;
    let mut stall = Stall::new(params.stall_iterations);
    for iteration in 0..params.max_iterations {
        // Coarse to fine: far pairs help the first steps, then only near ones count.
        let max_distance = (params.max_correspondence_m * 0.9_f64.powi(iteration as i32))
            .max(params.min_correspondence_m);
        iterations = iteration + 1;
        let transform = estimated_from_true;
        let pair = |p: &DVec3| -> Option<(nalgebra::Vector6<f64>, f64, f64)> {
            let q = transform.transform_point3(*p);
            let (normal, residual) = partner(q, intrinsics, target, max_distance)?;
            let weight = if residual.abs() <= params.huber_m {
                1.0
            } else {
                params.huber_m / residual.abs()
            };
            let moment = (q - pivot).cross(normal) / lever_arm_m;
            Some((
                nalgebra::Vector6::new(moment.x, moment.y, moment.z, normal.x, normal.y, normal.z),
                residual,
                weight,
            ))
        };
        let zero = || -> Sums {
            (
                nalgebra::Matrix6::zeros(),
                nalgebra::Vector6::zeros(),
                0,
                0.0,
                0.0,
            )
        };
        // Fixed chunks summed in order: the same floating-point sums, and so the same
        // result, whatever the number of threads.
        let partial: Vec<Sums> = source
            .par_chunks(512)
            .map(|chunk| {
                chunk.iter().fold(zero(), |mut sums, p| {
                    if let Some((jacobian, residual, weight)) = pair(p) {
                        sums.0 += weight * jacobian * jacobian.transpose();
                        sums.1 -= weight * residual * jacobian;
                        sums.2 += 1;
                        sums.3 += residual * residual;
                        sums.4 += weight;
                    }
                    sums
                })
            })
            .collect();
        let (normal_matrix, rhs, count, squared, weight_sum) =
            partial.into_iter().fold(zero(), |a, b| {
                (a.0 + b.0, a.1 + b.1, a.2 + b.2, a.3 + b.3, a.4 + b.4)
            });
        last = (count, squared);
        let too_few = IcpFailure::TooFewPoints {
            found: count,
            needed: params.min_correspondences,
        };
        if count < params.min_correspondences {
            return Err(too_few);
        }
        let Some(found) =
            Constraints::new(&normal_matrix, weight_sum, params.min_direction_strength)
        else {
            return Err(too_few);
        };
        let step = found.step(&rhs);
        let unpaired = source.len().saturating_sub(count) as f64;
        if max_distance <= params.min_correspondence_m
            && stall.stalled(squared + unpaired * max_distance * max_distance)
        {
            // Cycling among states a fraction of a pixel apart: stop here, at the state
            // these sums describe. (Ending at the lowest-cost state instead moved frames
            // started at the RealSense recording's recorded poses by 0.4-0.8 px median:
            // the least of many noisy costs beats the trajectory's by chance.)
            estimated_from_true = transform;
            constraints = Some(found);
            break;
        }
        constraints = Some(found);
        estimated_from_true = motion(&step, pivot, lever_arm_m) * estimated_from_true;
        if step.norm() < params.convergence {
            break;
        }
    }
    let Some(constraints) = constraints else {
        return Err(IcpFailure::TooFewPoints {
            found: 0,
            needed: params.min_correspondences,
        });
    };
    if constraints.constrained_count() == 0 {
        return Err(IcpFailure::Degenerate {
            strongest: constraints.strongest(),
            minimum: params.min_direction_strength,
        });
    }
    // The steps moved only along the directions each iteration found constrained; the
    // last iteration's judgement has the final say over the whole correction.
    let change = estimated_from_true * start.inverse();
    let kept = constraints.project(&update_of(&change, pivot, lever_arm_m));
    estimated_from_true = motion(&kept, pivot, lever_arm_m) * start;
    let (count, squared) = last;
    let fitness = count as f64 / source.len().max(1) as f64;
    let inlier_rmse_m = (squared / count.max(1) as f64).sqrt();
    let translation_m = estimated_from_true.translation.length();
    let rotation_deg = glam::DQuat::from_mat3(&estimated_from_true.matrix3)
        .angle_between(glam::DQuat::IDENTITY)
        .to_degrees();
    if translation_m > params.max_correction_m || rotation_deg > params.max_correction_deg {
        return Err(IcpFailure::ImplausibleCorrection {
            translation_m,
            rotation_deg,
        });
    }
    if fitness < params.min_fitness {
        return Err(IcpFailure::LowFitness {
            fitness,
            minimum: params.min_fitness,
        });
    }
    if inlier_rmse_m > params.max_rmse_m {
        return Err(IcpFailure::HighRmse {
            rmse_m: inlier_rmse_m,
            maximum_m: params.max_rmse_m,
        });
    }
    Ok(IcpResult {
        kept_trajectory_pose: false,
        conditioning: constraints.conditioning(),
        corrected_directions: constraints.constrained_count(),
        directions: constraints.statuses(),
        estimated_from_true,
        fitness,
        inlier_rmse_m,
        iterations,
        correspondences: count,
        source_points: source.len(),
        warm_started: false,
        neighbourhood: NeighbourhoodVerdict::Unchecked,
    })
}

#[cfg(test)]
mod tests {
    #[test]
    fn rounding_matches_the_standard_library() {
        for x in [
            0.0,
            0.49,
            0.5,
            0.51,
            1.5,
            2.5,
            -0.3,
            -0.5,
            -0.7,
            -1.5,
            639.5,
            1e15 + 0.5,
            -2.0,
            0.499_999_999_999_999_94,
        ] {
            // The same whole number (−0 and 0 alike: they index the same pixel).
            assert_eq!(super::round(x) as i64, f64::round(x) as i64, "{x}");
        }
    }
}
