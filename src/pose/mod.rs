//! 6-DoF pose from semantic keypoints with a deformable shape model (the paper's "Pose
//! optimization"): the shape model, the weak perspective fit (intrinsics unknown) with
//! its convex initialisation, the full perspective fit (intrinsics known), detections and
//! the geodesic rotation error.

pub mod class_models;
pub mod detections;
pub mod draw;
pub mod full_perspective;
pub mod linalg;
pub mod robust;
pub mod shape_model;
pub mod weak_perspective;

pub use full_perspective::{FullPerspectiveFit, fit_full_perspective};
pub use linalg::rotation_error_rad;
pub use robust::{
    RobustFit, RobustParams, fit_full_perspective_robust, fit_weak_perspective_robust,
};
pub use shape_model::ShapeModel;
pub use weak_perspective::{WeakPerspectiveFit, fit_weak_perspective};
