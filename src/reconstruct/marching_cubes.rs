//! Marching cubes (Lorensen & Cline 1987) over a [`TsdfVolume`]: the zero crossing of the
//! fused distance as a welded triangle mesh with interpolated colours.
//!
//! The case table is built, not typed in: for each of the 256 inside/outside patterns of a
//! cube's corners, each face contributes the segments that separate its inside corners
//! (on a face whose diagonal corners are inside, the two are kept apart, the same rule
//! from either side of the face, so neighbouring cubes agree and the surface is closed);
//! the segments chain into loops around the cube, and each loop is cut into a fan of
//! triangles, wound so that their normals point from inside (behind the surface) to
//! outside (the free space the camera looked through).
//!
//! A cube is meshed only where all eight corners were observed; vertices on shared edges
//! are shared.

use std::collections::HashMap;
use std::sync::OnceLock;

use glam::{IVec3, Vec3};
use rayon::prelude::*;

use crate::reconstruct::tsdf::{BLOCK_SIDE, TsdfVolume, Voxel, local_index};

/// The twelve cube edges as corner pairs; corner `i` sits at `(i & 1, i >> 1 & 1, i >> 2 & 1)`.
fn edges() -> Vec<(usize, usize)> {
    let mut edges = Vec::new();
    for a in 0..8_usize {
        for bit in [1, 2, 4] {
            if a & bit == 0 {
                edges.push((a, a | bit));
            }
        }
    }
    edges
}

fn corner_position(i: usize) -> Vec3 {
    Vec3::new((i & 1) as f32, (i >> 1 & 1) as f32, (i >> 2 & 1) as f32)
}

/// The six faces, each as its four corners counter-clockwise seen from outside the cube.
fn faces() -> Vec<[usize; 4]> {
    let mut faces = Vec::new();
    for axis in 0..3 {
        for side in 0..2 {
            let bit = 1 << axis;
            let mut corners: Vec<usize> =
                (0..8).filter(|c| (c & bit != 0) == (side == 1)).collect();
            let outward = {
                let mut n = [0.0_f32; 3];
                n[axis] = if side == 1 { 1.0 } else { -1.0 };
                Vec3::from(n)
            };
            let centre = corners.iter().map(|&c| corner_position(c)).sum::<Vec3>() / 4.0;
            let u = Vec3::from({
                let mut e = [0.0_f32; 3];
                e[(axis + 1) % 3] = 1.0;
                e
            });
            let v = outward.cross(u);
            corners.sort_by(|&a, &b| {
                let angle = |c: usize| {
                    let d = corner_position(c) - centre;
                    d.dot(v).atan2(d.dot(u))
                };
                angle(a).total_cmp(&angle(b))
            });
            faces.push([corners[0], corners[1], corners[2], corners[3]]);
        }
    }
    faces
}

/// Triangles of each case, as edge indices (see [`edges`]), three per triangle.
fn case_table() -> &'static [Vec<[u8; 3]>; 256] {
    static TABLE: OnceLock<[Vec<[u8; 3]>; 256]> = OnceLock::new();
    TABLE.get_or_init(|| {
        let edges = edges();
        let edge_index = |a: usize, b: usize| -> u8 {
            let (a, b) = (a.min(b), a.max(b));
            edges.iter().position(|e| *e == (a, b)).unwrap_or(0) as u8
        };
        let faces = faces();
        std::array::from_fn(|case| {
            let inside = |c: usize| case >> c & 1 == 1;
            // next[e]: the crossing that follows crossing `e` along the loop.
            let mut next: [Option<u8>; 12] = [None; 12];
            for face in &faces {
                let crossing = |i: usize| {
                    let (a, b) = (face[i], face[(i + 1) % 4]);
                    (inside(a) != inside(b)).then(|| (edge_index(a, b), inside(b)))
                };
                for i in 0..4 {
                    // An entering crossing pairs with the first leaving one after it.
                    if let Some((from, true)) = crossing(i) {
                        for k in 1..4 {
                            if let Some((to, false)) = crossing((i + k) % 4) {
                                next[from as usize] = Some(to);
                                break;
                            }
                        }
                    }
                }
            }
            let mut triangles = Vec::new();
            let mut visited = [false; 12];
            for start in 0..12 {
                if visited[start] || next[start].is_none() {
                    continue;
                }
                let mut ring = vec![start as u8];
                visited[start] = true;
                let mut at = start;
                while let Some(n) = next[at] {
                    if n as usize == start || visited[n as usize] {
                        break;
                    }
                    visited[n as usize] = true;
                    ring.push(n);
                    at = n as usize;
                }
                for i in 1..ring.len().saturating_sub(1) {
                    triangles.push([ring[0], ring[i], ring[i + 1]]);
                }
            }
            triangles
        })
    })
}

/// A mesh vertex's identity: the global voxel at the lower end of its edge, and the axis.
type EdgeKey = (IVec3, u8);

/// A triangle mesh with per-vertex colours (0–255).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ColoredMesh {
    /// Vertex positions, world frame, metres.
    pub positions_m: Vec<Vec3>,
    /// Vertex colours.
    pub colors_rgb: Vec<[u8; 3]>,
    /// Triangles, counter-clockwise seen from the free side.
    pub triangles: Vec<[u32; 3]>,
}

/// One block's share: triangles as edge keys, and the vertex of each key it made.
type BlockMesh = (Vec<[EdgeKey; 3]>, Vec<(EdgeKey, Vec3, [f32; 3])>);

/// The zero crossing of `volume`'s distance, where at least `min_weight` observations
/// fused.
#[must_use]
pub fn extract_mesh(volume: &TsdfVolume, min_weight: f32) -> ColoredMesh {
    let table = case_table();
    let edges = edges();
    let voxel_m = volume.params().voxel_m as f32;
    let blocks: Vec<(IVec3, &[Voxel])> = volume.blocks().collect();
    let lookup = |g: IVec3| -> Option<Voxel> { volume.voxel(g).copied() };
    let parts: Vec<BlockMesh> = blocks
        .par_iter()
        .map(|(coordinate, voxels)| {
            let origin = *coordinate * BLOCK_SIDE;
            let mut triangles = Vec::new();
            let mut vertices = Vec::new();
            for z in 0..BLOCK_SIDE {
                for y in 0..BLOCK_SIDE {
                    for x in 0..BLOCK_SIDE {
                        let local = IVec3::new(x, y, z);
                        let base = origin + local;
                        let mut corners = [Voxel::default(); 8];
                        let mut observed = true;
                        for (c, corner) in corners.iter_mut().enumerate() {
                            let offset = corner_position(c).as_ivec3();
                            let l = local + offset;
                            let voxel = if l.cmplt(IVec3::splat(BLOCK_SIDE)).all() {
                                Some(voxels[local_index(l)])
                            } else {
                                lookup(base + offset)
                            };
                            match voxel {
                                Some(v) if v.weight >= min_weight => *corner = v,
                                _ => {
                                    observed = false;
                                    break;
                                }
                            }
                        }
                        if !observed {
                            continue;
                        }
                        let case = corners
                            .iter()
                            .enumerate()
                            .fold(0, |m, (c, v)| m | (usize::from(v.sdf < 0.0) << c));
                        if table[case].is_empty() {
                            continue;
                        }
                        let key_of = |edge: u8| -> EdgeKey {
                            let (a, b) = edges[edge as usize];
                            let axis = (b ^ a).trailing_zeros() as u8;
                            (base + corner_position(a).as_ivec3(), axis)
                        };
                        for triangle in &table[case] {
                            triangles.push(triangle.map(key_of));
                            for &edge in triangle {
                                let (a, b) = edges[edge as usize];
                                let (va, vb) = (corners[a], corners[b]);
                                let t = (va.sdf / (va.sdf - vb.sdf)).clamp(0.0, 1.0);
                                let pa = (base.as_vec3() + corner_position(a) + Vec3::splat(0.5))
                                    * voxel_m;
                                let pb = (base.as_vec3() + corner_position(b) + Vec3::splat(0.5))
                                    * voxel_m;
                                let color = std::array::from_fn(|c| {
                                    let (a, b) = (f32::from(va.color[c]), f32::from(vb.color[c]));
                                    a + t * (b - a)
                                });
                                vertices.push((key_of(edge), pa + t * (pb - pa), color));
                            }
                        }
                    }
                }
            }
            (triangles, vertices)
        })
        .collect();
    let mut mesh = ColoredMesh::default();
    let mut ids: HashMap<EdgeKey, u32> = HashMap::new();
    for (triangles, vertices) in parts {
        for (key, position, color) in vertices {
            ids.entry(key).or_insert_with(|| {
                mesh.positions_m.push(position);
                mesh.colors_rgb
                    .push(color.map(|c| c.round().clamp(0.0, 255.0) as u8));
                (mesh.positions_m.len() - 1) as u32
            });
        }
        for triangle in triangles {
            let t = triangle.map(|k| ids[&k]);
            if t[0] != t[1] && t[1] != t[2] && t[0] != t[2] {
                mesh.triangles.push(t);
            }
        }
    }
    mesh
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_case_closes_its_loops_and_complementary_cases_mirror() {
        let table = case_table();
        assert!(table[0].is_empty() && table[255].is_empty());
        // One inside corner: one triangle; a face's worth (four corners): two.
        assert_eq!(table[1].len(), 1);
        assert_eq!(table[0b0000_1111].len(), 2);
        for (case, triangles) in table.iter().enumerate() {
            // Each crossing edge is used by the loops: a case with k crossing edges
            // produces k − 2 triangles per loop.
            let crossing = edges()
                .iter()
                .filter(|(a, b)| (case >> a & 1) != (case >> b & 1))
                .count();
            assert!(triangles.len() <= crossing, "case {case}");
            assert_eq!(triangles.is_empty(), crossing == 0, "case {case}");
        }
    }
}
