//! Label writers, one file per format.

pub mod coco;
