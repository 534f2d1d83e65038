//! Plain data: cameras, poses, depth images, reconstructions and the problems found while
//! loading them. Nothing here touches the file system.

pub mod annotation;
pub mod camera;
pub mod class_schema;
pub mod depth_image;
pub mod keypoint_list;
pub mod labels;
pub mod object_frame;
pub mod pose;
pub mod problem;
pub mod reconstruction;

pub use camera::Intrinsics;
pub use depth_image::{DepthImage, RgbImage};
pub use pose::{PoseError, pose_from_matrix_rows, pose_from_tum};
pub use problem::{Location, Problem, Severity};
pub use reconstruction::{Reconstruction, ReconstructionKind};
