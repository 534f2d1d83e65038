//! Why refinement did not apply to an object in a frame: the frame is flagged and keeps
//! (part of) its projection. Each flag has its words for people here, and only here; files
//! store those words.

use crate::refine::icp::IcpFailure;

/// One reason a frame's refinement was flagged.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum RefineFlag {
    /// The frame has no measured depth to refine against.
    #[error("no measured depth: refinement skipped")]
    NoMeasuredDepth,
    /// No part of the object's region is in the image.
    #[error("object not in view: refinement skipped")]
    NotInView,
    /// Object-level ICP gave up; the frame keeps its projection.
    #[error("ICP failed: {0}")]
    IcpFailed(IcpFailure),
    /// Keypoint-level refinement found no measured point for this many keypoints.
    #[error("{0} keypoints found no measured point within the search radius")]
    KeypointsUnmatched(usize),
    /// This many keypoint moves had too few other judged keypoints to be checked.
    #[error("{0} keypoint moves could not be checked against other keypoints")]
    MovesUnchecked(usize),
}

impl serde::Serialize for RefineFlag {
    /// As its words (`frames.jsonl` has always stored them so).
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.collect_str(self)
    }
}
