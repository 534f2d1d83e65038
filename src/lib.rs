//! kpa: semi-automatic keypoint annotation of RGB-D sequences.
//!
//! One click per semantic keypoint on a 3D reconstruction becomes 2D keypoint labels,
//! with visibility, in every frame of a recording. The crate map, layers from top to
//! bottom (a module imports only those below it; `ARCHITECTURE.md` has the data path of
//! `kpa --export` and where to change what):
//! - [`cli`]: one file per subcommand of the `kpa` binary;
//! - `gui` (feature `gui`, on by default): the annotator window, a thin shell over the
//!   pipeline;
//! - [`project`]: a folder of sequences and where each one stands;
//! - [`review`]: comparison with reference labels, and refinement against synthetic truth;
//! - [`dataset`]: many exports merged into one dataset, split by sequence;
//! - [`export`]: the labelling run over whole sequences and one writer per label format;
//! - [`transfer`]: an annotated object carried into another recording of it;
//! - [`reconstruct`]: TSDF fusion, marching cubes and tracking, for recordings without a
//!   reconstruction;
//! - [`pose`]: 6-DoF pose from detected keypoints with a deformable shape model;
//! - [`pipeline`]: one frame in, labels out, for the export, the window and the review;
//! - [`refine`]: drift refinement: jump-edge, FPFH, ICP;

//! - [`synth`]: synthetic recordings with ground truth independent of the renderer;
//! - [`geometry`]: normals, the CPU renderer, visibility, snapping;
//! - [`io`]: readers and writers, one file per format, and sequence discovery;
//! - [`model`]: plain data: cameras, poses, depth images, reconstructions, problems.
//!
//! Nothing in the library needs a display or a GPU.

pub mod cli;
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
pub mod transfer;
