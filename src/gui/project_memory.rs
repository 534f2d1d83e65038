//! The project open when the window last closed, kept in `project.json` in kpa's settings
//! folder, so that the next start goes on where the user left.

use std::path::{Path, PathBuf};

/// The project to open again.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct RememberedProject {
    /// The folder of sequences.
    pub root: PathBuf,
    /// Where its labels go (`None`: each `<sequence>/labels`).
    #[serde(default)]
    pub labels_root: Option<PathBuf>,
    /// The sequence open in it.
    #[serde(default)]
    pub current: Option<PathBuf>,
}

impl RememberedProject {
    /// The remembered project in settings folder `dir`, if any (an unreadable file is
    /// none).
    #[must_use]
    pub fn load(dir: &Path) -> Option<Self> {
        let text = std::fs::read_to_string(dir.join("project.json")).ok()?;
        serde_json::from_str(&text).ok()
    }

    /// Saves it in settings folder `dir` (atomically; a failure only loses the memory).
    pub fn save(&self, dir: &Path) {
        let _ = std::fs::create_dir_all(dir);
        if let Ok(text) = serde_json::to_string_pretty(self) {
            let _ = crate::io::write_atomically(&dir.join("project.json"), text.as_bytes());
        }
    }
}
