//! Finding and reading a sequence's reconstruction, whatever its format.
//!
//! Rule when a folder holds several (documented in docs/recordings.md):
//! 1. the file named in `sequence.toml` (`reconstruction = "…"`);
//! 2. otherwise meshes before surfel maps before point clouds (a mesh is what a user makes
//!    from a surfel map to annotate on);
//! 3. among equals, the largest file (the full reconstruction, not a preview), then the
//!    first name in byte order.

use std::path::{Path, PathBuf};

use crate::io::obj::{ObjError, read_obj};
use crate::io::ply::{PlyError, parse_header, read_ply};
use crate::model::{Problem, Reconstruction, ReconstructionKind};

/// A reconstruction could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ReconstructionError {
    /// PLY failure.
    #[error(transparent)]
    Ply(#[from] PlyError),
    /// OBJ failure.
    #[error(transparent)]
    Obj(#[from] ObjError),
    /// Neither PLY nor OBJ.
    #[error("{}: not a reconstruction (expected .ply or .obj)", .0.display())]
    UnknownFormat(PathBuf),
}

/// Reads a `.ply` or `.obj` reconstruction.
pub fn read_reconstruction(
    path: &Path,
) -> Result<(Reconstruction, Vec<Problem>), ReconstructionError> {
    match extension(path).as_deref() {
        Some("ply") => Ok(read_ply(path)?),
        Some("obj") => Ok(read_obj(path)?),
        _ => Err(ReconstructionError::UnknownFormat(path.to_owned())),
    }
}

fn extension(path: &Path) -> Option<String> {
    path.extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
}

/// A reconstruction file found in a folder, with the kind its header announces.
#[derive(Debug, Clone, PartialEq)]
pub struct ReconstructionCandidate {
    /// The file.
    pub path: PathBuf,
    /// Mesh, surfels or points, from the header (OBJ files count as meshes).
    pub kind: ReconstructionKind,
    /// File size in bytes.
    pub size_bytes: u64,
}

/// Lists the `.ply` and `.obj` files directly in `folder` with their kinds, best first by
/// the rule in this module's documentation. Files whose header cannot be read are returned
/// as problems.
#[must_use]
pub fn find_reconstructions(folder: &Path) -> (Vec<ReconstructionCandidate>, Vec<Problem>) {
    let mut candidates = Vec::new();
    let mut problems = Vec::new();
    let Ok(entries) = std::fs::read_dir(folder) else {
        return (candidates, problems);
    };
    let mut paths: Vec<PathBuf> = entries
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|p| p.is_file() && matches!(extension(p).as_deref(), Some("ply" | "obj")))
        .collect();
    paths.sort();
    for path in paths {
        let size_bytes = std::fs::metadata(&path).map_or(0, |m| m.len());
        let kind = if extension(&path).as_deref() == Some("obj") {
            Some(ReconstructionKind::Mesh)
        } else {
            match read_header_prefix(&path)
                .map_err(|e| e.to_string())
                .and_then(|bytes| parse_header(&path, &bytes).map_err(|e| e.to_string()))
            {
                Ok(header) => Some(header.kind()),
                Err(message) => {
                    problems.push(Problem::error(
                        Some(path.clone()),
                        None,
                        format!("unreadable PLY header: {message}"),
                    ));
                    None
                }
            }
        };
        if let Some(kind) = kind {
            candidates.push(ReconstructionCandidate {
                path,
                kind,
                size_bytes,
            });
        }
    }
    let rank = |kind: ReconstructionKind| match kind {
        ReconstructionKind::Mesh => 0,
        ReconstructionKind::Surfels => 1,
        ReconstructionKind::PointCloud => 2,
    };
    candidates.sort_by(|a, b| {
        rank(a.kind)
            .cmp(&rank(b.kind))
            .then(b.size_bytes.cmp(&a.size_bytes))
            .then(a.path.cmp(&b.path))
    });
    (candidates, problems)
}

/// The first 64 KiB of a file: enough for any real PLY header.
fn read_header_prefix(path: &Path) -> std::io::Result<Vec<u8>> {
    use std::io::Read as _;
    let file = std::fs::File::open(path)?;
    let mut bytes = Vec::new();
    file.take(64 * 1024).read_to_end(&mut bytes)?;
    Ok(bytes)
}
