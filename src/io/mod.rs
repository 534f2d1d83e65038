//! Readers and writers, one file per format, and discovery of what a sequence folder holds.

pub mod annotation;
pub mod calibration;
pub mod class_schema;
pub mod coco;
pub mod depth_png;
pub mod klg;
pub mod obj;
pub mod ply;
pub mod pose_matrix;
pub mod reconstruction;
pub mod sequence;
pub mod sequence_config;
pub mod settings;
pub mod text_table;
pub mod trajectory;
pub mod trajectory_clock;
pub mod tum_camera;
pub mod tum_lists;

use std::path::{Path, PathBuf};

/// Reading a file failed at the operating-system level.
#[derive(Debug, thiserror::Error)]
#[error("{}: {source}", path.display())]
pub struct FileError {
    /// The file.
    pub path: PathBuf,
    /// What the OS said.
    #[source]
    pub source: std::io::Error,
}

/// Reads a whole file, naming it in the error.
pub fn read_file(path: &Path) -> Result<Vec<u8>, FileError> {
    std::fs::read(path).map_err(|source| FileError {
        path: path.to_owned(),
        source,
    })
}

/// Reads a whole UTF-8 text file, naming it in the error.
pub fn read_text(path: &Path) -> Result<String, FileError> {
    let bytes = read_file(path)?;
    String::from_utf8(bytes).map_err(|e| FileError {
        path: path.to_owned(),
        source: std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!(
                "not UTF-8 text (first bad byte at offset {})",
                e.utf8_error().valid_up_to()
            ),
        ),
    })
}

/// Writes a file atomically: the bytes go to a temporary file in the same folder, which is
/// then renamed over `path`, so a reader never sees a half-written file.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> Result<(), FileError> {
    let file_error = |source| FileError {
        path: path.to_owned(),
        source,
    };
    let folder = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let temporary = folder.join(format!(".{name}.tmp-{}", std::process::id()));
    let write = || -> std::io::Result<()> {
        use std::io::Write as _;
        let mut file = std::fs::File::create(&temporary)?;
        file.write_all(bytes)?;
        file.sync_all()
    };
    if let Err(e) = write() {
        let _ = std::fs::remove_file(&temporary);
        return Err(file_error(e));
    }
    std::fs::rename(&temporary, path).map_err(|e| {
        let _ = std::fs::remove_file(&temporary);
        file_error(e)
    })
}
