//! Output folders that appear whole or not at all, and never at the cost of what was
//! there. Everything is written to a hidden temporary folder beside the destination
//! (`.NAME.tmp-PID`), which is renamed into place at the end. Replacing (only when asked,
//! and only a folder kpa wrote) renames the old folder aside first (`.NAME.old-PID`),
//! then the new one in, then deletes the old: a run killed at any point leaves either
//! the old or the new folder whole, and the next run for the same destination finishes
//! or undoes what the killed one left. A lock file beside the destination
//! (`.NAME.lock`, holding the writer's process id) keeps two runs from writing the same
//! destination at once.

use std::io::Write as _;
use std::path::{Path, PathBuf};

use crate::io::FileError;

/// The file a finished kpa output always holds (written last, before the rename).
pub const OUTPUT_MARKER: &str = "summary.json";

/// Why an output folder cannot be written.
#[derive(Debug, thiserror::Error)]
pub enum StagingError {
    /// The destination exists and replacing it was not asked for.
    #[error("{}: already exists; pass --force to replace it", .0.display())]
    Exists(PathBuf),
    /// The destination appeared while the run was writing, and replacing was not asked
    /// for: the new labels are not kept.
    #[error("{}: appeared while this run was writing; nothing was replaced (pass --force to replace it)", .0.display())]
    AppearedDuringRun(PathBuf),
    /// `--force` would replace a folder that kpa did not write.
    #[error("{}: exists and is not a kpa labels folder (it has no {OUTPUT_MARKER}); kpa replaces only its own outputs, even with --force", .0.display())]
    NotKpaOutput(PathBuf),
    /// Another run is writing the same destination.
    #[error("{}: another kpa run (process {pid}) is writing it; wait for it to finish", destination.display())]
    Locked {
        /// The destination.
        destination: PathBuf,
        /// The other run's process id, as its lock file says (0 when unreadable).
        pid: u32,
    },
    /// A file operation failed.
    #[error(transparent)]
    File(#[from] FileError),
}

fn file_error(path: &Path) -> impl Fn(std::io::Error) -> FileError + '_ {
    move |source| FileError {
        path: path.to_owned(),
        source,
    }
}

/// An exclusive lock on one destination, held while a run writes it and released (its
/// file removed) when dropped; the operating system releases it if the run dies.
#[derive(Debug)]
struct OutputLock {
    file: std::fs::File,
    path: PathBuf,
}

impl OutputLock {
    /// Takes the lock of `destination` (file `lock_path`), or says who holds it.
    fn acquire(lock_path: &Path, destination: &Path) -> Result<Self, StagingError> {
        // A lock file removed by its previous holder between our open and our lock is
        // not the lock any more: try again on the new file.
        for _ in 0..8 {
            let mut file = std::fs::OpenOptions::new()
                .read(true)
                .write(true)
                .create(true)
                .truncate(false)
                .open(lock_path)
                .map_err(file_error(lock_path))?;
            match file.try_lock() {
                Ok(()) => {}
                Err(std::fs::TryLockError::WouldBlock) => {
                    let pid = std::fs::read_to_string(lock_path)
                        .ok()
                        .and_then(|t| t.trim().parse().ok())
                        .unwrap_or(0);
                    return Err(StagingError::Locked {
                        destination: destination.to_owned(),
                        pid,
                    });
                }
                Err(std::fs::TryLockError::Error(e)) => return Err(file_error(lock_path)(e).into()),
            }
            if !same_file(&file, lock_path) {
                continue;
            }
            file.set_len(0).map_err(file_error(lock_path))?;
            writeln!(file, "{}", std::process::id()).map_err(file_error(lock_path))?;
            return Ok(Self {
                file,
                path: lock_path.to_owned(),
            });
        }
        Err(StagingError::Locked {
            destination: destination.to_owned(),
            pid: 0,
        })
    }
}

/// Whether the open `file` is the file at `path` now.
fn same_file(file: &std::fs::File, path: &Path) -> bool {
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt as _;
        match (file.metadata(), std::fs::metadata(path)) {
            (Ok(a), Ok(b)) => a.dev() == b.dev() && a.ino() == b.ino(),
            _ => false,
        }
    }
    #[cfg(not(unix))]
    {
        let _ = (file, path);
        path.exists()
    }
}

impl Drop for OutputLock {
    fn drop(&mut self) {
        // Removed while still locked, so a run that opens it now finds it gone (or
        // replaced) after taking it, and retries.
        let _ = std::fs::remove_file(&self.path);
        let _ = self.file.unlock();
    }
}

/// The hidden names beside a destination `NAME`.
struct Names {
    parent: PathBuf,
    name: String,
}

impl Names {
    fn of(destination: &Path) -> Self {
        let parent = destination
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."))
            .to_owned();
        let name = destination
            .file_name()
            .map_or_else(|| "out".into(), |n| n.to_string_lossy().into_owned());
        Self { parent, name }
    }

    fn hidden(&self, kind: &str, pid: u32) -> PathBuf {
        self.parent.join(format!(".{}.{kind}-{pid}", self.name))
    }

    fn lock(&self) -> PathBuf {
        self.parent.join(format!(".{}.lock", self.name))
    }

    /// Leftovers of earlier runs: (kind, path), kind `tmp` or `old`.
    fn leftovers(&self) -> Vec<(String, PathBuf)> {
        let prefix = format!(".{}.", self.name);
        let Ok(entries) = std::fs::read_dir(&self.parent) else {
            return Vec::new();
        };
        let mut found: Vec<(String, PathBuf)> = entries
            .flatten()
            .filter_map(|entry| {
                let file_name = entry.file_name().to_string_lossy().into_owned();
                let rest = file_name.strip_prefix(&prefix)?;
                let (kind, pid) = rest.split_once('-')?;
                let is_pid = !pid.is_empty() && pid.bytes().all(|b| b.is_ascii_digit());
                ((kind == "tmp" || kind == "old") && is_pid)
                    .then(|| (kind.to_owned(), entry.path()))
            })
            .collect();
        found.sort();
        found
    }
}

/// Whether `folder` is a finished kpa output.
#[must_use]
pub fn is_kpa_output(folder: &Path) -> bool {
    folder.join(OUTPUT_MARKER).is_file()
}

/// What the recovery of a destination's leftovers did, in words (one line each).
pub type Recovered = Vec<String>;

/// Finishes or undoes what killed runs left beside `destination`; only called with the
/// destination's lock held, so no live run owns them.
fn recover(names: &Names, destination: &Path) -> Result<Recovered, FileError> {
    let mut done = Vec::new();
    let leftovers = names.leftovers();
    let olds: Vec<&PathBuf> = leftovers
        .iter()
        .filter(|(k, _)| k == "old")
        .map(|(_, p)| p)
        .collect();
    if !destination.exists()
        && let Some(old) = olds.first()
    {
        // Killed between moving the old folder aside and moving the new one in: the new
        // one is complete when it has its marker; otherwise the old one goes back.
        let finished = leftovers
            .iter()
            .find(|(k, p)| k == "tmp" && is_kpa_output(p))
            .map(|(_, p)| p);
        let restored = finished.unwrap_or(old);
        std::fs::rename(restored, destination).map_err(file_error(destination))?;
        done.push(format!(
            "{}: {} left by a killed run",
            destination.display(),
            if finished.is_some() {
                "finished the replacement"
            } else {
                "restored the previous labels"
            }
        ));
    }
    for (_, path) in names.leftovers() {
        if path.exists() {
            std::fs::remove_dir_all(&path).map_err(file_error(&path))?;
            done.push(format!("{}: removed, left by a killed run", path.display()));
        }
    }
    Ok(done)
}

/// A temporary folder that becomes `destination` on [`Staging::commit`] and is removed
/// when dropped uncommitted; the destination stays locked meanwhile.
#[derive(Debug)]
pub struct Staging {
    /// Where files go while writing.
    pub path: PathBuf,
    /// What earlier, killed runs left and this one finished or removed, in words.
    pub recovered: Recovered,
    destination: PathBuf,
    force: bool,
    committed: bool,
    _lock: OutputLock,
}

impl Staging {
    /// Prepares a staging folder for `destination`, after taking its lock and cleaning
    /// up after killed runs; fails at once if it exists and `force` is false, or if it is
    /// not kpa's.
    pub fn new(destination: &Path, force: bool) -> Result<Self, StagingError> {
        let names = Names::of(destination);
        std::fs::create_dir_all(&names.parent).map_err(file_error(&names.parent))?;
        let lock = OutputLock::acquire(&names.lock(), destination)?;
        let recovered = recover(&names, destination)?;
        check_replaceable(destination, force, StagingError::Exists)?;
        let path = names.hidden("tmp", std::process::id());
        std::fs::create_dir_all(&path).map_err(file_error(&path))?;
        Ok(Self {
            path,
            recovered,
            destination: destination.to_owned(),
            force,
            committed: false,
            _lock: lock,
        })
    }

    /// Moves the finished folder into place. An existing destination (kpa's, and only
    /// with `force`) is moved aside first and deleted last.
    pub fn commit(mut self) -> Result<PathBuf, StagingError> {
        check_replaceable(
            &self.destination,
            self.force,
            StagingError::AppearedDuringRun,
        )?;
        let destination = self.destination.clone();
        if destination.exists() {
            let aside = Names::of(&destination).hidden("old", std::process::id());
            std::fs::rename(&destination, &aside).map_err(file_error(&destination))?;
            if let Err(e) = std::fs::rename(&self.path, &destination) {
                let _ = std::fs::rename(&aside, &destination);
                return Err(file_error(&destination)(e).into());
            }
            self.committed = true;
            std::fs::remove_dir_all(&aside).map_err(file_error(&aside))?;
        } else {
            std::fs::rename(&self.path, &destination).map_err(file_error(&destination))?;
            self.committed = true;
        }
        Ok(destination)
    }
}

/// Whether `destination` may be written: absent, or kpa's own with `force`.
fn check_replaceable(
    destination: &Path,
    force: bool,
    exists: fn(PathBuf) -> StagingError,
) -> Result<(), StagingError> {
    if std::fs::symlink_metadata(destination).is_err() {
        return Ok(());
    }
    if !force {
        return Err(exists(destination.to_owned()));
    }
    if !destination.is_dir() || !is_kpa_output(destination) {
        return Err(StagingError::NotKpaOutput(destination.to_owned()));
    }
    Ok(())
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

#[cfg(test)]
mod tests {
    use super::*;

    fn finished_output(folder: &Path, content: &str) {
        std::fs::create_dir_all(folder).unwrap();
        std::fs::write(folder.join(OUTPUT_MARKER), content).unwrap();
    }

    fn marker(folder: &Path) -> String {
        std::fs::read_to_string(folder.join(OUTPUT_MARKER)).unwrap()
    }

    fn hidden_entries(parent: &Path) -> Vec<String> {
        let mut names: Vec<String> = std::fs::read_dir(parent)
            .unwrap()
            .flatten()
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .filter(|n| n.starts_with('.'))
            .collect();
        names.sort();
        names
    }

    #[test]
    fn a_second_writer_of_the_same_destination_is_refused_while_the_first_holds_it() {
        let dir = tempfile::tempdir().unwrap();
        let destination = dir.path().join("out");
        let first = Staging::new(&destination, false).unwrap();
        let second = Staging::new(&destination, false).unwrap_err();
        assert!(
            matches!(second, StagingError::Locked { pid, .. } if pid == std::process::id()),
            "{second}"
        );
        assert!(second.to_string().contains("another kpa run"), "{second}");
        finished_output(&first.path, "first");
        first.commit().unwrap();
        assert_eq!(marker(&destination), "first");
        // The lock went with the first writer; the next one may go.
        assert!(matches!(
            Staging::new(&destination, false).unwrap_err(),
            StagingError::Exists(_)
        ));
        assert!(
            hidden_entries(dir.path()).is_empty(),
            "{:?}",
            hidden_entries(dir.path())
        );
    }

    #[test]
    fn a_destination_that_appears_during_the_run_is_not_replaced_without_force() {
        let dir = tempfile::tempdir().unwrap();
        let destination = dir.path().join("out");
        let staging = Staging::new(&destination, false).unwrap();
        finished_output(&staging.path, "new");
        std::fs::create_dir_all(&destination).unwrap();
        std::fs::write(destination.join("mine.txt"), "user data").unwrap();
        let error = staging.commit().unwrap_err();
        assert!(
            matches!(error, StagingError::AppearedDuringRun(_)),
            "{error}"
        );
        assert_eq!(
            std::fs::read_to_string(destination.join("mine.txt")).unwrap(),
            "user data"
        );
        assert!(hidden_entries(dir.path()).is_empty());
    }

    #[test]
    fn force_replaces_only_a_folder_kpa_wrote() {
        let dir = tempfile::tempdir().unwrap();
        let destination = dir.path().join("out");
        std::fs::create_dir_all(&destination).unwrap();
        std::fs::write(destination.join("thesis.tex"), "years of work").unwrap();
        let error = Staging::new(&destination, true).unwrap_err();
        assert!(matches!(error, StagingError::NotKpaOutput(_)), "{error}");
        assert!(destination.join("thesis.tex").is_file());

        let kpa_output = dir.path().join("labels");
        finished_output(&kpa_output, "old");
        let staging = Staging::new(&kpa_output, true).unwrap();
        finished_output(&staging.path, "new");
        staging.commit().unwrap();
        assert_eq!(marker(&kpa_output), "new");
        assert!(hidden_entries(dir.path()).is_empty());
    }

    #[test]
    fn leftovers_of_a_killed_replacement_are_finished_or_undone_by_the_next_run() {
        let dir = tempfile::tempdir().unwrap();
        let destination = dir.path().join("labels");
        let names = Names::of(&destination);
        // Killed after moving the old folder aside, with the new one complete: finished.
        finished_output(&names.hidden("old", 4242), "old");
        finished_output(&names.hidden("tmp", 4242), "new");
        let staging = Staging::new(&destination, true).unwrap();
        assert_eq!(marker(&destination), "new");
        assert_eq!(staging.recovered.len(), 2, "{:?}", staging.recovered);
        drop(staging);
        assert!(
            hidden_entries(dir.path()).is_empty(),
            "{:?}",
            hidden_entries(dir.path())
        );

        // Killed after moving the old folder aside, the new one not finished: undone.
        std::fs::rename(&destination, names.hidden("old", 4243)).unwrap();
        std::fs::create_dir_all(names.hidden("tmp", 4243)).unwrap();
        drop(Staging::new(&destination, true).unwrap());
        assert_eq!(marker(&destination), "new");
        assert!(hidden_entries(dir.path()).is_empty());

        // Killed while writing, or after the new folder went in: the rest is removed.
        std::fs::create_dir_all(names.hidden("tmp", 4244)).unwrap();
        finished_output(&names.hidden("old", 4245), "older");
        let error = Staging::new(&destination, false).unwrap_err();
        assert!(matches!(error, StagingError::Exists(_)));
        assert_eq!(marker(&destination), "new");
        assert!(
            hidden_entries(dir.path()).is_empty(),
            "{:?}",
            hidden_entries(dir.path())
        );
    }
}
