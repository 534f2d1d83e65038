//! Geometry on reconstructions: normals, z-buffer rendering, and (built on them)
//! projection and visibility.

pub mod keypoint_normals;
pub mod normals;
pub mod render;
pub mod snapping;
pub mod surface_normal;
pub mod visibility;
