//! CPU z-buffer rendering of a reconstruction: depth along the camera's z axis, and
//! optionally camera-frame normals, colours and the id of the face (or surfel) seen at
//! each pixel, for the whole image or a crop window.
//!
//! Pixel centres are at integer coordinates (FORMATS.md): pixel (u, v) samples the ray
//! through `u = fx·x/z + cx`, `v = fy·y/z + cy` exactly. Triangles are drawn from both sides
//! (the nearest surface wins, as for a ray); each pixel's depth is computed from the
//! triangle's plane, not interpolated, so it equals the ray's hit depth. Surfels are discs:
//! each pixel ray is intersected with the disc's plane and kept within its radius.
//!
//! Triangles are drawn in parallel on rayon's threads into one buffer of atomic
//! (depth, face) minima, so the image is the same whatever the number of threads.

use std::sync::atomic::{AtomicU64, Ordering};

use glam::{DAffine3, Vec3};
use rayon::prelude::*;

use crate::model::reconstruction::NormalSource;
use crate::model::{Intrinsics, Reconstruction, ReconstructionKind};

mod discs;
mod index;
mod occlusion;
mod triangles;

pub use discs::POINT_RADIUS_M;
use discs::{DISC_LANES, disc_radius_m, draw_disc};
pub use index::ClusterIndex;
use index::{Cluster, ClusterVertices, overlaps};
use triangles::{draw_clipped_triangle, draw_triangle, screen_of};

/// Face id of a pixel that sees nothing.
pub const NO_FACE: u32 = u32::MAX;

/// Surfaces nearer than this to the camera are clipped away, metres.
pub const NEAR_PLANE_M: f32 = 0.01;

/// A rectangle of the image: pixels `u0 .. u0 + width`, `v0 .. v0 + height`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PixelWindow {
    /// First column.
    pub u0: u32,
    /// First row.
    pub v0: u32,
    /// Columns.
    pub width: u32,
    /// Rows.
    pub height: u32,
}

impl PixelWindow {
    /// The whole image.
    #[must_use]
    pub fn full(intrinsics: &Intrinsics) -> Self {
        Self {
            u0: 0,
            v0: 0,
            width: intrinsics.width_px,
            height: intrinsics.height_px,
        }
    }

    /// Pixels in the window.
    #[must_use]
    pub fn len(&self) -> usize {
        self.width as usize * self.height as usize
    }

    /// Whether the window has no pixels.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Whether image pixel (u, v) lies in the window.
    #[must_use]
    pub fn contains(&self, u: u32, v: u32) -> bool {
        u >= self.u0 && v >= self.v0 && u < self.u0 + self.width && v < self.v0 + self.height
    }
}

/// Which optional outputs to produce besides depth, and which surfaces to draw.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RenderOutputs {
    /// Unit normals in the camera frame (interpolated vertex normals for meshes).
    pub normals: bool,
    /// Interpolated vertex colours.
    pub colors: bool,
    /// Surfel maps whose normals come from the file (an ElasticFusion map's face the
    /// camera that saw them) draw only the discs that face this camera: the surface a
    /// depth sensor can measure from here, for comparing with measured depth. A disc seen
    /// from behind belongs to a surface seen from its other side, and where it sticks out
    /// past an edge or fills a gap in the near side it shows a depth no sensor measures
    /// there. Meshes, point clouds and surfel maps with fitted normals draw everything.
    pub front_faces_only: bool,
}

/// A rendered view. Buffers are row-major over the window.
#[derive(Debug, Clone, PartialEq)]
pub struct RenderedView {
    /// The part of the image rendered.
    pub window: PixelWindow,
    /// Depth along the camera z axis, metres; 0 where nothing is seen.
    pub depth_m: Vec<f32>,
    /// Triangle (or surfel) index seen at each pixel, [`NO_FACE`] where none.
    pub face_ids: Vec<u32>,
    /// Camera-frame unit normals, when asked for (zero where nothing is seen).
    pub normals: Option<Vec<Vec3>>,
    /// Colours, when asked for and the reconstruction has them.
    pub colors: Option<Vec<[u8; 3]>>,
}

impl RenderedView {
    /// Depth at image pixel (u, v), if inside the window and something is seen there.
    #[must_use]
    pub fn depth_at(&self, u: u32, v: u32) -> Option<f32> {
        let w = self.window;
        if !w.contains(u, v) {
            return None;
        }
        let depth = self.depth_m[((v - w.v0) * w.width + (u - w.u0)) as usize];
        (depth > 0.0).then_some(depth)
    }

    /// The triangle (or surfel) seen at image pixel (u, v), if inside the window and
    /// something is seen there.
    #[must_use]
    pub fn face_at(&self, u: u32, v: u32) -> Option<u32> {
        let w = self.window;
        if !w.contains(u, v) {
            return None;
        }
        let face = *self
            .face_ids
            .get(((v - w.v0) * w.width + (u - w.u0)) as usize)?;
        (face != NO_FACE).then_some(face)
    }
}

/// The camera model in window coordinates, in f32 for the inner loops.
#[derive(Debug, Clone)]
struct Projection {
    fx: f32,
    fy: f32,
    cx: f32,
    cy: f32,
    width: u32,
    height: u32,
    /// [`Self::ray`]'s x at each window column (the discs' inner loop reads it there
    /// instead of dividing per pixel: the same numbers), and at [`DISC_LANES`] − 1
    /// columns past the window, so that a run of lanes may start at any column.
    ray_x: Vec<f32>,
    /// [`Self::ray`]'s y at each window row.
    ray_y: Vec<f32>,
}

impl Projection {
    fn new(intrinsics: &Intrinsics, window: PixelWindow) -> Self {
        let (fx, fy) = (intrinsics.fx_px as f32, intrinsics.fy_px as f32);
        let cx = (intrinsics.cx_px - f64::from(window.u0)) as f32;
        let cy = (intrinsics.cy_px - f64::from(window.v0)) as f32;
        Self {
            fx,
            fy,
            cx,
            cy,
            width: window.width,
            height: window.height,
            ray_x: (0..window.width + DISC_LANES as u32 - 1)
                .map(|x| (x as f32 - cx) / fx)
                .collect(),
            ray_y: (0..window.height).map(|y| (y as f32 - cy) / fy).collect(),
        }
    }

    fn project(&self, p: Vec3) -> (f32, f32) {
        (self.fx * p.x / p.z + self.cx, self.fy * p.y / p.z + self.cy)
    }

    /// The camera-frame ray with z = 1 through window pixel (x, y).
    fn ray(&self, x: f32, y: f32) -> Vec3 {
        Vec3::new((x - self.cx) / self.fx, (y - self.cy) / self.fy, 1.0)
    }
}

/// The nearest surface seen at each pixel, shared by all workers: depth bits in the high
/// half, face id in the low half. Positive f32 depths order like their bit patterns, so an
/// atomic minimum keeps the nearest surface, ties going to the lower face id, whatever the
/// order the workers arrive in: the result does not depend on the thread count.
struct NearestBuffer<'a> {
    packed: &'a [AtomicU64],
}

const EMPTY_PIXEL: u64 = u64::MAX;

impl NearestBuffer<'_> {
    fn offer(&self, index: usize, depth_m: f32, face: u32) {
        self.offer_packed(
            index,
            (u64::from(depth_m.to_bits()) << 32) | u64::from(face),
        );
    }

    /// [`Self::offer`] of a packed depth and face; [`EMPTY_PIXEL`] offers nothing.
    #[inline]
    fn offer_packed(&self, index: usize, candidate: u64) {
        let slot = &self.packed[index];
        if candidate < slot.load(Ordering::Relaxed) {
            slot.fetch_min(candidate, Ordering::Relaxed);
        }
    }
}

/// Long-lived scratch memory for rendering many frames without reallocating.
#[derive(Debug, Default)]
pub struct Renderer {
    packed: Vec<AtomicU64>,
    positions_in_camera: Vec<Vec3>,
    /// Window coordinates of each vertex (meaningless behind the near plane).
    projected: Vec<[f32; 2]>,
}

impl Renderer {
    /// A renderer with no scratch memory yet.
    #[must_use]
    pub fn new() -> Self {
        Self::default()
    }

    /// Renders `reconstruction` seen from `camera_from_world` with `intrinsics`, over
    /// `window`.
    pub fn render(
        &mut self,
        reconstruction: &Reconstruction,
        intrinsics: &Intrinsics,
        camera_from_world: &DAffine3,
        window: PixelWindow,
        outputs: RenderOutputs,
    ) -> RenderedView {
        let mut view = RenderedView {
            window,
            depth_m: Vec::new(),
            face_ids: Vec::new(),
            normals: None,
            colors: None,
        };
        self.render_into(
            reconstruction,
            intrinsics,
            camera_from_world,
            outputs,
            &mut view,
        );
        view
    }

    /// Like [`Renderer::render`], into `view`'s window, reusing its buffers.
    pub fn render_into(
        &mut self,
        reconstruction: &Reconstruction,
        intrinsics: &Intrinsics,
        camera_from_world: &DAffine3,
        outputs: RenderOutputs,
        view: &mut RenderedView,
    ) {
        self.draw(
            reconstruction,
            None,
            intrinsics,
            camera_from_world,
            outputs,
            view,
        );
    }

    /// Like [`Renderer::render_into`], skipping the clusters of `index` that fall outside
    /// the view's window: the way to render small windows of large reconstructions.
    pub fn render_indexed_into(
        &mut self,
        reconstruction: &Reconstruction,
        index: &ClusterIndex,
        intrinsics: &Intrinsics,
        camera_from_world: &DAffine3,
        outputs: RenderOutputs,
        view: &mut RenderedView,
    ) {
        self.draw(
            reconstruction,
            Some(index),
            intrinsics,
            camera_from_world,
            outputs,
            view,
        );
    }

    fn draw(
        &mut self,
        reconstruction: &Reconstruction,
        index: Option<&ClusterIndex>,
        intrinsics: &Intrinsics,
        camera_from_world: &DAffine3,
        outputs: RenderOutputs,
        view: &mut RenderedView,
    ) {
        let window = view.window;
        let projection = Projection::new(intrinsics, window);
        let rotation = camera_from_world.matrix3.as_mat3();
        let translation = camera_from_world.translation.as_vec3();
        self.positions_in_camera.clear();
        self.projected.clear();
        let positions = if index.is_some() {
            &[][..]
        } else {
            &reconstruction.positions_m[..]
        };
        positions
            .par_iter()
            .with_min_len(8192)
            .map(|p| rotation * *p + translation)
            .collect_into_vec(&mut self.positions_in_camera);
        let positions_in_camera = &self.positions_in_camera;
        positions_in_camera
            .par_iter()
            .with_min_len(8192)
            .map(|p| {
                let (x, y) = projection.project(*p);
                [x, y]
            })
            .collect_into_vec(&mut self.projected);
        let projected = &self.projected;
        if self.packed.len() < window.len() {
            self.packed
                .resize_with(window.len(), || AtomicU64::new(EMPTY_PIXEL));
        }
        let packed = &self.packed[..window.len()];
        packed
            .par_iter()
            .with_min_len(8192)
            .for_each(|p| p.store(EMPTY_PIXEL, Ordering::Relaxed));
        let nearest = NearestBuffer { packed };
        let discs = Discs {
            radii_m: reconstruction.radii_m.as_deref(),
            front_only: outputs.front_faces_only
                && reconstruction.kind == ReconstructionKind::Surfels
                && reconstruction.normal_source == NormalSource::File,
        };
        if let Some((index, cluster_vertices)) =
            index.and_then(|i| Some((i, i.window_vertices.as_ref()?)))
        {
            draw_mesh_clusters(
                reconstruction,
                index,
                cluster_vertices,
                rotation,
                translation,
                &projection,
                &nearest,
            );
        } else if let Some(index) = index {
            draw_disc_clusters(
                reconstruction,
                index,
                discs,
                rotation,
                translation,
                &projection,
                &nearest,
            );
        } else {
            match reconstruction.kind {
                ReconstructionKind::Mesh => {
                    reconstruction
                        .triangles
                        .par_iter()
                        .enumerate()
                        .with_min_len(4096)
                        .for_each(|(face, indices)| {
                            let corners = indices.map(|i| positions_in_camera[i as usize]);
                            if corners.iter().all(|p| p.z >= NEAR_PLANE_M) {
                                let screen = indices.map(|i| projected[i as usize]);
                                draw_clipped_triangle(
                                    &projection,
                                    &nearest,
                                    corners,
                                    screen,
                                    face as u32,
                                );
                            } else {
                                draw_triangle(&projection, &nearest, corners, face as u32);
                            }
                        });
                }
                ReconstructionKind::Surfels | ReconstructionKind::PointCloud => {
                    positions_in_camera
                        .par_iter()
                        .enumerate()
                        .with_min_len(4096)
                        .for_each(|(index, centre)| {
                            let normal = rotation * reconstruction.normals[index];
                            discs.draw(&projection, &nearest, *centre, normal, index as u32);
                        });
                }
            }
        }
        packed
            .par_iter()
            .with_min_len(8192)
            .map(|p| unpack(p.load(Ordering::Relaxed)))
            .unzip_into_vecs(&mut view.depth_m, &mut view.face_ids);
        view.normals = None;
        view.colors = None;
        if outputs.normals || outputs.colors {
            shade(
                reconstruction,
                &projection,
                rotation,
                translation,
                outputs,
                view,
            );
        }
    }
}

/// Draws the discs of `index`'s window clusters that may be seen (surfel maps and point
/// clouds), from the index's copies in cluster order where it has them.
fn draw_disc_clusters(
    reconstruction: &Reconstruction,
    index: &ClusterIndex,
    discs: Discs<'_>,
    rotation: glam::Mat3,
    translation: Vec3,
    projection: &Projection,
    nearest: &NearestBuffer<'_>,
) {
    let to_camera = |p: Vec3| rotation * p + translation;
    occlusion::draw_nearest_first(
        index.window_clusters(),
        rotation,
        translation,
        projection,
        nearest,
        || (),
        |(), _, cluster| {
            let range = cluster.start as usize..cluster.end as usize;
            if let Some(copies) = &index.window_discs {
                for (disc, &id) in copies[range.clone()].iter().zip(&index.order[range]) {
                    discs.draw_disc(
                        projection,
                        nearest,
                        to_camera(disc.centre_m),
                        rotation * disc.normal,
                        disc.radius_m,
                        id,
                    );
                }
            } else {
                draw_primitives(
                    reconstruction,
                    discs,
                    index.members(cluster).iter().copied(),
                    rotation,
                    &to_camera,
                    projection,
                    nearest,
                );
            }
        },
    );
}

/// Draws the triangles of `index`'s window clusters that may be seen, each cluster's
/// vertices moved into the camera frame and projected once ([`ClusterVertices`]).
fn draw_mesh_clusters(
    reconstruction: &Reconstruction,
    index: &ClusterIndex,
    cluster_vertices: &ClusterVertices,
    rotation: glam::Mat3,
    translation: Vec3,
    projection: &Projection,
    nearest: &NearestBuffer<'_>,
) {
    let positions = &reconstruction.positions_m;
    occlusion::draw_nearest_first(
        index.window_clusters(),
        rotation,
        translation,
        projection,
        nearest,
        || (Vec::new(), Vec::new()),
        |(in_camera, screen), k, cluster| {
            in_camera.clear();
            screen.clear();
            for &v in cluster_vertices.of(k) {
                let p = rotation * positions[v as usize] + translation;
                in_camera.push(p);
                screen.push(screen_of(projection, p));
            }
            let range = cluster.start as usize..cluster.end as usize;
            for (&face, corners) in index.order[range.clone()]
                .iter()
                .zip(&cluster_vertices.corners[range])
            {
                let at = corners.map(|c| in_camera[c as usize]);
                if at.iter().all(|p| p.z >= NEAR_PLANE_M) {
                    let pixels = corners.map(|c| screen[c as usize]);
                    draw_clipped_triangle(projection, nearest, at, pixels, face);
                } else {
                    draw_triangle(projection, nearest, at, face);
                }
            }
        },
    );
}

/// How the discs of a surfel map or point cloud are drawn.
#[derive(Debug, Clone, Copy)]
struct Discs<'a> {
    /// Each surfel's radius, metres; `None`: points of [`POINT_RADIUS_M`].
    radii_m: Option<&'a [f32]>,
    /// Only the discs that face the camera ([`RenderOutputs::front_faces_only`]).
    front_only: bool,
}

impl Discs<'_> {
    /// Draws disc `index`, its centre and normal in the camera frame.
    #[inline]
    fn draw(
        &self,
        projection: &Projection,
        buffers: &NearestBuffer<'_>,
        centre: Vec3,
        normal: Vec3,
        index: u32,
    ) {
        let radius = disc_radius_m(self.radii_m, index as usize);
        self.draw_disc(projection, buffers, centre, normal, radius, index);
    }

    /// Draws a disc of `radius` with id `index`, its centre and normal in the camera
    /// frame, unless it is left out as seen from behind.
    #[inline]
    fn draw_disc(
        &self,
        projection: &Projection,
        buffers: &NearestBuffer<'_>,
        centre: Vec3,
        normal: Vec3,
        radius: f32,
        index: u32,
    ) {
        // Seen from behind when the camera (the origin) lies behind the disc's plane.
        if self.front_only && normal.dot(centre) > 0.0 {
            return;
        }
        draw_disc(projection, buffers, centre, normal, radius, index);
    }
}

/// Draws each of `primitives` of `reconstruction` with [`draw_primitive`].
fn draw_primitives(
    reconstruction: &Reconstruction,
    discs: Discs<'_>,
    primitives: impl IntoIterator<Item = u32>,
    rotation: glam::Mat3,
    to_camera: &impl Fn(Vec3) -> Vec3,
    projection: &Projection,
    nearest: &NearestBuffer<'_>,
) {
    for primitive in primitives {
        draw_primitive(
            reconstruction,
            discs,
            primitive,
            rotation,
            to_camera,
            projection,
            nearest,
        );
    }
}

/// Draws one triangle (meshes) or disc (surfels, points) of `reconstruction`.
fn draw_primitive(
    reconstruction: &Reconstruction,
    discs: Discs<'_>,
    primitive: u32,
    rotation: glam::Mat3,
    to_camera: &impl Fn(Vec3) -> Vec3,
    projection: &Projection,
    nearest: &NearestBuffer<'_>,
) {
    if reconstruction.kind == ReconstructionKind::Mesh {
        let corners = reconstruction.triangles[primitive as usize]
            .map(|i| to_camera(reconstruction.positions_m[i as usize]));
        draw_triangle(projection, nearest, corners, primitive);
    } else {
        let i = primitive as usize;
        discs.draw(
            projection,
            nearest,
            to_camera(reconstruction.positions_m[i]),
            rotation * reconstruction.normals[i],
            primitive,
        );
    }
}

/// Depth rendered over some pixels of the image, looked up by image pixel.
pub trait RenderedDepth {
    /// Depth at image pixel (u, v), if rendered there and something is seen.
    fn depth_at(&self, u: u32, v: u32) -> Option<f32>;
    /// The triangle (or surfel) seen at image pixel (u, v), if any.
    fn face_at(&self, u: u32, v: u32) -> Option<u32>;
}

impl RenderedDepth for RenderedView {
    fn depth_at(&self, u: u32, v: u32) -> Option<f32> {
        RenderedView::depth_at(self, u, v)
    }

    fn face_at(&self, u: u32, v: u32) -> Option<u32> {
        RenderedView::face_at(self, u, v)
    }
}

/// Small rendered windows, such as the 2×2 pixels around each keypoint
/// ([`Renderer::render_tiles_indexed`]).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RenderedTiles {
    /// The windows, depth and face ids only.
    pub tiles: Vec<RenderedView>,
}

impl RenderedDepth for RenderedTiles {
    fn depth_at(&self, u: u32, v: u32) -> Option<f32> {
        self.tiles
            .iter()
            .find(|t| t.window.contains(u, v))
            .and_then(|t| t.depth_at(u, v))
    }

    fn face_at(&self, u: u32, v: u32) -> Option<u32> {
        self.tiles
            .iter()
            .find(|t| t.window.contains(u, v))
            .and_then(|t| t.face_at(u, v))
    }
}

impl Renderer {
    /// Renders depth and face ids over each of `tiles` (small windows), descending
    /// `index`'s tree to the leaves whose boxes may touch them: each pixel equals a render
    /// of the whole image there. This is what the visibility tests need (2×2 pixels per
    /// keypoint) at a small fraction of the cost of the window around all keypoints.
    pub fn render_tiles_indexed(
        &mut self,
        reconstruction: &Reconstruction,
        index: &ClusterIndex,
        intrinsics: &Intrinsics,
        camera_from_world: &DAffine3,
        tiles: &[PixelWindow],
    ) -> RenderedTiles {
        let rotation = camera_from_world.matrix3.as_mat3();
        let translation = camera_from_world.translation.as_vec3();
        let to_camera = |p: Vec3| rotation * p + translation;
        // Visibility: a surface occludes from either side.
        let discs = Discs {
            radii_m: reconstruction.radii_m.as_deref(),
            front_only: false,
        };
        let full = Projection::new(intrinsics, PixelWindow::full(intrinsics));
        let projections: Vec<Projection> = tiles
            .iter()
            .map(|t| Projection::new(intrinsics, *t))
            .collect();
        let mut offsets = Vec::with_capacity(tiles.len() + 1);
        offsets.push(0);
        for t in tiles {
            offsets.push(offsets.last().copied().unwrap_or(0) + t.len());
        }
        let total = offsets.last().copied().unwrap_or(0);
        if self.packed.len() < total {
            self.packed
                .resize_with(total, || AtomicU64::new(EMPTY_PIXEL));
        }
        for p in &self.packed[..total] {
            p.store(EMPTY_PIXEL, Ordering::Relaxed);
        }
        let Some(union) = tiles.iter().copied().reduce(|a, b| {
            let (u0, v0) = (a.u0.min(b.u0), a.v0.min(b.v0));
            let u1 = (a.u0 + a.width).max(b.u0 + b.width);
            let v1 = (a.v0 + a.height).max(b.v0 + b.height);
            PixelWindow {
                u0,
                v0,
                width: u1 - u0,
                height: v1 - v0,
            }
        }) else {
            return RenderedTiles::default();
        };
        let touches =
            |b: [f32; 4], w: &PixelWindow| overlaps(b, w.u0 as f32, w.v0 as f32, w.width, w.height);
        // Descend the tree once for up to 64 tiles, carrying which tiles a box may touch.
        let top = index.levels.len().saturating_sub(1);
        let mut stack = Vec::new();
        for (chunk, group) in tiles.chunks(64).enumerate() {
            stack.push((top, 0_usize, u64::MAX >> (64 - group.len())));
            while let Some((level, j, mask)) = stack.pop() {
                let Some(cluster) = index.levels[level].get(j) else {
                    continue;
                };
                let Some(bounds) = cluster.screen_bounds(rotation, translation, &full) else {
                    continue;
                };
                if !touches(bounds, &union) {
                    continue;
                }
                let touched = (0..group.len())
                    .filter(|&t| mask & (1 << t) != 0 && touches(bounds, &group[t]))
                    .fold(0_u64, |m, t| m | (1 << t));
                if touched == 0 {
                    continue;
                }
                if level > 0 {
                    stack.push((level - 1, 2 * j, touched));
                    stack.push((level - 1, 2 * j + 1, touched));
                    continue;
                }
                for t in (0..group.len()).filter(|&t| touched & (1 << t) != 0) {
                    let t = chunk * 64 + t;
                    let nearest = NearestBuffer {
                        packed: &self.packed[offsets[t]..offsets[t + 1]],
                    };
                    draw_primitives(
                        reconstruction,
                        discs,
                        index.members(cluster).iter().copied(),
                        rotation,
                        &to_camera,
                        &projections[t],
                        &nearest,
                    );
                }
            }
        }
        let tiles = tiles
            .iter()
            .enumerate()
            .map(|(t, &window)| {
                let (depth_m, face_ids) = self.packed[offsets[t]..offsets[t + 1]]
                    .iter()
                    .map(|p| unpack(p.load(Ordering::Relaxed)))
                    .unzip();
                RenderedView {
                    window,
                    depth_m,
                    face_ids,
                    normals: None,
                    colors: None,
                }
            })
            .collect();
        RenderedTiles { tiles }
    }
}

/// A pixel of the nearest-surface buffer as (depth, face); (0, [`NO_FACE`]) when empty.
fn unpack(value: u64) -> (f32, u32) {
    if value == EMPTY_PIXEL {
        (0.0, NO_FACE)
    } else {
        (f32::from_bits((value >> 32) as u32), value as u32)
    }
}

/// Renders with a one-off [`Renderer`]; use a long-lived one for many frames.
#[must_use]
pub fn render(
    reconstruction: &Reconstruction,
    intrinsics: &Intrinsics,
    camera_from_world: &DAffine3,
    window: PixelWindow,
    outputs: RenderOutputs,
) -> RenderedView {
    Renderer::new().render(
        reconstruction,
        intrinsics,
        camera_from_world,
        window,
        outputs,
    )
}

/// Fills normals and colours from the face seen at each pixel.
fn shade(
    reconstruction: &Reconstruction,
    projection: &Projection,
    rotation: glam::Mat3,
    translation: Vec3,
    outputs: RenderOutputs,
    view: &mut RenderedView,
) {
    let width = view.window.width as usize;
    let colors = reconstruction
        .colors_rgb
        .as_deref()
        .filter(|_| outputs.colors);
    let shaded: Vec<(Vec3, [u8; 3])> = (0..view.depth_m.len())
        .into_par_iter()
        .with_min_len(2048)
        .map(|i| {
            let face = view.face_ids[i];
            if face == NO_FACE {
                return (Vec3::ZERO, [0; 3]);
            }
            let face = face as usize;
            if reconstruction.kind != ReconstructionKind::Mesh {
                return (
                    rotation * reconstruction.normals[face],
                    colors.map_or([0; 3], |c| c[face]),
                );
            }
            let point = projection.ray((i % width) as f32, (i / width) as f32) * view.depth_m[i];
            let corners = reconstruction.triangles[face];
            let weights = barycentric(
                point,
                corners.map(|k| rotation * reconstruction.positions_m[k as usize] + translation),
            );
            let normal = corners
                .iter()
                .zip(weights)
                .fold(Vec3::ZERO, |sum, (&k, w)| {
                    sum + w * reconstruction.normals[k as usize]
                });
            let color = colors.map_or([0; 3], |c| {
                let mut rgb = [0.0f32; 3];
                for (&k, w) in corners.iter().zip(weights) {
                    for (channel, value) in rgb.iter_mut().zip(c[k as usize]) {
                        *channel += w * f32::from(value);
                    }
                }
                rgb.map(|v| v.round().clamp(0.0, 255.0) as u8)
            });
            ((rotation * normal).normalize_or_zero(), color)
        })
        .collect();
    if outputs.normals {
        view.normals = Some(shaded.iter().map(|s| s.0).collect());
    }
    if colors.is_some() {
        view.colors = Some(shaded.iter().map(|s| s.1).collect());
    }
}

/// Barycentric weights of `point` (on the triangle's plane) with respect to its corners,
/// clamped to the triangle.
fn barycentric(point: Vec3, [a, b, c]: [Vec3; 3]) -> [f32; 3] {
    let normal = (b - a).cross(c - a);
    let area = normal.length_squared();
    if area <= 0.0 {
        return [1.0, 0.0, 0.0];
    }
    let wa = (c - b).cross(point - b).dot(normal) / area;
    let wb = (a - c).cross(point - c).dot(normal) / area;
    let (wa, wb) = (wa.clamp(0.0, 1.0), wb.clamp(0.0, 1.0));
    let wc = (1.0 - wa - wb).max(0.0);
    let sum = wa + wb + wc;
    [wa / sum, wb / sum, wc / sum]
}
