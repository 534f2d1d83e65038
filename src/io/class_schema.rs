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
    /// Saving would replace a schema file.
    #[error("{} exists already: a class of that name is saved there", path.display())]
    Exists {
        /// The file.
        path: PathBuf,
    },
    /// A class name that cannot be a file name.
    #[error("the class name \"{name}\" cannot be saved: use letters, digits, '_' and '-' only")]
    BadName {
        /// The name.
        name: String,
    },
}

/// The `*.toml` files in `folder`, sorted.
fn schema_files(folder: &Path) -> Result<Vec<PathBuf>, ClassSchemaError> {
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
    Ok(paths)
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
    schema.validate().map_err(|p| invalid(p.to_string()))?;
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

    /// The built-in classes, then the user's (`user_dir`, when it exists: a file there
    /// that is no schema is left out and its error returned, so that one bad file does
    /// not stop the rest), then those of each of `folders` (each must be readable and
    /// hold only schemas). Later ones replace classes of the same name.
    pub fn load(
        user_dir: Option<&Path>,
        folders: &[PathBuf],
    ) -> Result<(Self, Vec<ClassSchemaError>), ClassSchemaError> {
        let mut library = Self::built_in();
        let mut skipped = Vec::new();
        if let Some(dir) = user_dir.filter(|d| d.is_dir()) {
            for path in schema_files(dir)? {
                if let Err(error) = library.add_file(&path) {
                    skipped.push(error);
                }
            }
        }
        for folder in folders {
            library.add_folder(folder)?;
        }
        Ok((library, skipped))
    }

    /// [`Self::load`] with the user's folder of [`crate::io::settings::user_classes_dir`].
    pub fn for_user(
        folders: &[PathBuf],
    ) -> Result<(Self, Vec<ClassSchemaError>), ClassSchemaError> {
        Self::load(crate::io::settings::user_classes_dir().as_deref(), folders)
    }

    /// Adds `schema`, replacing a class of the same name (one recorded elsewhere, as an
    /// export's setup records its classes; it has no file).
    pub fn insert(&mut self, schema: ClassSchema) {
        self.sources.remove(&schema.name);
        self.classes.insert(schema.name.clone(), schema);
    }

    /// Adds every `*.toml` schema in `folder`, replacing classes of the same name.
    pub fn add_folder(&mut self, folder: &Path) -> Result<(), ClassSchemaError> {
        for path in schema_files(folder)? {
            self.add_file(&path)?;
        }
        Ok(())
    }

    /// Adds the schema in `path`, replacing a class of the same name.
    fn add_file(&mut self, path: &Path) -> Result<(), ClassSchemaError> {
        let text = crate::io::read_text(path)?;
        let schema = parse_class_schema(path, &text)?;
        self.sources.insert(schema.name.clone(), path.to_owned());
        self.classes.insert(schema.name.clone(), schema);
        Ok(())
    }

    /// Saves `schema` as `<dir>/<name>.toml` (atomically; `dir` is made if missing) and
    /// adds it; an existing file of that name is never replaced.
    pub fn save_user_class(
        &mut self,
        dir: &Path,
        schema: &ClassSchema,
    ) -> Result<PathBuf, ClassSchemaError> {
        let name = &schema.name;
        let safe = !name.is_empty()
            && name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
        if !safe {
            return Err(ClassSchemaError::BadName { name: name.clone() });
        }
        let path = dir.join(format!("{name}.toml"));
        if path.exists() {
            return Err(ClassSchemaError::Exists { path });
        }
        let invalid = |message: String| ClassSchemaError::Invalid {
            path: path.clone(),
            message,
        };
        schema.validate().map_err(|p| invalid(p.to_string()))?;
        let text = toml::to_string(schema).map_err(|e| invalid(e.to_string()))?;
        let file_error = |source| crate::io::FileError {
            path: dir.to_owned(),
            source,
        };
        std::fs::create_dir_all(dir).map_err(file_error)?;
        crate::io::write_atomically(&path, text.as_bytes())?;
        self.sources.insert(name.clone(), path.clone());
        self.classes.insert(name.clone(), schema.clone());
        Ok(path)
    }

    /// Whether `name` is one of the classes compiled into kpa.
    #[must_use]
    pub fn is_built_in(&self, name: &str) -> bool {
        self.source_of(name)
            .is_some_and(|p| p.starts_with("assets/classes"))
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
    fn user_classes_are_saved_once_loaded_back_and_bad_files_named_not_fatal() {
        let dir = tempfile::tempdir().unwrap();
        let user = dir.path().join("classes");
        let mut library = ClassLibrary::built_in();
        let mug = ClassSchema {
            name: "mug".to_owned(),
            description: String::new(),
            keypoints: vec!["rim".to_owned(), "handle".to_owned(), "base".to_owned()],
            skeleton: vec![["rim".to_owned(), "base".to_owned()]],
            flip_pairs: Vec::new(),
        };
        let path = library.save_user_class(&user, &mug).unwrap();
        assert_eq!(path, user.join("mug.toml"));
        assert!(matches!(
            library.save_user_class(&user, &mug),
            Err(ClassSchemaError::Exists { .. })
        ));
        let bad_name = ClassSchema {
            name: "../mug".to_owned(),
            ..mug.clone()
        };
        assert!(matches!(
            library.save_user_class(&user, &bad_name),
            Err(ClassSchemaError::BadName { .. })
        ));
        std::fs::write(
            user.join("broken.toml"),
            "name = \"broken\"\nkeypoints = [\n",
        )
        .unwrap();
        let (loaded, skipped) = ClassLibrary::load(Some(&user), &[]).unwrap();
        assert_eq!(loaded.get("mug"), Some(&mug));
        assert_eq!(
            loaded.source_of("mug"),
            Some(user.join("mug.toml").as_path())
        );
        assert!(!loaded.is_built_in("mug") && loaded.is_built_in("crate"));
        assert_eq!(skipped.len(), 1);
        assert!(
            skipped[0].to_string().contains("broken.toml"),
            "{}",
            skipped[0]
        );
        // A folder given explicitly must hold only schemas.
        let error = ClassLibrary::load(None, std::slice::from_ref(&user)).unwrap_err();
        assert!(error.to_string().contains("broken.toml"), "{error}");
        // A missing user folder is no error.
        assert!(ClassLibrary::load(Some(&dir.path().join("none")), &[]).is_ok());
    }

    #[test]
    fn flip_indices_swap_pairs() {
        let schema = &ClassLibrary::built_in().classes["barrel"];
        assert_eq!(schema.flip_indices(), vec![0, 1, 3, 2, 5, 4]);
    }
}
