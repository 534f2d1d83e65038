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
//! `JᵀWJ ξ = −JᵀW r` with `J = [p × n, n]` and Huber weights `W`, only along the
//! directions the geometry constrains (see [`constrained_step`]): sliding along a plane or
//! turning about a cylinder's axis keeps the trajectory's value instead of noise.
//!
//! The result `T` maps the true camera frame to the estimated one, so
//! `world_from_camera_corrected = world_from_camera_estimated · T`.

use glam::{DAffine3, DMat3, DVec3, Vec3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::geometry::render::{NO_FACE, PixelWindow, RenderedView};
use crate::model::{DepthImage, Intrinsics};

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
    /// Stop when a step moves less than this, metres (and radians).
    pub convergence: f64,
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
    /// A least-constrained direction weaker than this (see [`IcpResult::conditioning`]):
    /// failure, since that part of the drift cannot be measured.
    pub min_conditioning: f64,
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
            min_correspondences: 150,
            min_fitness: 0.25,
            max_correction_m: 0.1,
            max_correction_deg: 10.0,
            max_rmse_m: 0.012,
            min_conditioning: 1e-6,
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
    /// How well the geometry constrains the least constrained direction (see
    /// [`IcpFailure::Degenerate`]).
    pub conditioning: f64,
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
    /// The geometry leaves a direction free (only parallel planes in view, say): the
    /// drift along it cannot be measured, and correcting the rest alone can move the
    /// keypoints farther from the truth than leaving the frame as it was.
    #[error("degenerate geometry: conditioning {conditioning:.1e} below {minimum:.0e}")]
    Degenerate {
        /// Reached.
        conditioning: f64,
        /// Required.
        minimum: f64,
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

/// The spread of the source points about their centroid, metres: converts rotations to
/// displacements so that the six directions of a step are comparable.
fn lever_arm(source: &[DVec3]) -> f64 {
    if source.is_empty() {
        return 1.0;
    }
    let centroid = source.iter().copied().sum::<DVec3>() / source.len() as f64;
    let spread = source
        .iter()
        .map(|p| p.distance_squared(centroid))
        .sum::<f64>()
        / source.len() as f64;
    spread.sqrt().max(0.01)
}

/// The normal matrix in units where a rotation counts as the displacement it causes at
/// the lever arm (so that its six directions are comparable), with its eigen-decomposition
/// and the scaling that gets back.
fn scaled_eigen(
    normal_matrix: &nalgebra::Matrix6<f64>,
    lever_arm_m: f64,
) -> (
    nalgebra::SymmetricEigen<f64, nalgebra::U6>,
    nalgebra::Matrix6<f64>,
) {
    let r = 1.0 / lever_arm_m;
    let scaling = nalgebra::Matrix6::from_diagonal(&nalgebra::Vector6::new(r, r, r, 1.0, 1.0, 1.0));
    (
        nalgebra::SymmetricEigen::new(scaling * normal_matrix * scaling),
        scaling,
    )
}

/// Smallest over largest eigenvalue of the scaled normal matrix: 1 when every direction
/// is constrained alike, near 0 when the geometry leaves one free.
fn conditioning(normal_matrix: &nalgebra::Matrix6<f64>, lever_arm_m: f64) -> f64 {
    let (eigen, _) = scaled_eigen(normal_matrix, lever_arm_m);
    let largest = eigen.eigenvalues.max();
    if largest > 0.0 {
        eigen.eigenvalues.min().max(0.0) / largest
    } else {
        0.0
    }
}

/// Solves the normal equations only along the directions the geometry constrains: in
/// the scaled units of [`scaled_eigen`], the eigen-directions with eigenvalues under
/// [`DEGENERACY_RATIO`] of the largest are left at zero (numerically free directions),
/// the rest solved exactly.
fn constrained_step(
    normal_matrix: &nalgebra::Matrix6<f64>,
    rhs: &nalgebra::Vector6<f64>,
    lever_arm_m: f64,
) -> Option<nalgebra::Vector6<f64>> {
    let (eigen, scaling) = scaled_eigen(normal_matrix, lever_arm_m);
    let scaled_rhs = scaling * rhs;
    let largest = eigen.eigenvalues.max();
    if largest.is_nan() || largest <= 0.0 {
        return None;
    }
    let mut step = nalgebra::Vector6::zeros();
    for i in 0..6 {
        let value = eigen.eigenvalues[i];
        if value > DEGENERACY_RATIO * largest {
            let direction = eigen.eigenvectors.column(i);
            step += direction * (direction.dot(&scaled_rhs) / value);
        }
    }
    Some(scaling * step)
}

/// Normal matrix, right-hand side, correspondences and squared residuals of one pass.
type Sums = (nalgebra::Matrix6<f64>, nalgebra::Vector6<f64>, usize, f64);

/// Directions constrained less than this fraction of the best one are not moved.
pub const DEGENERACY_RATIO: f64 = 1e-9;

fn exp_se3(xi: [f64; 6]) -> DAffine3 {
    let omega = DVec3::new(xi[0], xi[1], xi[2]);
    let rotation = DMat3::from_quat(glam::DQuat::from_scaled_axis(omega));
    DAffine3::from_mat3_translation(rotation, DVec3::new(xi[3], xi[4], xi[5]))
}

/// Aligns `source` (measured, true camera frame) to the rendered target; `intrinsics`
/// is the camera the target was rendered with (the image's or a coarser one).
pub fn align(
    source: &[DVec3],
    intrinsics: &Intrinsics,
    target: &IcpTarget<'_>,
    params: &IcpParams,
) -> Result<IcpResult, IcpFailure> {
    let view = target.view;
    let window = view.window;
    let mut estimated_from_true = DAffine3::IDENTITY;
    let mut iterations = 0;
    let mut last = (0usize, 0.0f64);
    let lever_arm_m = lever_arm(source);
    let mut last_conditioning = 0.0;
    for iteration in 0..params.max_iterations {
        // Coarse to fine: far pairs help the first steps, then only near ones count.
        let max_distance = (params.max_correspondence_m * 0.9_f64.powi(iteration as i32))
            .max(params.min_correspondence_m);
        iterations = iteration + 1;
        let transform = estimated_from_true;
        let pair = |p: &DVec3| -> Option<(nalgebra::Vector6<f64>, f64, f64)> {
            let q = transform.transform_point3(*p);
            let pixel = intrinsics.project(q)?;
            let (u, v) = (pixel.x.round(), pixel.y.round());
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
            if (q - on_model).length() > max_distance || !(target.in_region)(on_model) {
                return None;
            }
            let normal = (target.face_normals_in_camera)(face).as_dvec3();
            let residual = (q - on_model).dot(normal);
            let weight = if residual.abs() <= params.huber_m {
                1.0
            } else {
                params.huber_m / residual.abs()
            };
            let moment = q.cross(normal);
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
                    }
                    sums
                })
            })
            .collect();
        let (normal_matrix, rhs, count, squared) = partial
            .into_iter()
            .fold(zero(), |a, b| (a.0 + b.0, a.1 + b.1, a.2 + b.2, a.3 + b.3));
        last = (count, squared);
        if count < params.min_correspondences {
            return Err(IcpFailure::TooFewPoints {
                found: count,
                needed: params.min_correspondences,
            });
        }
        last_conditioning = conditioning(&normal_matrix, lever_arm_m);
        let Some(step) = constrained_step(&normal_matrix, &rhs, lever_arm_m) else {
            return Err(IcpFailure::TooFewPoints {
                found: count,
                needed: params.min_correspondences,
            });
        };
        let xi = [step[0], step[1], step[2], step[3], step[4], step[5]];
        estimated_from_true = exp_se3(xi) * estimated_from_true;
        let size = xi.iter().map(|x| x * x).sum::<f64>().sqrt();
        if size < params.convergence {
            break;
        }
    }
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
    if last_conditioning < params.min_conditioning {
        return Err(IcpFailure::Degenerate {
            conditioning: last_conditioning,
            minimum: params.min_conditioning,
        });
    }
    if inlier_rmse_m > params.max_rmse_m {
        return Err(IcpFailure::HighRmse {
            rmse_m: inlier_rmse_m,
            maximum_m: params.max_rmse_m,
        });
    }
    Ok(IcpResult {
        conditioning: last_conditioning,
        estimated_from_true,
        fitness,
        inlier_rmse_m,
        iterations,
        correspondences: count,
        source_points: source.len(),
    })
}
