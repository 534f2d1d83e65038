//! The user's work on a sequence: the 3D keypoints clicked on the reconstruction, per
//! object, in the reconstruction's world frame. Fields kpa does not know are kept as they
//! are when the file is saved again, so files from newer versions survive older ones.

use serde::{Deserialize, Serialize};

/// Keypoint coordinates beyond this are not positions in a recording's world, metres.
pub const MAX_COORDINATE_M: f64 = 1e4;

/// One annotated keypoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AnnotatedKeypoint {
    /// Keypoint name from the class schema.
    pub name: String,
    /// Position in the world frame, metres.
    pub position_m: [f64; 3],
    /// Outward unit surface normal in the world frame; computed from the reconstruction
    /// when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub normal: Option<[f64; 3]>,
    /// Fields of other tools or versions, kept.
    #[serde(flatten)]
    pub extra: serde_json::Map<String, serde_json::Value>,
}

/// One annotated object instance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AnnotatedObject {
    /// Class name (a schema in `assets/classes/` or the user's own).
    pub class: String,
    /// Instance name, unique in the sequence.
    pub instance: String,
    /// Its keypoints (any subset of the class's, in any order).
    #[serde(default)]
    pub keypoints: Vec<AnnotatedKeypoint>,
    /// Fields of other tools or versions, kept.
    #[serde(flatten)]
    pub extra: serde_json::Map<String, serde_json::Value>,
}

/// The annotation file of a sequence.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Annotation {
    /// Annotated objects.
    #[serde(default)]
    pub objects: Vec<AnnotatedObject>,
    /// Whether the sequence is unusable (a bad reconstruction) and must be passed over.
    #[serde(default)]
    pub skip: bool,
    /// Why it is skipped.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub skip_reason: Option<String>,
    /// Active time a person spent annotating, seconds (the GUI records it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub annotation_time_s: Option<f64>,
    /// Fields of other tools or versions, kept.
    #[serde(flatten)]
    pub extra: serde_json::Map<String, serde_json::Value>,
}

impl Annotation {
    /// The box around every annotated keypoint, world frame, metres; `None` when there
    /// are none.
    #[must_use]
    pub fn keypoint_bounds_m(&self) -> Option<(glam::DVec3, glam::DVec3)> {
        let mut points = self.objects.iter().flat_map(|o| {
            o.keypoints
                .iter()
                .map(|k| glam::DVec3::from_array(k.position_m))
        });
        let first = points.next()?;
        Some(points.fold((first, first), |(lo, hi), p| (lo.min(p), hi.max(p))))
    }

    /// Checks what JSON cannot: finite positions, unit-able normals, unique instance names
    /// and keypoint names within an object.
    pub fn validate(&self) -> Result<(), AnnotationProblem> {
        for (i, object) in self.objects.iter().enumerate() {
            if object.instance.trim().is_empty() {
                return Err(AnnotationProblem::EmptyInstance { object: i });
            }
            if self.objects[..i]
                .iter()
                .any(|o| o.instance == object.instance)
            {
                return Err(AnnotationProblem::InstanceTwice {
                    instance: object.instance.clone(),
                });
            }
            for (k, keypoint) in object.keypoints.iter().enumerate() {
                let place = || KeypointPlace {
                    instance: object.instance.clone(),
                    keypoint: keypoint.name.clone(),
                };
                if object.keypoints[..k]
                    .iter()
                    .any(|o| o.name == keypoint.name)
                {
                    return Err(AnnotationProblem::KeypointTwice(place()));
                }
                if keypoint.position_m.iter().any(|v| !v.is_finite()) {
                    return Err(AnnotationProblem::PositionNotFinite(
                        place(),
                        keypoint.position_m,
                    ));
                }
                if keypoint
                    .position_m
                    .iter()
                    .any(|v| v.abs() > MAX_COORDINATE_M)
                {
                    return Err(AnnotationProblem::PositionTooFar(
                        place(),
                        keypoint.position_m,
                    ));
                }
                if let Some(n) = keypoint.normal {
                    let length = n.iter().map(|v| v * v).sum::<f64>().sqrt();
                    if !(length.is_finite() && length > 1e-9) {
                        return Err(AnnotationProblem::NormalWithoutDirection(place(), n));
                    }
                }
            }
        }
        Ok(())
    }
}

/// Which keypoint of which object.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct KeypointPlace {
    /// The object's instance name.
    pub instance: String,
    /// The keypoint's name.
    pub keypoint: String,
}

impl std::fmt::Display for KeypointPlace {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "object {:?}, keypoint {:?}",
            self.instance, self.keypoint
        )
    }
}

/// What JSON cannot say is wrong with an annotation.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AnnotationProblem {
    /// An object has no instance name.
    #[error("object {object} has an empty instance name")]
    EmptyInstance {
        /// The object's index in the file.
        object: usize,
    },
    /// Two objects have one instance name.
    #[error("instance name {instance:?} is used twice")]
    InstanceTwice {
        /// The name.
        instance: String,
    },
    /// An object has two keypoints of one name.
    #[error("{0} is annotated twice")]
    KeypointTwice(KeypointPlace),
    /// A position is NaN or infinite.
    #[error("{0}: position {1:?} is not finite")]
    PositionNotFinite(KeypointPlace, [f64; 3]),
    /// A position is implausibly far for metres.
    #[error(
        "{0}: position {1:?} is farther than {MAX_COORDINATE_M} m from the origin; positions are in metres"
    )]
    PositionTooFar(KeypointPlace, [f64; 3]),
    /// A normal of length zero (or not finite).
    #[error("{0}: normal {1:?} has no direction")]
    NormalWithoutDirection(KeypointPlace, [f64; 3]),
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keypoint_bounds_span_every_object() {
        let keypoint = |p: [f64; 3]| AnnotatedKeypoint {
            name: format!("{p:?}"),
            position_m: p,
            normal: None,
            extra: serde_json::Map::new(),
        };
        let object = |points: &[[f64; 3]]| AnnotatedObject {
            class: "crate".to_owned(),
            instance: format!("{points:?}"),
            keypoints: points.iter().map(|p| keypoint(*p)).collect(),
            extra: serde_json::Map::new(),
        };
        let mut annotation = Annotation::default();
        assert_eq!(annotation.keypoint_bounds_m(), None);
        annotation.objects.push(object(&[[1.0, -2.0, 0.5]]));
        annotation
            .objects
            .push(object(&[[-1.0, 3.0, 0.0], [0.0, 0.0, 2.0]]));
        assert_eq!(
            annotation.keypoint_bounds_m(),
            Some((
                glam::DVec3::new(-1.0, -2.0, 0.0),
                glam::DVec3::new(1.0, 3.0, 2.0)
            ))
        );
    }
}
