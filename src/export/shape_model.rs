//! The 3D keypoint shape model of an annotated object, for the pose estimator: JSON, and
//! the `.dat` layout of the method's pose optimiser (FORMATS.md: first line `N k`, then
//! 3 rows × N numbers of the mean shape B0 in metres, then 3·k rows of the basis). An
//! export writes one model per instance, with no modes (k = 0), in the object frame of
//! [`crate::model::object_frame`].

use std::fmt::Write as _;
use std::path::Path;

use glam::DVec3;
use serde::{Deserialize, Serialize};

use crate::geometry::visibility::PreparedObject;
use crate::io::FileError;
use crate::model::object_frame::world_from_object;

/// A shape model: mean shape and deformation modes, object frame, metres.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ShapeModel {
    /// Class name.
    pub class: String,
    /// The keypoints, in order.
    pub keypoint_names: Vec<String>,
    /// Mean shape B0, one `[x, y, z]` per keypoint.
    pub mean_shape_m: Vec<[f64; 3]>,
    /// Modes B1..Bk, each one `[x, y, z]` per keypoint.
    pub modes: Vec<Vec<[f64; 3]>>,
    /// Variance each mode explains (same order).
    #[serde(default)]
    pub explained_variance: Vec<f64>,
    /// Instances it was built from.
    #[serde(default)]
    pub instances: Vec<String>,
    /// For a single-instance model, where the object frame lies in the sequence's world
    /// (row-major 4×4).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub world_from_object: Option<[[f64; 4]; 4]>,
}

impl ShapeModel {
    /// The model of one prepared object (its annotated keypoints only).
    #[must_use]
    pub fn of_instance(object: &PreparedObject) -> Self {
        let present: Vec<(String, DVec3)> = object
            .keypoint_names
            .iter()
            .zip(&object.keypoints)
            .filter_map(|(n, k)| Some((n.clone(), k.as_ref()?.position_m)))
            .collect();
        let points: Vec<DVec3> = present.iter().map(|p| p.1).collect();
        let frame = world_from_object(&points);
        let object_from_world = frame.inverse();
        let m = glam::DMat4::from(frame);
        Self {
            class: object.class.clone(),
            keypoint_names: present.iter().map(|p| p.0.clone()).collect(),
            mean_shape_m: points
                .iter()
                .map(|p| object_from_world.transform_point3(*p).to_array())
                .collect(),
            modes: Vec::new(),
            explained_variance: Vec::new(),
            instances: vec![object.instance.clone()],
            world_from_object: Some(std::array::from_fn(|r| m.row(r).to_array())),
        }
    }

    /// The `.dat` text.
    #[must_use]
    pub fn to_dat(&self) -> String {
        let n = self.mean_shape_m.len();
        let mut text = format!("{n} {}\n", self.modes.len());
        let mut rows = |shape: &[[f64; 3]]| {
            for axis in 0..3 {
                let row: Vec<String> = shape.iter().map(|p| format!("{:.9}", p[axis])).collect();
                let _ = writeln!(text, "{}", row.join(" "));
            }
        };
        rows(&self.mean_shape_m);
        for mode in &self.modes {
            rows(mode);
        }
        text
    }
}

/// Writes `<instance>.json` and `<instance>.dat` into `folder`.
pub fn write_instance_model(folder: &Path, object: &PreparedObject) -> Result<(), FileError> {
    let model = ShapeModel::of_instance(object);
    let name: String = object
        .instance
        .chars()
        .map(|c| {
            if c.is_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect();
    let json = serde_json::to_string_pretty(&model).unwrap_or_default() + "\n";
    crate::io::write_atomically(&folder.join(format!("{name}.json")), json.as_bytes())?;
    crate::io::write_atomically(
        &folder.join(format!("{name}.dat")),
        model.to_dat().as_bytes(),
    )
}
