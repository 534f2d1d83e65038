//! 6-DoF pose from semantic keypoints with a deformable shape model (the paper's "Pose
//! optimization"): the shape model, the weak perspective fit (intrinsics unknown) with
//! its convex initialisation, the full perspective fit (intrinsics known), detections and
//! the geodesic rotation error.

pub mod detections;
pub mod full_perspective;
pub mod linalg;
pub mod shape_model;
pub mod weak_perspective;

pub use full_perspective::{FullPerspectiveFit, fit_full_perspective};
pub use linalg::rotation_error_rad;
pub use shape_model::ShapeModel;
pub use weak_perspective::{WeakPerspectiveFit, fit_weak_perspective};
