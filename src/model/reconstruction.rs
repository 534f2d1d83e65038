//! The reconstructed scene that keypoints are clicked on: a triangle mesh, an
//! ElasticFusion surfel map, or a bare point cloud, in the world frame.

use glam::Vec3;
use serde::Serialize;

/// What kind of geometry a reconstruction is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ReconstructionKind {
    /// Triangles over shared vertices.
    Mesh,
    /// Oriented discs with a radius each (ElasticFusion's map).
    Surfels,
    /// Points without faces or radii.
    PointCloud,
}

/// Where the normals came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum NormalSource {
    /// Read from the file.
    File,
    /// Area-weighted average of the adjacent faces' normals.
    ComputedFromFaces,
    /// Fitted to neighbouring points, oriented towards the world origin (the first
    /// camera of an ElasticFusion reconstruction).
    ComputedFromNeighbours,
}

/// A reconstruction in the world frame, metres. Vertex arrays are parallel.
#[derive(Debug, Clone, PartialEq)]
pub struct Reconstruction {
    /// Mesh, surfels or points.
    pub kind: ReconstructionKind,
    /// Vertex (or surfel centre) positions in the world frame, metres.
    pub positions_m: Vec<Vec3>,
    /// Unit outward normals, one per vertex.
    pub normals: Vec<Vec3>,
    /// Where `normals` came from.
    pub normal_source: NormalSource,
    /// Per-vertex colour, if the file had one.
    pub colors_rgb: Option<Vec<[u8; 3]>>,
    /// Surfel radii in metres (surfel maps only).
    pub radii_m: Option<Vec<f32>>,
    /// Triangles as indices into the vertex arrays (meshes only).
    pub triangles: Vec<[u32; 3]>,
}

impl Reconstruction {
    /// Axis-aligned bounding box `(min, max)` of the positions; `None` when empty.
    #[must_use]
    pub fn bounding_box_m(&self) -> Option<(Vec3, Vec3)> {
        let first = *self.positions_m.first()?;
        Some(
            self.positions_m
                .iter()
                .fold((first, first), |(lo, hi), p| (lo.min(*p), hi.max(*p))),
        )
    }
}
