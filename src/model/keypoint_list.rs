//! The one rule that decides an annotated object's keypoint list, for the window, the
//! export, the review and the shape model alike: its class schema's keypoints in order;
//! for a class without a schema, the names typed in for it (`keypoint_names`), or else
//! the keypoints placed, in the order they were placed. Against that list an annotation
//! can be wrong in three ways, each reported with the names involved: keypoints whose
//! name is not in the list (unknown), names placed twice (duplicated), and names of the
//! list never placed (unplaced).

use crate::model::annotation::AnnotatedObject;
use crate::model::class_schema::ClassSchema;

/// Key in an object's extra fields that lists the keypoint names of a class typed in by
/// the user (built-in classes take them from their schema).
pub const KEYPOINT_NAMES_KEY: &str = "keypoint_names";

/// An object's keypoint list and how its annotation departs from it.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct KeypointList {
    /// The names, in output order.
    pub names: Vec<String>,
    /// Placed keypoints whose name is not in `names`, in annotation order.
    pub unknown: Vec<String>,
    /// Names placed more than once (each listed once).
    pub duplicated: Vec<String>,
    /// Names of the list no keypoint was placed for.
    pub unplaced: Vec<String>,
}

impl KeypointList {
    /// The list of `object`, whose class has `schema` (if any).
    #[must_use]
    pub fn of(object: &AnnotatedObject, schema: Option<&ClassSchema>) -> Self {
        let typed: Option<Vec<String>> = object
            .extra
            .get(KEYPOINT_NAMES_KEY)
            .and_then(|v| serde_json::from_value(v.clone()).ok());
        let placed: Vec<&str> = object.keypoints.iter().map(|k| k.name.as_str()).collect();
        let mut duplicated: Vec<String> = Vec::new();
        for (i, name) in placed.iter().enumerate() {
            if placed[..i].contains(name) && !duplicated.iter().any(|d| d == name) {
                duplicated.push((*name).to_owned());
            }
        }
        let names: Vec<String> = match (schema, typed) {
            (Some(schema), _) => schema.keypoints.clone(),
            (None, Some(typed)) => typed,
            (None, None) => {
                let mut names: Vec<String> = Vec::new();
                for name in &placed {
                    if !names.iter().any(|n| n == name) {
                        names.push((*name).to_owned());
                    }
                }
                names
            }
        };
        let mut unknown: Vec<String> = Vec::new();
        for name in &placed {
            if !names.iter().any(|n| n == name) && !unknown.iter().any(|u| u == name) {
                unknown.push((*name).to_owned());
            }
        }
        let unplaced = names
            .iter()
            .filter(|n| !placed.contains(&n.as_str()))
            .cloned()
            .collect();
        Self {
            names,
            unknown,
            duplicated,
            unplaced,
        }
    }

    /// Whether the annotation can be labelled as it is: no unknown or duplicated names
    /// (unplaced keypoints are labelled "not in the image").
    #[must_use]
    pub fn is_labelable(&self) -> bool {
        self.unknown.is_empty() && self.duplicated.is_empty()
    }

    /// The list the window shows: `names`, then the unknown ones (so that they can be
    /// renamed or deleted).
    #[must_use]
    pub fn shown(&self) -> Vec<String> {
        self.names.iter().chain(&self.unknown).cloned().collect()
    }

    /// What is wrong, in words, naming the object and where its list comes from
    /// (`schema` names the schema file); errors first, then the unplaced warning.
    #[must_use]
    pub fn problems(&self, object: &AnnotatedObject, schema: Option<&str>) -> Vec<(bool, String)> {
        let quoted = |names: &[String]| {
            names
                .iter()
                .map(|n| format!("{n:?}"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        let list = schema.map_or_else(
            || format!("the keypoint names of class {:?}", object.class),
            |file| format!("the schema of class {:?} ({file})", object.class),
        );
        let mut out = Vec::new();
        if !self.unknown.is_empty() {
            out.push((
                true,
                format!(
                    "object {:?}: keypoints {} are not in {list}",
                    object.instance,
                    quoted(&self.unknown)
                ),
            ));
        }
        if !self.duplicated.is_empty() {
            out.push((
                true,
                format!(
                    "object {:?}: keypoints {} are placed more than once",
                    object.instance,
                    quoted(&self.duplicated)
                ),
            ));
        }
        if !self.unplaced.is_empty() {
            out.push((
                false,
                format!(
                    "object {:?}: keypoints {} of {list} are not placed (labelled as not in the image)",
                    object.instance,
                    quoted(&self.unplaced)
                ),
            ));
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::annotation::AnnotatedKeypoint;

    fn object(class: &str, names: &[&str]) -> AnnotatedObject {
        AnnotatedObject {
            class: class.to_owned(),
            instance: format!("{class}-1"),
            keypoints: names
                .iter()
                .map(|n| AnnotatedKeypoint {
                    name: (*n).to_owned(),
                    position_m: [0.0; 3],
                    normal: None,
                    extra: serde_json::Map::new(),
                })
                .collect(),
            extra: serde_json::Map::new(),
        }
    }

    fn schema() -> ClassSchema {
        ClassSchema {
            name: "gas_can".to_owned(),
            description: String::new(),
            keypoints: ["handle", "spout", "base"].map(str::to_owned).to_vec(),
            skeleton: Vec::new(),
            flip_pairs: Vec::new(),
        }
    }

    #[test]
    fn unknown_duplicated_and_unplaced_names_are_found_against_the_schema() {
        let o = object("gas_can", &["handle_back", "spout", "spout_cap", "spout"]);
        let list = KeypointList::of(&o, Some(&schema()));
        assert_eq!(list.names, ["handle", "spout", "base"]);
        assert_eq!(list.unknown, ["handle_back", "spout_cap"]);
        assert_eq!(list.duplicated, ["spout"]);
        assert_eq!(list.unplaced, ["handle", "base"]);
        assert!(!list.is_labelable());
        assert_eq!(
            list.shown(),
            ["handle", "spout", "base", "handle_back", "spout_cap"]
        );
        let problems = list.problems(&o, Some("assets/classes/gas_can.toml"));
        assert_eq!(problems.len(), 3);
        assert_eq!(
            problems[0].1,
            "object \"gas_can-1\": keypoints \"handle_back\", \"spout_cap\" are not in the schema of class \"gas_can\" (assets/classes/gas_can.toml)"
        );
        assert!(problems[0].0 && problems[1].0 && !problems[2].0);
    }

    #[test]
    fn a_class_without_schema_takes_its_typed_names_or_its_placed_ones() {
        let mut o = object("mug", &["rim", "handle"]);
        let list = KeypointList::of(&o, None);
        assert_eq!(list.names, ["rim", "handle"]);
        assert!(list.is_labelable() && list.unplaced.is_empty());
        o.extra.insert(
            KEYPOINT_NAMES_KEY.to_owned(),
            serde_json::json!(["handle", "rim", "base"]),
        );
        let list = KeypointList::of(&o, None);
        assert_eq!(list.names, ["handle", "rim", "base"]);
        assert_eq!(list.unplaced, ["base"]);
        assert!(list.is_labelable());
    }
}
