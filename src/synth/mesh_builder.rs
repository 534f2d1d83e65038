//! Building coloured triangle meshes from convex parts (boxes, hexahedra, cylinders), each
//! face wound counter-clockwise seen from outside.

use glam::{Mat3, Vec3};

use crate::geometry::normals::vertex_normals_from_faces;
use crate::model::reconstruction::NormalSource;
use crate::model::{Reconstruction, ReconstructionKind};

/// A hexahedron's faces as corner indices (cube order), each listed around its boundary.
const HEXAHEDRON_FACES: [[usize; 4]; 6] = [
    [0, 2, 6, 4],
    [1, 3, 7, 5],
    [0, 1, 5, 4],
    [2, 3, 7, 6],
    [0, 1, 3, 2],
    [4, 5, 7, 6],
];

/// A mesh under construction. Each part gets its own vertices, so normals stay sharp at
/// the parts' edges.
#[derive(Debug, Clone, Default)]
pub struct MeshBuilder {
    positions: Vec<Vec3>,
    colors: Vec<[u8; 3]>,
    triangles: Vec<[u32; 3]>,
}

impl MeshBuilder {
    /// An empty mesh.
    #[must_use]
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds a planar convex polygon, wound so that its normal points away from `inside`.
    fn polygon(&mut self, corners: &[Vec3], inside: Vec3, color: [u8; 3]) {
        if corners.len() < 3 {
            return;
        }
        let centroid = corners.iter().copied().sum::<Vec3>() / corners.len() as f32;
        let normal = (corners[1] - corners[0]).cross(corners[2] - corners[0]);
        let outward = normal.dot(centroid - inside) >= 0.0;
        let base = self.positions.len() as u32;
        self.positions.extend_from_slice(corners);
        self.colors
            .extend(std::iter::repeat_n(color, corners.len()));
        for k in 1..corners.len() as u32 - 1 {
            if outward {
                self.triangles.push([base, base + k, base + k + 1]);
            } else {
                self.triangles.push([base, base + k + 1, base + k]);
            }
        }
    }

    /// Adds a convex hexahedron from its 8 corners in cube order: bit 0 of the index
    /// selects −x/+x, bit 1 −y/+y, bit 2 −z/+z (in the solid's own sense). Each face is split
    /// into `cells × cells` squares so that large faces render and sample evenly.
    pub fn hexahedron(&mut self, corners: [Vec3; 8], color: [u8; 3], cells: usize) {
        let inside = corners.iter().copied().sum::<Vec3>() / 8.0;
        let n = cells.max(1);
        for face in HEXAHEDRON_FACES {
            let [a, b, c, d] = face.map(|i| corners[i]);
            let at = |s: f32, t: f32| {
                let bottom = a + (b - a) * s;
                let top = d + (c - d) * s;
                bottom + (top - bottom) * t
            };
            for i in 0..n {
                for j in 0..n {
                    let (s0, s1) = (i as f32 / n as f32, (i + 1) as f32 / n as f32);
                    let (t0, t1) = (j as f32 / n as f32, (j + 1) as f32 / n as f32);
                    self.polygon(
                        &[at(s0, t0), at(s1, t0), at(s1, t1), at(s0, t1)],
                        inside,
                        color,
                    );
                }
            }
        }
    }

    /// Adds a box with the given centre, half extents and rotation.
    pub fn cuboid(
        &mut self,
        centre: Vec3,
        half_extents: Vec3,
        rotation: Mat3,
        color: [u8; 3],
        cells: usize,
    ) {
        let corners = std::array::from_fn(|i| {
            let sign = Vec3::new(
                if i & 1 == 0 { -1.0 } else { 1.0 },
                if i & 2 == 0 { -1.0 } else { 1.0 },
                if i & 4 == 0 { -1.0 } else { 1.0 },
            );
            centre + rotation * (sign * half_extents)
        });
        self.hexahedron(corners, color, cells);
    }

    /// Adds an axis-aligned box from its lower and upper corners.
    pub fn aligned_box(&mut self, min: Vec3, max: Vec3, color: [u8; 3], cells: usize) {
        self.cuboid(
            (min + max) / 2.0,
            (max - min) / 2.0,
            Mat3::IDENTITY,
            color,
            cells,
        );
    }

    /// Adds a closed cylinder from `bottom` to `top` with `segments` sides. The first
    /// side vertex of each rim lies along `reference` (projected perpendicular to the
    /// axis), so rim points at multiples of 360°/segments from it are vertices. Caps are
    /// fans from their centres, so the centres lie on the surface.
    pub fn cylinder(
        &mut self,
        bottom: Vec3,
        top: Vec3,
        radius: f32,
        segments: usize,
        reference: Vec3,
        color: [u8; 3],
    ) {
        let axis = (top - bottom).normalize_or_zero();
        let u = (reference - axis * reference.dot(axis)).normalize_or_zero();
        let v = axis.cross(u);
        let inside = (bottom + top) / 2.0;
        let rim = |centre: Vec3, k: usize| {
            let angle = std::f32::consts::TAU * k as f32 / segments as f32;
            centre + radius * (u * angle.cos() + v * angle.sin())
        };
        for k in 0..segments {
            let quad = [
                rim(bottom, k),
                rim(bottom, k + 1),
                rim(top, k + 1),
                rim(top, k),
            ];
            self.polygon(&quad, inside, color);
        }
        for centre in [bottom, top] {
            for k in 0..segments {
                self.polygon(&[centre, rim(centre, k), rim(centre, k + 1)], inside, color);
            }
        }
    }

    /// Recolours every vertex added so far by `f(position, colour)` (texture).
    pub fn recolor(&mut self, mut f: impl FnMut(Vec3, [u8; 3]) -> [u8; 3]) {
        for (p, c) in self.positions.iter().zip(self.colors.iter_mut()) {
            *c = f(*p, *c);
        }
    }

    /// Appends another mesh.
    pub fn append(&mut self, other: &Self) {
        let base = self.positions.len() as u32;
        self.positions.extend_from_slice(&other.positions);
        self.colors.extend_from_slice(&other.colors);
        self.triangles
            .extend(other.triangles.iter().map(|t| t.map(|i| i + base)));
    }

    /// Lower and upper corners of the vertices' bounding box.
    #[must_use]
    pub fn bounds(&self) -> (Vec3, Vec3) {
        self.positions.iter().fold(
            (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY)),
            |(lo, hi), p| (lo.min(*p), hi.max(*p)),
        )
    }

    /// Moves every vertex by `f`.
    pub fn transform(&mut self, f: impl Fn(Vec3) -> Vec3) {
        for p in &mut self.positions {
            *p = f(*p);
        }
    }

    /// The finished mesh with area-weighted vertex normals.
    #[must_use]
    pub fn build(&self) -> Reconstruction {
        Reconstruction {
            kind: ReconstructionKind::Mesh,
            normals: vertex_normals_from_faces(&self.positions, &self.triangles),
            positions_m: self.positions.clone(),
            normal_source: NormalSource::ComputedFromFaces,
            colors_rgb: Some(self.colors.clone()),
            radii_m: None,
            triangles: self.triangles.clone(),
        }
    }
}

/// Splits every triangle of a mesh into `n²` on a barycentric grid, interpolating normals
/// and colours: the same surface with `n²` times the triangles.
#[must_use]
pub fn subdivide(mesh: &Reconstruction, n: usize) -> Reconstruction {
    let n = n.max(1);
    let mut positions = Vec::new();
    let mut normals = Vec::new();
    let mut colors = Vec::new();
    let mut triangles = Vec::new();
    let mesh_colors = mesh.colors_rgb.as_deref();
    for triangle in &mesh.triangles {
        let [a, b, c] = triangle.map(|i| i as usize);
        let base = positions.len() as u32;
        // Grid point (i, j) with i + j ≤ n at a + (b − a)·i/n + (c − a)·j/n.
        let index = |i: usize, j: usize| base + (i * (2 * n + 3 - i) / 2 + j) as u32;
        for i in 0..=n {
            for j in 0..=n - i {
                let (s, t) = (i as f32 / n as f32, j as f32 / n as f32);
                let w = [1.0 - s - t, s, t];
                let mix = |v: [Vec3; 3]| v[0] * w[0] + v[1] * w[1] + v[2] * w[2];
                positions.push(mix([
                    mesh.positions_m[a],
                    mesh.positions_m[b],
                    mesh.positions_m[c],
                ]));
                normals.push(
                    mix([mesh.normals[a], mesh.normals[b], mesh.normals[c]]).normalize_or_zero(),
                );
                if let Some(mc) = mesh_colors {
                    let rgb = mix([a, b, c].map(|k| Vec3::from_array(mc[k].map(f32::from))));
                    colors.push(rgb.to_array().map(|v| v.round().clamp(0.0, 255.0) as u8));
                }
            }
        }
        for i in 0..n {
            for j in 0..n - i {
                triangles.push([index(i, j), index(i + 1, j), index(i, j + 1)]);
                if i + j + 1 < n {
                    triangles.push([index(i + 1, j), index(i + 1, j + 1), index(i, j + 1)]);
                }
            }
        }
    }
    Reconstruction {
        kind: ReconstructionKind::Mesh,
        positions_m: positions,
        normals,
        normal_source: mesh.normal_source,
        colors_rgb: mesh_colors.map(|_| colors),
        radii_m: None,
        triangles,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn subdivision_keeps_the_surface_and_its_winding() {
        let mut builder = MeshBuilder::new();
        builder.aligned_box(Vec3::ZERO, Vec3::ONE, [10, 20, 30], 1);
        let mesh = builder.build();
        let fine = subdivide(&mesh, 4);
        assert_eq!(fine.triangles.len(), 16 * mesh.triangles.len());
        let area = |m: &Reconstruction| -> f32 {
            m.triangles
                .iter()
                .map(|t| {
                    let [a, b, c] = t.map(|i| m.positions_m[i as usize]);
                    0.5 * (b - a).cross(c - a).length()
                })
                .sum()
        };
        assert!((area(&fine) - area(&mesh)).abs() < 1e-4);
        for t in &fine.triangles {
            let [a, b, c] = t.map(|i| fine.positions_m[i as usize]);
            assert!(
                (b - a)
                    .cross(c - a)
                    .dot((a + b + c) / 3.0 - Vec3::splat(0.5))
                    > 0.0
            );
        }
    }

    #[test]
    fn every_face_points_away_from_its_part() {
        let mut builder = MeshBuilder::new();
        builder.aligned_box(Vec3::ZERO, Vec3::ONE, [1, 2, 3], 2);
        builder.cylinder(
            Vec3::new(3.0, 0.0, 0.0),
            Vec3::new(3.0, 0.0, 1.0),
            0.5,
            12,
            Vec3::X,
            [0; 3],
        );
        let mesh = builder.build();
        for t in &mesh.triangles {
            let [a, b, c] = t.map(|i| mesh.positions_m[i as usize]);
            let centre = if a.x > 2.0 {
                Vec3::new(3.0, 0.0, 0.5)
            } else {
                Vec3::splat(0.5)
            };
            assert!((b - a).cross(c - a).dot((a + b + c) / 3.0 - centre) > 0.0);
        }
    }
}
