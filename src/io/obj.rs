//! Wavefront OBJ meshes, through tobj. All objects in the file are merged into one mesh;
//! polygons are triangulated; vertex colours (`v x y z r g b`) are kept.

use std::path::{Path, PathBuf};

use glam::Vec3;

use crate::geometry::normals;
use crate::model::reconstruction::NormalSource;
use crate::model::{Problem, Reconstruction, ReconstructionKind};

/// An OBJ file could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ObjError {
    /// tobj rejected the file.
    #[error("{}: cannot read OBJ: {message}", path.display())]
    Parse {
        /// The file.
        path: PathBuf,
        /// What tobj said.
        message: String,
    },
    /// The file parsed but its geometry is unusable.
    #[error("{}: {message}", path.display())]
    Content {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
}

/// Reads an OBJ mesh. Materials are not needed and not loaded.
pub fn read_obj(path: &Path) -> Result<(Reconstruction, Vec<Problem>), ObjError> {
    let options = tobj::LoadOptions {
        single_index: true,
        triangulate: true,
        ignore_points: true,
        ignore_lines: true,
    };
    let file = std::fs::File::open(path).map_err(|e| ObjError::Parse {
        path: path.to_owned(),
        message: e.to_string(),
    })?;
    let mut reader = std::io::BufReader::new(file);
    let (models, _materials) = tobj::load_obj_buf(&mut reader, &options, |_| {
        Err(tobj::LoadError::OpenFileFailed)
    })
    .map_err(|e| ObjError::Parse {
        path: path.to_owned(),
        message: e.to_string(),
    })?;
    let content = |message: String| ObjError::Content {
        path: path.to_owned(),
        message,
    };
    let mut positions_m = Vec::new();
    let mut file_normals = Vec::new();
    let mut colors = Vec::new();
    let mut triangles = Vec::new();
    let mut all_have_normals = true;
    let mut all_have_colors = true;
    for model in &models {
        let mesh = &model.mesh;
        let base = positions_m.len() as u32;
        let count = mesh.positions.len() / 3;
        for p in mesh.positions.chunks_exact(3) {
            if p.iter().any(|v| !v.is_finite()) {
                return Err(content(format!(
                    "object {:?} has a non-finite vertex",
                    model.name
                )));
            }
            positions_m.push(Vec3::new(p[0], p[1], p[2]));
        }
        all_have_normals &= mesh.normals.len() == count * 3;
        all_have_colors &= mesh.vertex_color.len() == count * 3;
        file_normals.extend(
            mesh.normals
                .chunks_exact(3)
                .map(|n| Vec3::new(n[0], n[1], n[2]).normalize_or_zero()),
        );
        colors.extend(
            mesh.vertex_color
                .chunks_exact(3)
                .map(|c| [c[0], c[1], c[2]].map(|v| (v * 255.0).round().clamp(0.0, 255.0) as u8)),
        );
        for t in mesh.indices.chunks_exact(3) {
            if t.iter().any(|&i| i as usize >= count) {
                return Err(content(format!(
                    "object {:?}: face refers to vertex {} of {count}",
                    model.name,
                    t.iter().max().copied().unwrap_or_default()
                )));
            }
            triangles.push([base + t[0], base + t[1], base + t[2]]);
        }
    }
    if positions_m.is_empty() || triangles.is_empty() {
        return Err(content(format!(
            "empty reconstruction: {} vertices, {} faces",
            positions_m.len(),
            triangles.len()
        )));
    }
    let (normals, normal_source) = if all_have_normals && file_normals.len() == positions_m.len() {
        (file_normals, NormalSource::File)
    } else {
        (
            normals::vertex_normals_from_faces(&positions_m, &triangles),
            NormalSource::ComputedFromFaces,
        )
    };
    let colors_rgb = (all_have_colors && colors.len() == positions_m.len()).then_some(colors);
    Ok((
        Reconstruction {
            kind: ReconstructionKind::Mesh,
            positions_m,
            normals,
            normal_source,
            colors_rgb,
            radii_m: None,
            triangles,
        },
        Vec::new(),
    ))
}
