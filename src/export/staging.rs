//! Output folders that appear whole or not at all: everything is written to a hidden
//! temporary folder beside the destination, which is renamed into place at the end. An
//! existing destination is replaced only when asked.

use std::path::{Path, PathBuf};

use crate::io::FileError;

/// Why an output folder cannot be written.
#[derive(Debug, thiserror::Error)]
pub enum StagingError {
    /// The destination exists and replacing it was not asked for.
    #[error("{}: already exists; pass --force to replace it", .0.display())]
    Exists(PathBuf),
    /// A file operation failed.
    #[error(transparent)]
    File(#[from] FileError),
}

/// A temporary folder that becomes `destination` on [`Staging::commit`] and is removed
/// when dropped uncommitted.
#[derive(Debug)]
pub struct Staging {
    /// Where files go while writing.
    pub path: PathBuf,
    destination: PathBuf,
    committed: bool,
}

fn file_error(path: &Path) -> impl Fn(std::io::Error) -> FileError + '_ {
    move |source| FileError {
        path: path.to_owned(),
        source,
    }
}

impl Staging {
    /// Prepares a staging folder for `destination`; fails at once if it exists and
    /// `force` is false.
    pub fn new(destination: &Path, force: bool) -> Result<Self, StagingError> {
        if destination.exists() && !force {
            return Err(StagingError::Exists(destination.to_owned()));
        }
        let parent = destination
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        std::fs::create_dir_all(parent).map_err(file_error(parent))?;
        let name = destination
            .file_name()
            .map_or_else(|| "out".into(), |n| n.to_string_lossy().into_owned());
        let path = parent.join(format!(".{name}.tmp-{}", std::process::id()));
        if path.exists() {
            std::fs::remove_dir_all(&path).map_err(file_error(&path))?;
        }
        std::fs::create_dir_all(&path).map_err(file_error(&path))?;
        Ok(Self {
            path,
            destination: destination.to_owned(),
            committed: false,
        })
    }

    /// Moves the finished folder into place, replacing an existing destination.
    pub fn commit(mut self) -> Result<PathBuf, StagingError> {
        if self.destination.exists() {
            std::fs::remove_dir_all(&self.destination).map_err(file_error(&self.destination))?;
        }
        std::fs::rename(&self.path, &self.destination).map_err(file_error(&self.destination))?;
        self.committed = true;
        Ok(self.destination.clone())
    }
}

impl Drop for Staging {
    fn drop(&mut self) {
        if !self.committed {
            let _ = std::fs::remove_dir_all(&self.path);
        }
    }
}

/// Makes `link` point at the existing file `target` (a symbolic link where the system
/// has them, a copy elsewhere).
pub fn link_file(target: &Path, link: &Path) -> Result<(), FileError> {
    let target = std::fs::canonicalize(target).map_err(file_error(target))?;
    #[cfg(unix)]
    {
        std::os::unix::fs::symlink(&target, link).map_err(file_error(link))
    }
    #[cfg(not(unix))]
    {
        std::fs::copy(&target, link)
            .map(|_| ())
            .map_err(file_error(link))
    }
}

/// Makes `link` point at `target`, a path relative to the link's folder inside the same
/// output (a symbolic link where the system has them, a copy elsewhere).
pub fn link_relative(target: &Path, link: &Path) -> Result<(), FileError> {
    #[cfg(unix)]
    {
        std::os::unix::fs::symlink(target, link).map_err(file_error(link))
    }
    #[cfg(not(unix))]
    {
        let source = link.parent().unwrap_or(Path::new(".")).join(target);
        std::fs::copy(&source, link)
            .map(|_| ())
            .map_err(file_error(link))
    }
}
