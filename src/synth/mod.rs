//! Synthetic recordings with known ground truth, written in the layouts users have.

pub mod box_scene;
pub mod recording;

pub use box_scene::BoxScene;
pub use recording::{SyntheticFrame, SyntheticRecording};
