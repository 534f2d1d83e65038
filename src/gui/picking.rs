//! Where a cursor ray meets the reconstruction: parry's BVH ray cast against its triangles
//! (surfels as two triangles of a square of the disc's area, in the disc's plane).

use glam::{DVec3, Vec3};
use parry3d::query::{Ray, RayCast as _};
use parry3d::shape::TriMesh;

use crate::model::{Reconstruction, ReconstructionKind};

/// Radius given to points of a cloud without radii, metres.
const POINT_RADIUS_M: f32 = 0.003;

/// A point on the surface.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SurfaceHit {
    /// Where the ray meets the surface, world frame, metres.
    pub position_m: DVec3,
    /// The surface's unit normal there, facing the ray's origin.
    pub normal: DVec3,
    /// Distance along the ray, metres.
    pub distance_m: f64,
}

/// The reconstruction as a ray-castable triangle mesh with its BVH.
pub struct SurfacePicker {
    mesh: Option<TriMesh>,
}

impl std::fmt::Debug for SurfacePicker {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SurfacePicker")
            .field(
                "triangles",
                &self.mesh.as_ref().map_or(0, |m| m.indices().len()),
            )
            .finish()
    }
}

impl SurfacePicker {
    /// Builds the BVH (about a second for a million triangles: do it off the UI thread).
    #[must_use]
    pub fn new(reconstruction: &Reconstruction) -> Self {
        let (positions, triangles) = match reconstruction.kind {
            ReconstructionKind::Mesh => (
                reconstruction.positions_m.clone(),
                reconstruction.triangles.clone(),
            ),
            ReconstructionKind::Surfels | ReconstructionKind::PointCloud => {
                splat_triangles(reconstruction)
            }
        };
        // Degenerate input (no triangles) leaves nothing to pick.
        let mesh = TriMesh::new(positions, triangles).ok();
        Self { mesh }
    }

    /// The nearest surface point along the ray from `origin_m` in unit `direction`.
    #[must_use]
    pub fn cast(&self, origin_m: DVec3, direction: DVec3) -> Option<SurfaceHit> {
        let mesh = self.mesh.as_ref()?;
        let ray = Ray::new(origin_m.as_vec3(), direction.as_vec3());
        let hit = mesh.cast_local_ray_and_get_normal(&ray, 1e4, false)?;
        let distance_m = f64::from(hit.time_of_impact);
        let mut normal = hit.normal.as_dvec3().normalize_or_zero();
        if normal.dot(direction) > 0.0 {
            normal = -normal;
        }
        // The point from the double-precision ray, so it lies on the ray exactly.
        Some(SurfaceHit {
            position_m: origin_m + direction * distance_m,
            normal,
            distance_m,
        })
    }
}

/// Two triangles per surfel: a square of the disc's area in its plane.
fn splat_triangles(reconstruction: &Reconstruction) -> (Vec<Vec3>, Vec<[u32; 3]>) {
    let count = reconstruction.positions_m.len();
    let mut positions = Vec::with_capacity(count * 4);
    let mut triangles = Vec::with_capacity(count * 2);
    for (i, (&centre, &normal)) in reconstruction
        .positions_m
        .iter()
        .zip(&reconstruction.normals)
        .enumerate()
    {
        let radius = reconstruction
            .radii_m
            .as_ref()
            .map_or(POINT_RADIUS_M, |r| r[i]);
        let normal = normal.try_normalize().unwrap_or(Vec3::Z);
        let helper = if normal.x.abs() < 0.9 {
            Vec3::X
        } else {
            Vec3::Y
        };
        let a = normal
            .cross(helper)
            .try_normalize()
            .unwrap_or_else(|| normal.any_orthonormal_vector())
            * radius
            * std::f32::consts::PI.sqrt()
            * 0.5;
        let b = normal.cross(a);
        let base = positions.len() as u32;
        positions.extend([
            centre - a - b,
            centre + a - b,
            centre + a + b,
            centre - a + b,
        ]);
        triangles.push([base, base + 1, base + 2]);
        triangles.push([base, base + 2, base + 3]);
    }
    (positions, triangles)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::reconstruction::NormalSource;

    #[test]
    fn a_ray_hits_a_surfel_in_its_plane_and_misses_beside_it() {
        let surfels = Reconstruction {
            kind: ReconstructionKind::Surfels,
            positions_m: vec![Vec3::new(0.0, 0.0, 1.0)],
            normals: vec![Vec3::new(0.0, 0.0, -1.0)],
            normal_source: NormalSource::File,
            colors_rgb: None,
            radii_m: Some(vec![0.01]),
            triangles: Vec::new(),
        };
        let picker = SurfacePicker::new(&surfels);
        let hit = picker
            .cast(DVec3::new(0.004, 0.0, 0.0), DVec3::Z)
            .expect("hit");
        assert!((hit.position_m - DVec3::new(0.004, 0.0, 1.0)).length() < 1e-6);
        assert!((hit.normal - DVec3::NEG_Z).length() < 1e-6);
        assert!(picker.cast(DVec3::new(0.02, 0.0, 0.0), DVec3::Z).is_none());
    }
}
