//! kpa: semi-automatic keypoint annotation of RGB-D sequences.
//!
//! Crate map, data flowing top to bottom:
//! - [`cli`]: one file per subcommand of the `kpa` binary;
//! - `gui` (feature `gui`, on by default): the annotator window;
//! - [`review`]: comparison with reference labels;
//! - [`project`]: a folder of sequences and where each one stands;
//! - [`export`]: label writers, one file per format;
//! - [`io`]: readers and writers, one file per format, and sequence discovery;
//! - [`geometry`]: normals, and later projection, rendering and visibility;
//! - [`synth`]: synthetic recordings with known ground truth;
//! - [`pipeline`]: one frame in, labels out, for the export, the GUI and the review;
//! - [`pose`]: 6-DoF pose from keypoints with a deformable shape model;
//! - [`refine`]: drift refinement: jump-edge, FPFH, ICP;
//! - [`model`]: plain data: cameras, poses, depth images, reconstructions, problems.
//!
//! Nothing in the library needs a display or a GPU.

pub mod cli;
pub mod colour_image;
pub mod dataset;
pub mod export;
pub mod geometry;
#[cfg(feature = "gui")]
pub mod gui;
pub mod io;
pub mod model;
pub mod pipeline;
pub mod pose;
pub mod project;
pub mod reconstruct;
pub mod refine;
pub mod review;
pub mod synth;
pub mod trajectory_clock;
pub mod transfer;
