//! The index that window renders draw from: a reconstruction's primitives in clusters
//! along a Morton curve, under a tree of world bounding boxes.

use glam::Vec3;
use rayon::prelude::*;

use super::{NEAR_PLANE_M, Projection, disc_radius_m};
use crate::model::{Reconstruction, ReconstructionKind};

/// Primitives per leaf of a [`ClusterIndex`].
pub(super) const LEAF_SIZE: usize = 8;

/// The level of a [`ClusterIndex`] whose clusters window renders test (256 primitives
/// each): coarse enough that the tests cost little beside the drawing.
pub(super) const WINDOW_LEVEL: usize = 5;

/// A reconstruction's triangles (or surfels) sorted along a Morton curve into a tree of
/// world bounding boxes, built once per reconstruction: runs of `LEAF_SIZE` primitives
/// at the bottom, each level above bounding pairs of the one below, up to one box.
/// Rendering a window skips every cluster of 256 primitives whose box projects outside
/// it, and draws the others nearest first, skipping those hidden by what is drawn
/// already (`occlusion`); rendering a few pixels descends the tree to the leaves that
/// may touch them. The image is the same as without the index.
#[derive(Debug, Clone, PartialEq)]
pub struct ClusterIndex {
    pub(super) order: Vec<u32>,
    /// `levels[0]` are the leaves; `levels[i + 1][j]` bounds `levels[i][2j]` and
    /// `levels[i][2j + 1]`; the last level has one cluster (none when empty).
    pub(super) levels: Vec<Vec<Cluster>>,
    /// Meshes, surroundings only: each window cluster's vertices (see [`ClusterVertices`]).
    pub(super) window_vertices: Option<ClusterVertices>,
    /// Surfel maps and point clouds, indexes of a box only (an object's surroundings,
    /// the scene around it): per entry of `order`, its disc.
    pub(super) window_discs: Option<Vec<Disc>>,
}

/// A surfel's disc, copied in the index's order: a window render reads a cluster's discs
/// from one run of memory instead of from wherever the reconstruction's arrays hold them
/// (the order the file lists them in: for ElasticFusion, the order they were fused in).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Disc {
    /// Centre in the world frame, metres.
    pub(super) centre_m: Vec3,
    /// Unit normal in the world frame.
    pub(super) normal: Vec3,
    /// Radius, metres.
    pub(super) radius_m: f32,
}

/// The vertices of each window cluster's triangles, each listed once per cluster, and each
/// triangle's corners as positions in its cluster's list: a window render moves and
/// projects a vertex once per cluster instead of once per triangle that uses it (a mesh
/// vertex is shared by about six).
#[derive(Debug, Clone, PartialEq)]
pub(super) struct ClusterVertices {
    /// Window cluster `k`'s vertices are `vertices[starts[k]..starts[k + 1]]`.
    pub(super) starts: Vec<u32>,
    /// Vertex ids of the reconstruction.
    pub(super) vertices: Vec<u32>,
    /// Per entry of `order`: its corners in its cluster's vertex list.
    pub(super) corners: Vec<[u16; 3]>,
}

impl ClusterVertices {
    pub(super) fn build(
        reconstruction: &Reconstruction,
        order: &[u32],
        clusters: &[Cluster],
    ) -> Self {
        let per_cluster: Vec<(Vec<u32>, Vec<[u16; 3]>)> = clusters
            .par_iter()
            .map(|cluster| {
                let members = &order[cluster.start as usize..cluster.end as usize];
                let mut vertices: Vec<u32> = members
                    .iter()
                    .flat_map(|&t| reconstruction.triangles[t as usize])
                    .collect();
                vertices.sort_unstable();
                vertices.dedup();
                let corners = members
                    .iter()
                    .map(|&t| {
                        reconstruction.triangles[t as usize].map(|v| {
                            // At most 3 × 256 vertices: a position fits 16 bits.
                            vertices.binary_search(&v).unwrap_or_default() as u16
                        })
                    })
                    .collect();
                (vertices, corners)
            })
            .collect();
        let mut starts = Vec::with_capacity(clusters.len() + 1);
        let mut vertices = Vec::new();
        let mut corners = Vec::with_capacity(order.len());
        starts.push(0);
        for (cluster_vertices, cluster_corners) in per_cluster {
            vertices.extend(cluster_vertices);
            corners.extend(cluster_corners);
            starts.push(vertices.len() as u32);
        }
        Self {
            starts,
            vertices,
            corners,
        }
    }

    /// Window cluster `k`'s vertex ids.
    pub(super) fn of(&self, k: usize) -> &[u32] {
        &self.vertices[self.starts[k] as usize..self.starts[k + 1] as usize]
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Cluster {
    pub(super) min: Vec3,
    pub(super) max: Vec3,
    pub(super) start: u32,
    pub(super) end: u32,
}

/// Spreads the low 10 bits of `v` to every third bit.
pub(super) fn spread_bits(v: u32) -> u32 {
    let mut x = v & 0x3ff;
    x = (x | (x << 16)) & 0x0300_00ff;
    x = (x | (x << 8)) & 0x0300_f00f;
    x = (x | (x << 4)) & 0x030c_30c3;
    (x | (x << 2)) & 0x0924_9249
}

impl ClusterIndex {
    /// Builds the index of a reconstruction.
    #[must_use]
    pub fn new(reconstruction: &Reconstruction) -> Self {
        Self::build(reconstruction, |_, _| true, false)
    }

    /// The index of the primitives whose bounding boxes meet the world box `min..max`:
    /// renders with it show only what lies in (or reaches into) the box.
    #[must_use]
    pub fn within(reconstruction: &Reconstruction, min: Vec3, max: Vec3) -> Self {
        Self::build(
            reconstruction,
            |lo, hi| lo.cmple(max).all() && hi.cmpge(min).all(),
            true,
        )
    }

    /// Primitives the index covers.
    #[must_use]
    pub fn len(&self) -> usize {
        self.order.len()
    }

    /// Whether the index covers no primitive.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.order.is_empty()
    }

    /// The index of the primitives `keep` accepts by their bounding boxes; with
    /// `window_copies`, each window cluster's vertices (meshes) or discs (surfel maps,
    /// point clouds) are listed in cluster order for window renders (the surroundings of
    /// an object, which ICP renders every frame).
    pub(super) fn build(
        reconstruction: &Reconstruction,
        keep: impl Fn(Vec3, Vec3) -> bool + Sync,
        window_copies: bool,
    ) -> Self {
        let radii = reconstruction.radii_m.as_deref();
        let bounds = |i: usize| -> (Vec3, Vec3) {
            if reconstruction.kind == ReconstructionKind::Mesh {
                let [a, b, c] =
                    reconstruction.triangles[i].map(|k| reconstruction.positions_m[k as usize]);
                (a.min(b).min(c), a.max(b).max(c))
            } else {
                let r = Vec3::splat(disc_radius_m(radii, i).max(0.0));
                let p = reconstruction.positions_m[i];
                (p - r, p + r)
            }
        };
        let count = if reconstruction.kind == ReconstructionKind::Mesh {
            reconstruction.triangles.len()
        } else {
            reconstruction.positions_m.len()
        };
        let (lo, hi) = reconstruction
            .bounding_box_m()
            .unwrap_or((Vec3::ZERO, Vec3::ONE));
        let extent = (hi - lo).max(Vec3::splat(1e-6));
        let code = |i: usize| {
            let (a, b) = bounds(i);
            let cell = (((a + b) * 0.5 - lo) / extent * 1023.0)
                .clamp(Vec3::ZERO, Vec3::splat(1023.0))
                .as_uvec3();
            spread_bits(cell.x) | (spread_bits(cell.y) << 1) | (spread_bits(cell.z) << 2)
        };
        // Each key computed once (a sort would compute it per comparison).
        let mut keyed: Vec<(u32, u32)> = (0..count as u32)
            .into_par_iter()
            .with_min_len(8192)
            .filter(|&i| {
                let (a, b) = bounds(i as usize);
                keep(a, b)
            })
            .map(|i| (code(i as usize), i))
            .collect();
        keyed.par_sort_unstable();
        let order: Vec<u32> = keyed.into_iter().map(|(_, i)| i).collect();
        let leaves: Vec<Cluster> = order
            .chunks(LEAF_SIZE)
            .enumerate()
            .map(|(k, members)| {
                let (min, max) = members.iter().fold(
                    (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY)),
                    |(lo, hi), &i| {
                        let (a, b) = bounds(i as usize);
                        (lo.min(a), hi.max(b))
                    },
                );
                let start = (k * LEAF_SIZE) as u32;
                Cluster {
                    min,
                    max,
                    start,
                    end: start + members.len() as u32,
                }
            })
            .collect();
        let mut levels = vec![leaves];
        while levels.last().is_some_and(|l| l.len() > 1) {
            let below = levels.last().map(Vec::as_slice).unwrap_or_default();
            let above = below
                .chunks(2)
                .map(|pair| pair.iter().skip(1).fold(pair[0], |a, b| a.union(b)))
                .collect();
            levels.push(above);
        }
        let mut index = Self {
            order,
            levels,
            window_vertices: None,
            window_discs: None,
        };
        if window_copies && reconstruction.kind == ReconstructionKind::Mesh {
            index.window_vertices = Some(ClusterVertices::build(
                reconstruction,
                &index.order,
                index.window_clusters(),
            ));
        } else if window_copies {
            index.window_discs = Some(
                index
                    .order
                    .par_iter()
                    .with_min_len(8192)
                    .map(|&i| {
                        let i = i as usize;
                        Disc {
                            centre_m: reconstruction.positions_m[i],
                            normal: reconstruction.normals[i],
                            radius_m: disc_radius_m(radii, i),
                        }
                    })
                    .collect(),
            );
        }
        index
    }

    /// The clusters window renders test.
    pub(super) fn window_clusters(&self) -> &[Cluster] {
        let level = WINDOW_LEVEL.min(self.levels.len().saturating_sub(1));
        self.levels.get(level).map_or(&[], Vec::as_slice)
    }

    /// The primitives of `cluster`.
    pub(super) fn members(&self, cluster: &Cluster) -> &[u32] {
        &self.order[cluster.start as usize..cluster.end as usize]
    }
}

impl Cluster {
    /// The box and primitives of two neighbouring clusters together.
    pub(super) fn union(&self, other: &Self) -> Self {
        Self {
            min: self.min.min(other.min),
            max: self.max.max(other.max),
            start: self.start.min(other.start),
            end: self.end.max(other.end),
        }
    }

    /// The box's corner `c` (bit 0: x, bit 1: y, bit 2: z; set = max).
    pub(super) fn corner(&self, c: usize) -> Vec3 {
        Vec3::new(
            if c & 1 == 0 { self.min.x } else { self.max.x },
            if c & 2 == 0 { self.min.y } else { self.max.y },
            if c & 4 == 0 { self.min.z } else { self.max.z },
        )
    }

    /// Where the box may land in `projection`'s coordinates, as `[x0, y0, x1, y1]`
    /// (conservative): `None` when it is wholly behind the near plane. A box that
    /// straddles the near plane is clipped by it: its bounds are those of its corners in
    /// front and of the points where its edges cross the plane.
    pub(super) fn screen_bounds(
        &self,
        rotation: glam::Mat3,
        translation: Vec3,
        projection: &Projection,
    ) -> Option<[f32; 4]> {
        Self::screen_bounds_of(&self.corners_in_camera(rotation, translation), projection)
    }

    /// The box's corners ([`Self::corner`]'s order) moved into the camera frame.
    pub(super) fn corners_in_camera(&self, rotation: glam::Mat3, translation: Vec3) -> [Vec3; 8] {
        std::array::from_fn(|c| rotation * self.corner(c) + translation)
    }

    /// [`Self::screen_bounds`] of a box given by its camera-frame corners.
    pub(super) fn screen_bounds_of(
        corners: &[Vec3; 8],
        projection: &Projection,
    ) -> Option<[f32; 4]> {
        let (mut lo_x, mut hi_x, mut lo_y, mut hi_y) = (f32::MAX, f32::MIN, f32::MAX, f32::MIN);
        let mut add = |q: Vec3| {
            let (x, y) = projection.project(q);
            lo_x = lo_x.min(x);
            hi_x = hi_x.max(x);
            lo_y = lo_y.min(y);
            hi_y = hi_y.max(y);
        };
        let in_front = |q: &Vec3| q.z >= NEAR_PLANE_M;
        let front = corners.iter().filter(|q| in_front(q)).count();
        if front == 0 {
            return None;
        }
        corners.iter().filter(|q| in_front(q)).for_each(|q| add(*q));
        if front < 8 {
            // Edges join corners that differ in one bit.
            for a in 0..8 {
                for bit in [1, 2, 4] {
                    let b = a | bit;
                    let (p, q) = (corners[a], corners[b]);
                    if a != b && in_front(&p) != in_front(&q) {
                        let t = (NEAR_PLANE_M - p.z) / (q.z - p.z);
                        let mut crossing = p + t * (q - p);
                        crossing.z = NEAR_PLANE_M;
                        add(crossing);
                    }
                }
            }
        }
        Some([lo_x, lo_y, hi_x, hi_y])
    }
}

/// Whether screen bounds `[x0, y0, x1, y1]` may touch the pixels of a window whose first
/// pixel is at (`u0`, `v0`) (a pixel's centre is its integer coordinate).
pub(super) fn overlaps(b: [f32; 4], u0: f32, v0: f32, width: u32, height: u32) -> bool {
    b[2] >= u0 - 1.0 && b[0] <= u0 + width as f32 && b[3] >= v0 - 1.0 && b[1] <= v0 + height as f32
}
