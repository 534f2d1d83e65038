//! The deformable 3D keypoint shape model S(c) = B0 + Σ cᵢ·Bᵢ of a class: JSON, and the
//! `.dat` layout of the method's pose optimiser (FORMATS.md: first line `N k`, then 3 rows
//! × N numbers of the mean shape B0 in metres, then 3·k rows of the basis, mode after
//! mode). An export writes one model per instance with no modes (k = 0) in the object
//! frame of [`crate::model::object_frame`]; `kpa shape-model` builds one from several
//! instances: rigidly aligned (generalised Procrustes, no scaling, so that size is part of
//! the shape), then PCA, each mode scaled by the standard deviation it explains so that
//! the coefficients of the instances have unit variance.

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
            world_from_object: Some(crate::model::pose::pose_to_rows(&frame)),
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

/// A shape model file is unusable.
#[derive(Debug, thiserror::Error)]
pub enum ShapeModelError {
    /// Unreadable or unwritable.
    #[error(transparent)]
    File(#[from] FileError),
    /// Malformed.
    #[error("{}: {message}", path.display())]
    Invalid {
        /// The file.
        path: std::path::PathBuf,
        /// What is wrong.
        message: String,
    },
}

/// Why instances make no shape model.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum InstancesProblem {
    /// There is no instance of the class.
    #[error("no instance of class {class:?}")]
    NoInstance {
        /// The class.
        class: String,
    },
    /// An instance has another number of keypoints than the class.
    #[error("instance {instance:?} does not have the {keypoints} keypoints of class {class:?}")]
    WrongKeypointCount {
        /// The class.
        class: String,
        /// The instance.
        instance: String,
        /// The class's keypoint count.
        keypoints: usize,
    },
    /// The principal components could not be computed (non-finite positions).
    #[error("PCA failed")]
    PcaFailed,
}

impl ShapeModel {
    /// The shape for coefficients `c` (missing ones are 0), one point per keypoint.
    #[must_use]
    pub fn shape(&self, c: &[f64]) -> Vec<nalgebra::Vector3<f64>> {
        (0..self.mean_shape_m.len())
            .map(|j| {
                let mut p = nalgebra::Vector3::from(self.mean_shape_m[j]);
                for (mode, ci) in self.modes.iter().zip(c) {
                    p += *ci * nalgebra::Vector3::from(mode[j]);
                }
                p
            })
            .collect()
    }

    /// Builds a model of `modes` modes from instances of one class (each the same
    /// keypoints in the same order, any world frame), and the fraction of the variance
    /// each mode explains. With one instance there are no modes.
    pub fn from_instances(
        class: &str,
        keypoint_names: &[String],
        instances: &[(String, Vec<DVec3>)],
        modes: usize,
    ) -> Result<Self, InstancesProblem> {
        let n = keypoint_names.len();
        if instances.is_empty() {
            return Err(InstancesProblem::NoInstance {
                class: class.to_owned(),
            });
        }
        if let Some((name, _)) = instances.iter().find(|(_, p)| p.len() != n) {
            return Err(InstancesProblem::WrongKeypointCount {
                class: class.to_owned(),
                instance: name.clone(),
                keypoints: n,
            });
        }
        let to_na = |p: &DVec3| nalgebra::Vector3::new(p.x, p.y, p.z);
        // The first instance's object frame is the model's frame.
        let frame = world_from_object(&instances[0].1).inverse();
        let mut aligned: Vec<Vec<nalgebra::Vector3<f64>>> = instances
            .iter()
            .map(|(_, points)| {
                points
                    .iter()
                    .map(|p| to_na(&frame.transform_point3(*p)))
                    .collect()
            })
            .collect();
        let weights = vec![1.0; n];
        let mut mean = aligned[0].clone();
        for _ in 0..100 {
            for shape in &mut aligned {
                let (r, t) = crate::pose::linalg::weighted_procrustes(shape, &mean, &weights);
                for p in shape.iter_mut() {
                    *p = r * *p + t;
                }
            }
            let new_mean: Vec<nalgebra::Vector3<f64>> = (0..n)
                .map(|j| {
                    aligned.iter().map(|s| s[j]).sum::<nalgebra::Vector3<f64>>()
                        / aligned.len() as f64
                })
                .collect();
            // Keep the mean in the first instance's frame (its rigid motion is arbitrary).
            let (r, t) = crate::pose::linalg::weighted_procrustes(&new_mean, &aligned[0], &weights);
            let new_mean: Vec<_> = new_mean.iter().map(|p| r * p + t).collect();
            let change: f64 = new_mean
                .iter()
                .zip(&mean)
                .map(|(a, b)| (a - b).norm_squared())
                .sum();
            mean = new_mean;
            if change < 1e-24 {
                break;
            }
        }
        let modes = modes.min(instances.len().saturating_sub(1)).min(3 * n);
        let (mut bases, mut explained) = (Vec::new(), Vec::new());
        if modes > 0 {
            let mut deviations = nalgebra::DMatrix::<f64>::zeros(3 * n, aligned.len());
            for (k, shape) in aligned.iter().enumerate() {
                for j in 0..n {
                    let d = shape[j] - mean[j];
                    for axis in 0..3 {
                        deviations[(3 * j + axis, k)] = d[axis];
                    }
                }
            }
            let svd = deviations.svd(true, false);
            let u = svd.u.ok_or(InstancesProblem::PcaFailed)?;
            let total: f64 = svd
                .singular_values
                .iter()
                .map(|v| v * v)
                .sum::<f64>()
                .max(f64::MIN_POSITIVE);
            let mut order: Vec<usize> = (0..svd.singular_values.len()).collect();
            order.sort_by(|&a, &b| svd.singular_values[b].total_cmp(&svd.singular_values[a]));
            for &i in order.iter().take(modes) {
                let sigma = svd.singular_values[i];
                let deviation = sigma / (aligned.len() as f64).sqrt();
                bases.push(
                    (0..n)
                        .map(|j| std::array::from_fn(|axis| u[(3 * j + axis, i)] * deviation))
                        .collect(),
                );
                explained.push(sigma * sigma / total);
            }
        }
        Ok(Self {
            class: class.to_owned(),
            keypoint_names: keypoint_names.to_vec(),
            mean_shape_m: mean.iter().map(|p| [p.x, p.y, p.z]).collect(),
            modes: bases,
            explained_variance: explained,
            instances: instances.iter().map(|(name, _)| name.clone()).collect(),
            world_from_object: None,
        })
    }

    /// What makes the model unusable for a fit, if anything: coordinates that are not
    /// finite or beyond a kilometre, or a mean shape with all points at one place.
    #[must_use]
    pub fn problem(&self) -> Option<String> {
        let mut all = self.mean_shape_m.iter().chain(self.modes.iter().flatten());
        if let Some(p) = all.find(|p| p.iter().any(|v| !v.is_finite() || v.abs() > 1e3)) {
            return Some(format!("point {p:?} is not a position in metres"));
        }
        let first = self.mean_shape_m.first()?;
        if self
            .mean_shape_m
            .iter()
            .all(|p| p.iter().zip(first).all(|(a, b)| (a - b).abs() < 1e-9))
        {
            return Some("every keypoint of the mean shape is at one point".to_owned());
        }
        None
    }

    /// Reads a model: JSON (`.json`) or the optimiser's `.dat` (keypoint names then
    /// `kp0`, `kp1`, …, class from the file stem).
    pub fn read(path: &Path) -> Result<Self, ShapeModelError> {
        let text = crate::io::read_text(path)?;
        let invalid = |message: String| ShapeModelError::Invalid {
            path: path.to_owned(),
            message,
        };
        if path
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("json"))
        {
            let model: Self = serde_json::from_str(&text)
                .map_err(|e| invalid(format!("line {}: {e}", e.line())))?;
            let n = model.mean_shape_m.len();
            if model.keypoint_names.len() != n || model.modes.iter().any(|m| m.len() != n) {
                return Err(invalid(format!(
                    "{n} mean points, {} names and modes of other lengths",
                    model.keypoint_names.len()
                )));
            }
            return Ok(model);
        }
        let mut numbers = text.split_ascii_whitespace().map(str::parse::<f64>);
        let mut next = |what: &str| -> Result<f64, ShapeModelError> {
            numbers
                .next()
                .ok_or_else(|| invalid(format!("file ends before {what}")))?
                .map_err(|e| invalid(format!("{what}: {e}")))
        };
        let n = next("N")?;
        let k = next("k")?;
        if !(n >= 1.0 && n.fract() == 0.0 && k >= 0.0 && k.fract() == 0.0 && n < 1e5 && k < 1e4) {
            return Err(invalid(format!(
                "first line must be `N k` (whole numbers), found {n} {k}"
            )));
        }
        let (n, k) = (n as usize, k as usize);
        let mut block = |what: &str| -> Result<Vec<[f64; 3]>, ShapeModelError> {
            let mut rows = [vec![0.0; n], vec![0.0; n], vec![0.0; n]];
            for (axis, row) in rows.iter_mut().enumerate() {
                for (j, value) in row.iter_mut().enumerate() {
                    *value = next(&format!("{what}, row {}, keypoint {j}", axis + 1))?;
                }
            }
            Ok((0..n)
                .map(|j| [rows[0][j], rows[1][j], rows[2][j]])
                .collect())
        };
        let mean = block("the mean shape")?;
        let modes = (0..k)
            .map(|m| block(&format!("mode {}", m + 1)))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self {
            class: path
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default(),
            keypoint_names: (0..n).map(|j| format!("kp{j}")).collect(),
            mean_shape_m: mean,
            modes,
            explained_variance: Vec::new(),
            instances: Vec::new(),
            world_from_object: None,
        })
    }

    /// Writes `<stem>.json` and `<stem>.dat`.
    pub fn write(&self, folder: &Path, stem: &str) -> Result<(), FileError> {
        let json = serde_json::to_string_pretty(self).unwrap_or_default() + "\n";
        crate::io::write_atomically(&folder.join(format!("{stem}.json")), json.as_bytes())?;
        crate::io::write_atomically(
            &folder.join(format!("{stem}.dat")),
            self.to_dat().as_bytes(),
        )
    }
}

/// Writes `<instance>.json` and `<instance>.dat` into `folder`.
pub fn write_instance_model(folder: &Path, object: &PreparedObject) -> Result<(), FileError> {
    ShapeModel::of_instance(object).write(folder, &instance_file_stem(&object.instance))
}

/// The file name (without extension) an instance's model gets: its name with every
/// character but letters, digits, `-` and `_` replaced by `_`.
#[must_use]
pub fn instance_file_stem(instance: &str) -> String {
    instance
        .chars()
        .map(|c| {
            if c.is_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect()
}
