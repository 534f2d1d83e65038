//! The sequences opened lately, newest first, kept in `recent.json` in kpa's settings
//! folder ([`crate::io::settings::config_dir`]).

use std::path::{Path, PathBuf};

/// Entries kept.
const RECENT_LIMIT: usize = 10;

/// The recent-sequences list.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RecentSequences {
    file: Option<PathBuf>,
    /// Sequence folders, newest first.
    pub paths: Vec<PathBuf>,
}

impl RecentSequences {
    /// Reads the list from `dir` (an unreadable or missing file is an empty list).
    #[must_use]
    pub fn load(dir: Option<&Path>) -> Self {
        let file = dir.map(|d| d.join("recent.json"));
        let paths = file
            .as_ref()
            .and_then(|f| std::fs::read_to_string(f).ok())
            .and_then(|text| serde_json::from_str::<Vec<PathBuf>>(&text).ok())
            .unwrap_or_default();
        Self { file, paths }
    }

    /// The listed folders that still exist, newest first (a folder moved or deleted since
    /// is not offered).
    pub fn existing(&self) -> impl Iterator<Item = &PathBuf> {
        self.paths.iter().filter(|p| p.is_dir())
    }

    /// Puts `path` first and saves the list (atomically; a failure only loses the list).
    pub fn add(&mut self, path: &Path) {
        let path = std::path::absolute(path).unwrap_or_else(|_| path.to_owned());
        self.paths.retain(|p| p != &path);
        self.paths.insert(0, path);
        self.paths.truncate(RECENT_LIMIT);
        if let Some(file) = &self.file {
            if let Some(parent) = file.parent() {
                let _ = std::fs::create_dir_all(parent);
            }
            if let Ok(text) = serde_json::to_string_pretty(&self.paths) {
                let _ = crate::io::write_atomically(file, text.as_bytes());
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn newest_first_without_duplicates_and_kept_on_disk() {
        let dir = tempfile::tempdir().expect("tempdir");
        let mut recent = RecentSequences::load(Some(dir.path()));
        assert!(recent.paths.is_empty());
        recent.add(Path::new("/data/a"));
        recent.add(Path::new("/data/b"));
        recent.add(Path::new("/data/a"));
        let again = RecentSequences::load(Some(dir.path()));
        assert_eq!(
            again.paths,
            vec![PathBuf::from("/data/a"), PathBuf::from("/data/b")]
        );
        // Folders that are gone are not offered.
        let here = dir.path().join("here");
        std::fs::create_dir(&here).expect("mkdir");
        recent.add(&here);
        assert_eq!(recent.existing().collect::<Vec<_>>(), vec![&here]);
    }
}
