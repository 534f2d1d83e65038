//! What kpa decides for one frame: per object, each keypoint's pixel, depth and
//! visibility with its reason, and the object's bounding box.

use serde::{Deserialize, Serialize};

/// Whether a keypoint is visible in a frame, and if not, why.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Visibility {
    /// Seen.
    Visible,
    /// Behind the camera (or on its plane): it has no pixel.
    BehindCamera,
    /// In front of the camera but projects outside the image.
    OutsideImage,
    /// Another part of the reconstruction is in front of it (z-buffer test).
    OccludedByModel,
    /// Its own surface turns away from the camera (the normal test).
    OccludedBySelf,
    /// The measured depth is clearly in front of it: something not in the reconstruction
    /// (a hand, a tool placed later) hides it.
    OccludedByUnmodelled,
}

impl Visibility {
    /// COCO's flag: 2 visible, 1 labelled but not visible (in the image), 0 not labelled.
    #[must_use]
    pub fn coco_flag(self) -> u8 {
        match self {
            Self::Visible => 2,
            Self::OccludedByModel | Self::OccludedBySelf | Self::OccludedByUnmodelled => 1,
            Self::BehindCamera | Self::OutsideImage => 0,
        }
    }

    /// Whether it is in the image (visible or occluded).
    #[must_use]
    pub fn in_image(self) -> bool {
        self.coco_flag() > 0
    }
}

/// One keypoint in one frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct KeypointLabel {
    /// Pixel (u, v), origin at the centre of the top-left pixel; `None` behind the camera.
    pub pixel: Option<[f64; 2]>,
    /// Depth along the camera z axis, metres (negative behind the camera).
    pub depth_m: f64,
    /// Visibility and its reason.
    pub visibility: Visibility,
}

/// An axis-aligned box in pixels, `[x_min, y_min, x_max, y_max]` over pixel edges
/// (a box around pixel centres 0..=W−1 spans −0.5 .. W−0.5).
pub type PixelBox = [f64; 4];

/// One object in one frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObjectLabel {
    /// Instance name from the annotation.
    pub instance: String,
    /// Class name.
    pub class: String,
    /// Keypoint names, in the class schema's order (or the annotation's, for classes
    /// without a schema).
    pub keypoint_names: Vec<String>,
    /// One label per name; `None` for schema keypoints the annotation lacks.
    pub keypoints: Vec<Option<KeypointLabel>>,
    /// The projected object region, clipped to the image; `None` when none of it is in
    /// front of the camera and inside the image.
    pub bbox_px: Option<PixelBox>,
}
