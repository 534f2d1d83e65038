//! Class schemas: the built-in ones (the files of `assets/classes/`, compiled in so the
//! binary works anywhere) and the user's own TOML files, which override built-ins of the
//! same name.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::model::class_schema::ClassSchema;

const BUILT_IN: [(&str, &str); 8] = [
    (
        "barrel.toml",
        include_str!("../../assets/classes/barrel.toml"),
    ),
    (
        "barrier.toml",
        include_str!("../../assets/classes/barrier.toml"),
    ),
    (
        "crate.toml",
        include_str!("../../assets/classes/crate.toml"),
    ),
    (
        "gas_can.toml",
        include_str!("../../assets/classes/gas_can.toml"),
    ),
    (
        "czech_hedgehog.toml",
        include_str!("../../assets/classes/czech_hedgehog.toml"),
    ),
    (
        "robot.toml",
        include_str!("../../assets/classes/robot.toml"),
    ),
    ("car.toml", include_str!("../../assets/classes/car.toml")),
    (
        "keyboard.toml",
        include_str!("../../assets/classes/keyboard.toml"),
    ),
];

/// A schema file is unusable.
#[derive(Debug, thiserror::Error)]
pub enum ClassSchemaError {
    /// Unreadable.
    #[error(transparent)]
    File(#[from] crate::io::FileError),
    /// Not a schema.
    #[error("{}: {message}", path.display())]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong (with the line for syntax errors).
        message: String,
    },
}

/// Parses one schema file's text.
pub fn parse_class_schema(path: &Path, text: &str) -> Result<ClassSchema, ClassSchemaError> {
    let invalid = |message: String| ClassSchemaError::Invalid {
        path: path.to_owned(),
        message,
    };
    let schema: ClassSchema = toml::from_str(text).map_err(|e| {
        let line = e.span().map_or(1, |span| {
            text[..span.start.min(text.len())].matches('\n').count() + 1
        });
        invalid(format!("line {line}: {}", e.message()))
    })?;
    schema.validate().map_err(invalid)?;
    Ok(schema)
}

/// The classes kpa knows, by name.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ClassLibrary {
    classes: BTreeMap<String, ClassSchema>,
    /// Where each class's schema came from.
    sources: BTreeMap<String, PathBuf>,
}

impl ClassLibrary {
    /// The classes shipped with kpa.
    #[must_use]
    pub fn built_in() -> Self {
        let mut library = Self::default();
        for (name, text) in BUILT_IN {
            // The built-in files are checked by the tests; a broken one is a build defect.
            if let Ok(schema) = parse_class_schema(Path::new(name), text) {
                library
                    .sources
                    .insert(schema.name.clone(), Path::new("assets/classes").join(name));
                library.classes.insert(schema.name.clone(), schema);
            }
        }
        library
    }

    /// Adds every `*.toml` schema in `folder`, replacing classes of the same name.
    pub fn add_folder(&mut self, folder: &Path) -> Result<(), ClassSchemaError> {
        let entries = std::fs::read_dir(folder).map_err(|source| crate::io::FileError {
            path: folder.to_owned(),
            source,
        })?;
        let mut paths: Vec<PathBuf> = entries
            .filter_map(Result::ok)
            .map(|e| e.path())
            .filter(|p| p.extension().is_some_and(|e| e == "toml"))
            .collect();
        paths.sort();
        for path in paths {
            let text = crate::io::read_text(&path)?;
            let schema = parse_class_schema(&path, &text)?;
            self.sources.insert(schema.name.clone(), path.clone());
            self.classes.insert(schema.name.clone(), schema);
        }
        Ok(())
    }

    /// The schema of a class.
    #[must_use]
    pub fn get(&self, name: &str) -> Option<&ClassSchema> {
        self.classes.get(name)
    }

    /// The file a class's schema came from (`assets/classes/…` for built-in ones).
    #[must_use]
    pub fn source_of(&self, name: &str) -> Option<&Path> {
        self.sources.get(name).map(PathBuf::as_path)
    }

    /// The problems of an annotation's objects against their keypoint lists, as
    /// (is an error, words) pairs.
    #[must_use]
    pub fn keypoint_problems(
        &self,
        annotation: &crate::model::annotation::Annotation,
    ) -> Vec<(bool, String)> {
        annotation
            .objects
            .iter()
            .flat_map(|o| {
                let source = self.source_of(&o.class).map(|p| p.display().to_string());
                crate::model::keypoint_list::KeypointList::of(o, self.get(&o.class))
                    .problems(o, source.as_deref())
            })
            .collect()
    }

    /// All schemas, by name.
    pub fn iter(&self) -> impl Iterator<Item = &ClassSchema> {
        self.classes.values()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_built_in_schema_parses_with_the_papers_keypoint_counts() {
        let library = ClassLibrary::built_in();
        let counts: Vec<(&str, usize)> = library
            .iter()
            .map(|c| (c.name.as_str(), c.keypoints.len()))
            .collect();
        assert_eq!(
            counts,
            [
                ("barrel", 6),
                ("barrier", 9),
                ("car", 12),
                ("crate", 12),
                ("czech_hedgehog", 6),
                ("gas_can", 10),
                ("keyboard", 8),
                ("robot", 11)
            ]
        );
        for (name, text) in BUILT_IN {
            parse_class_schema(Path::new(name), text).unwrap();
        }
    }

    #[test]
    fn a_skeleton_naming_an_unknown_keypoint_is_rejected() {
        let error = parse_class_schema(
            Path::new("x.toml"),
            "name = \"x\"\nkeypoints = [\"a\"]\nskeleton = [[\"a\", \"b\"]]\n",
        )
        .unwrap_err()
        .to_string();
        assert!(
            error.contains("\"b\", which is not one of its keypoints"),
            "{error}"
        );
    }

    #[test]
    fn flip_indices_swap_pairs() {
        let schema = &ClassLibrary::built_in().classes["barrel"];
        assert_eq!(schema.flip_indices(), vec![0, 1, 3, 2, 5, 4]);
    }
}
