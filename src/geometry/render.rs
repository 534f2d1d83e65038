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

mod occlusion;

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

/// Primitives per leaf of a [`ClusterIndex`].
const LEAF_SIZE: usize = 8;

/// The level of a [`ClusterIndex`] whose clusters window renders test (256 primitives
/// each): coarse enough that the tests cost little beside the drawing.
const WINDOW_LEVEL: usize = 5;

/// A reconstruction's triangles (or surfels) sorted along a Morton curve into a tree of
/// world bounding boxes, built once per reconstruction: runs of `LEAF_SIZE` primitives
/// at the bottom, each level above bounding pairs of the one below, up to one box.
/// Rendering a window skips every cluster of 256 primitives whose box projects outside
/// it, and draws the others nearest first, skipping those hidden by what is drawn
/// already (`occlusion`); rendering a few pixels descends the tree to the leaves that
/// may touch them. The image is the same as without the index.
#[derive(Debug, Clone, PartialEq)]
pub struct ClusterIndex {
    order: Vec<u32>,
    /// `levels[0]` are the leaves; `levels[i + 1][j]` bounds `levels[i][2j]` and
    /// `levels[i][2j + 1]`; the last level has one cluster (none when empty).
    levels: Vec<Vec<Cluster>>,
    /// Meshes, surroundings only: each window cluster's vertices (see [`ClusterVertices`]).
    window_vertices: Option<ClusterVertices>,
    /// Surfel maps and point clouds, indexes of a box only (an object's surroundings,
    /// the scene around it): per entry of `order`, its disc.
    window_discs: Option<Vec<Disc>>,
}

/// A surfel's disc, copied in the index's order: a window render reads a cluster's discs
/// from one run of memory instead of from wherever the reconstruction's arrays hold them
/// (the order the file lists them in: for ElasticFusion, the order they were fused in).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Disc {
    /// Centre in the world frame, metres.
    centre_m: Vec3,
    /// Unit normal in the world frame.
    normal: Vec3,
    /// Radius, metres.
    radius_m: f32,
}

/// The vertices of each window cluster's triangles, each listed once per cluster, and each
/// triangle's corners as positions in its cluster's list: a window render moves and
/// projects a vertex once per cluster instead of once per triangle that uses it (a mesh
/// vertex is shared by about six).
#[derive(Debug, Clone, PartialEq)]
struct ClusterVertices {
    /// Window cluster `k`'s vertices are `vertices[starts[k]..starts[k + 1]]`.
    starts: Vec<u32>,
    /// Vertex ids of the reconstruction.
    vertices: Vec<u32>,
    /// Per entry of `order`: its corners in its cluster's vertex list.
    corners: Vec<[u16; 3]>,
}

impl ClusterVertices {
    fn build(reconstruction: &Reconstruction, order: &[u32], clusters: &[Cluster]) -> Self {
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
    fn of(&self, k: usize) -> &[u32] {
        &self.vertices[self.starts[k] as usize..self.starts[k + 1] as usize]
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Cluster {
    min: Vec3,
    max: Vec3,
    start: u32,
    end: u32,
}

/// Spreads the low 10 bits of `v` to every third bit.
fn spread_bits(v: u32) -> u32 {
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
    fn build(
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
    fn window_clusters(&self) -> &[Cluster] {
        let level = WINDOW_LEVEL.min(self.levels.len().saturating_sub(1));
        self.levels.get(level).map_or(&[], Vec::as_slice)
    }

    /// The primitives of `cluster`.
    fn members(&self, cluster: &Cluster) -> &[u32] {
        &self.order[cluster.start as usize..cluster.end as usize]
    }
}

impl Cluster {
    /// The box and primitives of two neighbouring clusters together.
    fn union(&self, other: &Self) -> Self {
        Self {
            min: self.min.min(other.min),
            max: self.max.max(other.max),
            start: self.start.min(other.start),
            end: self.end.max(other.end),
        }
    }

    /// The box's corner `c` (bit 0: x, bit 1: y, bit 2: z; set = max).
    fn corner(&self, c: usize) -> Vec3 {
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
    fn screen_bounds(
        &self,
        rotation: glam::Mat3,
        translation: Vec3,
        projection: &Projection,
    ) -> Option<[f32; 4]> {
        Self::screen_bounds_of(&self.corners_in_camera(rotation, translation), projection)
    }

    /// The box's corners ([`Self::corner`]'s order) moved into the camera frame.
    fn corners_in_camera(&self, rotation: glam::Mat3, translation: Vec3) -> [Vec3; 8] {
        std::array::from_fn(|c| rotation * self.corner(c) + translation)
    }

    /// [`Self::screen_bounds`] of a box given by its camera-frame corners.
    fn screen_bounds_of(corners: &[Vec3; 8], projection: &Projection) -> Option<[f32; 4]> {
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
fn overlaps(b: [f32; 4], u0: f32, v0: f32, width: u32, height: u32) -> bool {
    b[2] >= u0 - 1.0 && b[0] <= u0 + width as f32 && b[3] >= v0 - 1.0 && b[1] <= v0 + height as f32
}

/// Disc radius given to the points of a bare point cloud, metres.
pub const POINT_RADIUS_M: f32 = 0.002;

/// The radius disc `i` is drawn with, metres: its surfel's (`radii`, a surfel map's), or
/// [`POINT_RADIUS_M`] for a bare point cloud.
fn disc_radius_m(radii: Option<&[f32]>, i: usize) -> f32 {
    radii.map_or(POINT_RADIUS_M, |r| r[i])
}

/// Draws one triangle, clipping it against the near plane first when needed.
fn draw_triangle(
    projection: &Projection,
    buffers: &NearestBuffer<'_>,
    corners: [Vec3; 3],
    face: u32,
) {
    let inside = corners.iter().filter(|p| p.z >= NEAR_PLANE_M).count();
    match inside {
        0 => {}
        3 => draw_clipped_triangle(
            projection,
            buffers,
            corners,
            corners.map(|p| screen_of(projection, p)),
            face,
        ),
        _ => {
            // Sutherland–Hodgman against z = near: at most a quad, drawn as two triangles.
            let mut polygon: Vec<Vec3> = Vec::with_capacity(4);
            for i in 0..3 {
                let (p, q) = (corners[i], corners[(i + 1) % 3]);
                let (p_in, q_in) = (p.z >= NEAR_PLANE_M, q.z >= NEAR_PLANE_M);
                if p_in {
                    polygon.push(p);
                }
                if p_in != q_in {
                    let t = (NEAR_PLANE_M - p.z) / (q.z - p.z);
                    let mut crossing = p + t * (q - p);
                    crossing.z = NEAR_PLANE_M;
                    polygon.push(crossing);
                }
            }
            for k in 1..polygon.len().saturating_sub(1) {
                let corners = [polygon[0], polygon[k], polygon[k + 1]];
                draw_clipped_triangle(
                    projection,
                    buffers,
                    corners,
                    corners.map(|p| screen_of(projection, p)),
                    face,
                );
            }
        }
    }
}

fn screen_of(projection: &Projection, p: Vec3) -> [f32; 2] {
    let (x, y) = projection.project(p);
    [x, y]
}

/// Sub-pixel steps per pixel of the rasteriser's fixed-point window coordinates.
const SUBPIXEL_STEPS: f32 = 65536.0;

/// Rows of a triangle's box narrower than this many pixels are scanned pixel by pixel;
/// wider ones find where each edge crosses them by division.
const NARROW_ROW_PX: i64 = 8;

/// Triangles with window coordinates beyond this many pixels from the origin are drawn
/// in floating point instead (products of fixed-point coordinate differences must fit
/// 63 bits).
const FIXED_POINT_LIMIT_PX: f32 = 8192.0;

/// Draws a triangle entirely in front of the near plane, given its camera-frame corners
/// and their window coordinates: a pixel is covered when its centre lies inside or on the
/// triangle, decided exactly on window coordinates in 1/65536 pixel (so triangles
/// that share an edge leave no gap between them), and gets the depth of the triangle's
/// plane along its ray.
fn draw_clipped_triangle(
    projection: &Projection,
    buffers: &NearestBuffer<'_>,
    [a, b, c]: [Vec3; 3],
    screen: [[f32; 2]; 3],
    face: u32,
) {
    let Some(setup) = TriangleSetup::new(projection, [a, b, c], screen) else {
        return;
    };
    if screen
        .iter()
        .flatten()
        .any(|v| v.is_nan() || v.abs() >= FIXED_POINT_LIMIT_PX)
    {
        draw_float_triangle(projection, buffers, &setup, screen, face);
        return;
    }
    let fixed = screen.map(|[x, y]| {
        [
            // Exact for |x| of 128 px or more (an f32's last bit there is 1/65536 px),
            // truncated below; the same for every triangle that uses the vertex.
            (x * SUBPIXEL_STEPS) as i64,
            (y * SUBPIXEL_STEPS) as i64,
        ]
    });
    let Some(edges) = EdgeFunctions::new(fixed) else {
        return; // No area at this resolution.
    };
    let width = projection.width as usize;
    let [x0, x1, y0, y1] = setup.box_px;
    for y in y0..=y1 {
        let Some((lo, hi)) = edges.row_span(y, x0, x1) else {
            continue;
        };
        let row = y as usize * width;
        for x in lo..=hi {
            setup.offer(buffers, row, x, y, face);
        }
    }
}

/// What both rasterisers need of a triangle in front of the near plane: the pixels of
/// the window its box covers, and 1/z over them.
struct TriangleSetup {
    /// First and last pixel columns and rows, `[x0, x1, y0, y1]`.
    box_px: [i64; 4],
    /// 1/z = `p·x + q·y + r` at pixel (x, y): `[p, q, r]`.
    inverse_depth: [f32; 3],
}

impl TriangleSetup {
    /// `None` when the triangle's box misses the window or the triangle is seen edge-on.
    fn new(
        projection: &Projection,
        [a, b, c]: [Vec3; 3],
        [[ax, ay], [bx, by], [cx, cy]]: [[f32; 2]; 3],
    ) -> Option<Self> {
        let min_x = ceil(ax.min(bx).min(cx)).max(0.0);
        let max_x = floor(ax.max(bx).max(cx)).min(projection.width as f32 - 1.0);
        let min_y = ceil(ay.min(by).min(cy)).max(0.0);
        let max_y = floor(ay.max(by).max(cy)).min(projection.height as f32 - 1.0);
        if !(min_x <= max_x && min_y <= max_y) {
            return None;
        }
        // The plane n·X = d in the camera frame gives 1/z affine in the pixel coordinates.
        let normal = (b - a).cross(c - a);
        let plane_offset = normal.dot(a);
        if plane_offset.abs() < 1e-20 {
            return None; // Seen edge-on from the camera centre.
        }
        let inverse_offset = 1.0 / plane_offset;
        let (nx, ny) = (normal.x / projection.fx, normal.y / projection.fy);
        Some(Self {
            box_px: [min_x as i64, max_x as i64, min_y as i64, max_y as i64],
            inverse_depth: [
                nx * inverse_offset,
                ny * inverse_offset,
                (normal.z - nx * projection.cx - ny * projection.cy) * inverse_offset,
            ],
        })
    }

    /// Offers pixel (x, y), the `row`-th pixel of the window being the row's first, at
    /// the triangle's depth there (when in front of the near plane).
    #[inline]
    fn offer(&self, buffers: &NearestBuffer<'_>, row: usize, x: i64, y: i64, face: u32) {
        let [inv_z_du, inv_z_dv, inv_z_0] = self.inverse_depth;
        let inv_z = inv_z_du * x as f32 + inv_z_dv * y as f32 + inv_z_0;
        if inv_z <= 0.0 {
            return;
        }
        let depth = 1.0 / inv_z;
        if depth >= NEAR_PLANE_M {
            buffers.offer(row + x as usize, depth, face);
        }
    }
}

/// The three edge functions of a triangle in fixed-point window coordinates, oriented to
/// be non-negative inside: `E(P) = (q − p) × (P − p)` for each edge `p → q`, exact in
/// integers.
struct EdgeFunctions {
    /// Per edge: its start `p` and `q − p`, signed so that the inside is non-negative.
    edges: [([i64; 2], [i64; 2]); 3],
}

impl EdgeFunctions {
    /// `None` when the triangle has no area.
    fn new([a, b, c]: [[i64; 2]; 3]) -> Option<Self> {
        let along = |p: [i64; 2], q: [i64; 2]| [q[0] - p[0], q[1] - p[1]];
        let ab = along(a, b);
        let ac = along(a, c);
        let area = ab[0] * ac[1] - ab[1] * ac[0];
        if area == 0 {
            return None;
        }
        let sign = area.signum();
        let edge = |p: [i64; 2], q: [i64; 2]| {
            let d = along(p, q);
            (p, [sign * d[0], sign * d[1]])
        };
        Some(Self {
            edges: [edge(b, c), edge(c, a), edge(a, b)],
        })
    }

    /// The pixels `lo..=hi` of row `y` between `x0` and `x1` whose centres lie inside or
    /// on all three edges (an interval: each edge keeps a half-line of the row); `None`
    /// when there are none.
    fn row_span(&self, y: i64, x0: i64, x1: i64) -> Option<(i64, i64)> {
        let step = SUBPIXEL_STEPS as i64;
        let (big_y, big_x0) = (y * step, x0 * step);
        // E at (x0, y), and its change per pixel along the row.
        let at_x0 = self
            .edges
            .map(|(p, d)| (d[0] * (big_y - p[1]) - d[1] * (big_x0 - p[0]), -d[1] * step));
        if x1 - x0 < NARROW_ROW_PX {
            // A few pixels: step along the row rather than divide.
            let (mut lo, mut hi) = (i64::MAX, i64::MIN);
            let mut e = at_x0.map(|(e, _)| e);
            for x in x0..=x1 {
                if (e[0] | e[1] | e[2]) >= 0 {
                    lo = lo.min(x);
                    hi = x;
                }
                for (value, (_, per_pixel)) in e.iter_mut().zip(&at_x0) {
                    *value += per_pixel;
                }
            }
            return (lo <= hi).then_some((lo, hi));
        }
        let (mut lo, mut hi) = (x0, x1);
        for (at_x0, per_pixel) in at_x0 {
            match per_pixel.cmp(&0) {
                std::cmp::Ordering::Equal => {
                    if at_x0 < 0 {
                        return None;
                    }
                }
                std::cmp::Ordering::Greater => {
                    // The first pixel with E ≥ 0: x0 + ⌈−E / per_pixel⌉ when E < 0.
                    if at_x0 < 0 {
                        lo = lo.max(x0 + (-at_x0 + per_pixel - 1) / per_pixel);
                    }
                }
                std::cmp::Ordering::Less => {
                    // The last pixel with E ≥ 0: x0 + ⌊E / −per_pixel⌋.
                    if at_x0 < 0 {
                        return None;
                    }
                    hi = hi.min(x0 + at_x0 / -per_pixel);
                }
            }
        }
        (lo <= hi).then_some((lo, hi))
    }
}

/// [`draw_clipped_triangle`] in floating point, for triangles whose window coordinates
/// are beyond the fixed-point range: each pixel's centre is tested against the edges
/// in `f32`.
fn draw_float_triangle(
    projection: &Projection,
    buffers: &NearestBuffer<'_>,
    setup: &TriangleSetup,
    [[ax, ay], [bx, by], [cx, cy]]: [[f32; 2]; 3],
    face: u32,
) {
    let area = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax);
    if area.abs() < 1e-12 {
        return;
    }
    // Orient so that inside points have non-negative edge functions whatever the winding.
    let sign = area.signum();
    // Edge functions E(x, y) = a·x + b·y + c, non-negative inside (after orienting).
    let edge_coefficients = |px: f32, py: f32, qx: f32, qy: f32| {
        let (a, b) = (-sign * (qy - py), sign * (qx - px));
        (a, b, -(a * px + b * py))
    };
    let edges = [
        edge_coefficients(bx, by, cx, cy),
        edge_coefficients(cx, cy, ax, ay),
        edge_coefficients(ax, ay, bx, by),
    ];
    let width = projection.width as usize;
    let [x0, x1, y0, y1] = setup.box_px;
    for y in y0..=y1 {
        let yf = y as f32;
        // The span of this row inside all three edges, widened by a pixel against
        // rounding; the exact test below decides the boundary pixels.
        let (mut lo, mut hi) = (x0, x1);
        for &(a, b, c) in &edges {
            let rest = b * yf + c;
            if a > 0.0 {
                // Truncation is within one of floor and ceil; every pixel of the span
                // is tested exactly below, so a span one wider is only slower.
                lo = lo.max((-rest / a) as i64 - 2);
            } else if a < 0.0 {
                hi = hi.min((-rest / a) as i64 + 2);
            } else if rest < 0.0 {
                hi = lo - 1;
            }
        }
        let row = y as usize * width;
        for x in lo.max(x0)..=hi.min(x1) {
            let xf = x as f32;
            if edges.iter().any(|&(a, b, c)| a * xf + b * yf + c < 0.0) {
                continue;
            }
            setup.offer(buffers, row, x, y, face);
        }
    }
}

/// `x.floor()` without a call into libm (x86-64's baseline has no rounding instruction,
/// and the rasteriser rounds a few times per triangle). Exact for finite `x`; values
/// beyond the i64 range saturate, which the callers clamp to the image anyway.
fn floor(x: f32) -> f32 {
    let t = x as i64 as f32;
    if t > x { t - 1.0 } else { t }
}

/// `x.ceil()` as [`floor`] does it.
fn ceil(x: f32) -> f32 {
    -floor(-x)
}

/// Pixels of a disc's row that [`draw_disc`] decides side by side.
const DISC_LANES: usize = 4;

/// Draws an oriented disc (surfel) by intersecting each pixel ray with its plane.
fn draw_disc(
    projection: &Projection,
    buffers: &NearestBuffer<'_>,
    centre: Vec3,
    normal: Vec3,
    radius: f32,
    id: u32,
) {
    if centre.z - radius < NEAR_PLANE_M || radius.is_nan() || radius <= 0.0 {
        return;
    }
    // The disc's tight bounding box is centre ± r·√(1 − n_i²) per axis; the image of the
    // box's corners bounds the image of the disc. A corner's x image depends on its x and
    // z only (and y on y and z): four values per axis, the same numbers as projecting all
    // eight corners.
    let extent = radius * (Vec3::ONE - normal * normal).max(Vec3::ZERO).map(f32::sqrt);
    let (near_z, far_z) = (centre.z - extent.z, centre.z + extent.z);
    let (mut min_x, mut max_x, mut min_y, mut max_y) = (f32::MAX, f32::MIN, f32::MAX, f32::MIN);
    for z in [near_z, far_z] {
        for side in [-1.0f32, 1.0] {
            let x = projection.fx * (centre.x + side * extent.x) / z + projection.cx;
            let y = projection.fy * (centre.y + side * extent.y) / z + projection.cy;
            min_x = min_x.min(x);
            max_x = max_x.max(x);
            min_y = min_y.min(y);
            max_y = max_y.max(y);
        }
    }
    let min_x = ceil(min_x).max(0.0);
    let max_x = floor(max_x).min(projection.width as f32 - 1.0);
    let min_y = ceil(min_y).max(0.0);
    let max_y = floor(max_y).min(projection.height as f32 - 1.0);
    if !(min_x <= max_x && min_y <= max_y) {
        return;
    }
    let plane_offset = normal.dot(centre);
    let radius_squared = radius * radius;
    let width = projection.width as usize;
    let (x0, x1) = (min_x as usize, max_x as usize);
    for py in min_y as usize..=max_y as usize {
        let ray_y = projection.ray_y[py];
        // The ray's y term of the facing, per row (summed as `normal.dot` sums).
        let facing_y = normal.y * ray_y;
        let row = py * width;
        // The row's pixels in runs of DISC_LANES, computed side by side (the compiler
        // turns each run into vector instructions); lanes past the box are not offered.
        for start in (x0..=x1).step_by(DISC_LANES) {
            // In range: the table runs DISC_LANES − 1 columns past the window.
            let rays = &projection.ray_x[start..start + DISC_LANES];
            let mut candidates = [EMPTY_PIXEL; DISC_LANES];
            for (candidate, &ray_x) in candidates.iter_mut().zip(rays) {
                let facing = normal.x * ray_x + facing_y + normal.z;
                let depth = plane_offset / facing;
                let offset = Vec3::new(ray_x * depth, ray_y * depth, depth) - centre;
                // Decided without branches (a disc's pixels are few, and which of them it
                // covers is hard to predict): the same tests as skipping each in turn.
                #[allow(clippy::needless_bitwise_bool)] // On purpose: no branch per test.
                let missed = (facing.abs() < 1e-6)
                    | (depth < NEAR_PLANE_M)
                    | (offset.length_squared() > radius_squared);
                if !missed {
                    *candidate = (u64::from(depth.to_bits()) << 32) | u64::from(id);
                }
            }
            for (px, &candidate) in (start..=x1).zip(&candidates) {
                buffers.offer_packed(row + px, candidate);
            }
        }
    }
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
