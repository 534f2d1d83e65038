//! Geometry on reconstructions: normals now; projection, rendering and visibility build on it.

pub mod normals;
