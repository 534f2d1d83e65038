//! The 3D view: the reconstruction drawn by the GPU through wgpu
//! ([`crate::gui::gpu_scene`]) where the window has a wgpu device, else by the pipeline's
//! own CPU renderer, lit from the camera, with keypoint markers and the recording's
//! trajectory as small frusta. Left-drag orbits, right- or middle-drag
//! pans, the wheel zooms; a click on the surface is reported with the point the cursor's
//! ray meets.

use std::time::Instant;

use egui::{Color32, Pos2, Rect, Sense, Stroke, Vec2};
use glam::{DAffine3, DVec2, DVec3};

use crate::geometry::render::{PixelWindow, RenderOutputs, RenderedView, Renderer};
use crate::gui::orbit::OrbitCamera;
use crate::gui::picking::{SurfaceHit, SurfacePicker};
use crate::gui::shading::{flat_shaded_rgb, shaded_rgb};
use crate::model::{Intrinsics, Reconstruction};

/// Colour of another recording's surface drawn over the view.
pub const SURFACE_OVERLAY_COLOR: Color32 = Color32::from_rgb(255, 60, 220);

/// Markers closer than this to the cursor are hit, points.
pub const MARKER_HIT_RADIUS: f32 = 9.0;

/// Cameras of the trajectory nearer the view's eye than this share of its distance to
/// the target are not drawn.
const NEAR_FRUSTUM_SHARE: f64 = 0.3;

/// Renders slower than this drop to half resolution while the camera moves, ms.
const INTERACTIVE_BUDGET_MS: f64 = 30.0;

/// A keypoint drawn in the view.
#[derive(Debug, Clone, PartialEq)]
pub struct Marker {
    /// Object index in the annotation.
    pub object: usize,
    /// Keypoint index in the object's keypoint list.
    pub keypoint: usize,
    /// Its label.
    pub name: String,
    /// Position, world frame, metres.
    pub position_m: DVec3,
    /// Colour of its object.
    pub color: Color32,
    /// Whether it is selected.
    pub selected: bool,
}

/// What the view draws: the reconstruction with, for fast flat shading while the camera
/// moves, its face normals (world frame) and face colours; and the window's wgpu state,
/// with which the GPU draws it.
#[derive(Clone, Copy)]
pub struct SceneGeometry<'a> {
    /// The reconstruction.
    pub reconstruction: &'a std::sync::Arc<Reconstruction>,
    /// The window's wgpu device and egui renderer: the GPU draws the view when given,
    /// else the CPU renderer does.
    pub gpu: Option<&'a eframe::egui_wgpu::RenderState>,
    /// Unit normal of each face or surfel, world frame.
    pub face_normals: &'a [glam::Vec3],
    /// Colour of each face or surfel, if the reconstruction has colours.
    pub face_colors: Option<&'a [[u8; 3]]>,
}

/// What is drawn over the markers: skeleton lines (world frame, in their object's colour),
/// whether every marker is named (else only the selected and hovered ones), and points of
/// another recording's surface (world frame) where a transfer places it.
#[derive(Debug, Clone, Copy, Default)]
pub struct Overlay<'a> {
    /// Points of a surface to show over the view, as small dots.
    pub surface_points_m: &'a [DVec3],
    /// Skeleton edges.
    pub skeleton: &'a [(DVec3, DVec3, Color32)],
    /// Name every marker.
    pub names: bool,
}

/// What the user did in the view this frame.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SceneResponse {
    /// A click (no drag) on the surface, away from markers.
    pub clicked_surface: Option<SurfaceHit>,
    /// A click (no drag) away from markers whose ray meets no surface.
    pub missed_surface: bool,
    /// A click on a marker: (object, keypoint).
    pub clicked_marker: Option<(usize, usize)>,
    /// A selected marker being dragged along the surface, with the surface point under
    /// the cursor.
    pub dragged_marker: Option<((usize, usize), SurfaceHit)>,
    /// The drag of a marker ended.
    pub drag_finished: bool,
}

/// The view's state between frames.
pub struct SceneView {
    /// The camera.
    pub camera: OrbitCamera,
    home: OrbitCamera,
    renderer: Renderer,
    view: Option<RenderedView>,
    texture: Option<egui::TextureHandle>,
    /// What the last image was rendered for: camera, size in pixels, smooth (still) or
    /// flat (moving) shading. The reconstruction does not change while a sequence is open.
    rendered_for: Option<(OrbitCamera, [u32; 2], bool)>,
    /// Rendered pixels per point of the last image.
    pixels_per_point: f32,
    /// Screen rectangle of the view last frame.
    rect: Rect,
    /// Duration of the last render, ms.
    pub last_render_ms: f64,
    /// The marker being dragged.
    dragging: Option<(usize, usize)>,
    /// Overlay surface points drawn last frame (in front of the camera, inside the view).
    pub surface_points_drawn: usize,
}

/// Where the 3D view starts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HomeView {
    /// The annotated keypoints' box (world frame, metres): framed, grown by a margin.
    pub focus_m: Option<(DVec3, DVec3)>,
    /// The scene's up direction, world frame.
    pub up: DVec3,
    /// The recording's first camera and how far in front of it its scene lies (metres):
    /// the view starts from its viewpoint, as the recording does.
    pub first_camera: Option<(DAffine3, f64)>,
}

impl SceneView {
    /// A view from the first camera's viewpoint when there is one, else from above with
    /// `up` vertical; framing the focus when given, else showing what the first camera
    /// saw (or the whole reconstruction).
    #[must_use]
    pub fn new(reconstruction: &Reconstruction, start: HomeView) -> Self {
        let focus = start.focus_m.map(|(lo, hi)| {
            let margin = DVec3::splat(((hi - lo).length() * 0.5).max(0.1));
            (lo - margin, hi + margin)
        });
        let home = match (start.first_camera, focus) {
            (Some((pose, _)), Some((lo, hi))) => {
                let mut camera = OrbitCamera::from_pose(&pose, 1.0, start.up);
                camera.target_m = (lo + hi) * 0.5;
                camera.distance_m = OrbitCamera::framing_distance_m(lo, hi);
                camera
            }
            (Some((pose, distance_m)), None) => OrbitCamera::from_pose(&pose, distance_m, start.up),
            (None, _) => {
                let (lo, hi) = focus
                    .or_else(|| {
                        reconstruction
                            .bounding_box_m()
                            .map(|(lo, hi)| (lo.as_dvec3(), hi.as_dvec3()))
                    })
                    .unwrap_or((DVec3::splat(-0.5), DVec3::splat(0.5)));
                OrbitCamera::framing(lo, hi, start.up)
            }
        };
        Self {
            camera: home,
            home,
            renderer: Renderer::new(),
            view: None,
            texture: None,
            rendered_for: None,
            pixels_per_point: 1.0,
            rect: Rect::NOTHING,
            last_render_ms: 0.0,
            dragging: None,
            surface_points_drawn: 0,
        }
    }

    /// Where the view was on screen last frame.
    #[must_use]
    pub fn rect(&self) -> Rect {
        self.rect
    }

    /// Back to the initial view.
    pub fn reset(&mut self) {
        self.camera = self.home;
    }

    /// The view of a recording's camera at `world_from_camera`, orbiting the point
    /// `distance_m` in front of it.
    pub fn view_from(&mut self, world_from_camera: &DAffine3, distance_m: f64) {
        self.camera = OrbitCamera::from_pose(world_from_camera, distance_m, self.camera.up);
    }

    /// Where a world point appears on screen, if in front of the camera.
    #[must_use]
    pub fn screen_position(&self, point_m: DVec3) -> Option<Pos2> {
        let size = self.rect.size();
        let k = OrbitCamera::intrinsics(size.x.round() as u32, size.y.round() as u32);
        let pixel = k.project(
            self.camera
                .world_from_camera()
                .inverse()
                .transform_point3(point_m),
        )?;
        Some(self.rect.min + Vec2::new(pixel.x as f32 + 0.5, pixel.y as f32 + 0.5))
    }

    /// The world ray through a screen position.
    #[must_use]
    pub fn ray_at(&self, position: Pos2) -> (DVec3, DVec3) {
        let size = self.rect.size();
        let local = position - self.rect.min;
        self.camera.ray(
            DVec2::new(f64::from(local.x) - 0.5, f64::from(local.y) - 0.5),
            size.x.round() as u32,
            size.y.round() as u32,
        )
    }

    /// Shows the view filling the space left in `ui`.
    pub fn show(
        &mut self,
        ui: &mut egui::Ui,
        geometry: SceneGeometry<'_>,
        picker: Option<&SurfacePicker>,
        markers: &[Marker],
        overlay: &Overlay<'_>,
        trajectory: &Trajectory,
    ) -> SceneResponse {
        let (rect, response) = ui.allocate_exact_size(ui.available_size(), Sense::click_and_drag());
        self.rect = rect;
        let mut result = SceneResponse::default();
        let hovered_marker = response
            .hover_pos()
            .or(response.interact_pointer_pos())
            .and_then(|p| self.marker_near(markers, p));

        // Dragging a selected marker moves it; any other drag moves the camera. Where the
        // button went down decides (the pointer may be past the marker by now).
        let pressed_on_marker = ui
            .input(|i| i.pointer.press_origin())
            .and_then(|p| self.marker_near(markers, p));
        if response.drag_started_by(egui::PointerButton::Primary)
            && let Some(m) = pressed_on_marker
            && markers
                .iter()
                .any(|k| (k.object, k.keypoint) == m && k.selected)
        {
            self.dragging = Some(m);
        }
        let moving = response.dragged();
        if let Some(m) = self.dragging {
            if let (Some(pointer), Some(picker)) = (response.interact_pointer_pos(), picker)
                && response.dragged_by(egui::PointerButton::Primary)
            {
                let (origin, direction) = self.ray_at(pointer);
                if let Some(hit) = picker.cast(origin, direction) {
                    result.dragged_marker = Some((m, hit));
                }
            }
            if response.drag_stopped() {
                self.dragging = None;
                result.drag_finished = true;
            }
        } else {
            let delta = response.drag_delta();
            let delta = DVec2::new(f64::from(delta.x), f64::from(delta.y));
            if response.dragged_by(egui::PointerButton::Primary) {
                self.camera.orbit(delta, f64::from(rect.height()));
            } else if response.dragged_by(egui::PointerButton::Secondary)
                || response.dragged_by(egui::PointerButton::Middle)
            {
                self.camera.pan(delta, f64::from(rect.height()));
            }
        }
        if response.hovered() {
            let scroll = ui.input(|i| i.smooth_scroll_delta.y);
            if scroll != 0.0 {
                self.camera.zoom(f64::from(scroll) / 50.0);
            }
        }
        if response.clicked()
            && let Some(pointer) = response.interact_pointer_pos()
        {
            if let Some(m) = self.marker_near(markers, pointer) {
                result.clicked_marker = Some(m);
            } else if let Some(picker) = picker {
                let (origin, direction) = self.ray_at(pointer);
                result.clicked_surface = picker.cast(origin, direction);
                result.missed_surface = result.clicked_surface.is_none();
            }
        }

        // While the camera moves, the view is shaded flat, and slow renders drop to half
        // resolution; the first frame it stands still renders smooth at full resolution.
        let camera_moved = self
            .rendered_for
            .is_some_and(|(camera, ..)| camera != self.camera);
        let in_motion = moving || camera_moved;
        let painter = ui.painter_at(rect);
        painter.rect_filled(rect, 0.0, Color32::from_rgb(32, 34, 38));
        if let Some(gpu) = geometry.gpu {
            crate::gui::gpu_scene::install(gpu);
            let ppp = ui.ctx().pixels_per_point();
            let k = OrbitCamera::intrinsics(
                ((rect.width() * ppp).round() as u32).max(1),
                ((rect.height() * ppp).round() as u32).max(1),
            );
            painter.add(eframe::egui_wgpu::Callback::new_paint_callback(
                rect,
                crate::gui::gpu_scene::GpuFrame::new(
                    geometry.reconstruction,
                    &k,
                    &self.camera.world_from_camera(),
                ),
            ));
            // The CPU's image and depth are not kept: markers are tested by ray casts.
            self.view = None;
            self.texture = None;
            self.rendered_for = None;
        } else {
            let scale = if in_motion && self.last_render_ms > INTERACTIVE_BUDGET_MS {
                0.5
            } else {
                ui.ctx().pixels_per_point()
            };
            self.render_if_needed(ui.ctx(), geometry, rect, scale, !in_motion);
        }
        if in_motion {
            ui.ctx().request_repaint();
        }
        if let Some(texture) = &self.texture {
            painter.image(
                texture.id(),
                rect,
                Rect::from_min_max(Pos2::ZERO, Pos2::new(1.0, 1.0)),
                Color32::WHITE,
            );
        }
        self.paint_trajectory(&painter, trajectory);
        for (a, b, color) in overlay.skeleton {
            if let (Some(a), Some(b)) = (self.screen_position(*a), self.screen_position(*b)) {
                painter.line_segment([a, b], Stroke::new(2.0, color.gamma_multiply(0.8)));
            }
        }
        self.surface_points_drawn = 0;
        for point in overlay.surface_points_m {
            if let Some(p) = self.screen_position(*point)
                && rect.contains(p)
            {
                painter.circle_filled(p, 1.5, SURFACE_OVERLAY_COLOR);
                self.surface_points_drawn += 1;
            }
        }
        self.paint_markers(&painter, markers, hovered_marker, overlay.names, picker);
        result
    }

    fn marker_near(&self, markers: &[Marker], position: Pos2) -> Option<(usize, usize)> {
        markers
            .iter()
            .filter_map(|m| {
                let p = self.screen_position(m.position_m)?;
                let d = p.distance(position);
                (d <= MARKER_HIT_RADIUS).then_some((d, (m.object, m.keypoint)))
            })
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .map(|(_, m)| m)
    }

    fn render_if_needed(
        &mut self,
        ctx: &egui::Context,
        geometry: SceneGeometry<'_>,
        rect: Rect,
        pixels_per_point: f32,
        smooth: bool,
    ) {
        let size = [
            ((rect.width() * pixels_per_point).round() as u32).max(1),
            ((rect.height() * pixels_per_point).round() as u32).max(1),
        ];
        let key = (self.camera, size, smooth);
        if self.rendered_for == Some(key) {
            return;
        }
        let start = Instant::now();
        let k = OrbitCamera::intrinsics(size[0], size[1]);
        let camera_from_world = self.camera.world_from_camera().inverse();
        let mut view = self.view.take().unwrap_or(RenderedView {
            window: PixelWindow::full(&k),
            depth_m: Vec::new(),
            face_ids: Vec::new(),
            normals: None,
            colors: None,
        });
        view.window = PixelWindow::full(&k);
        self.renderer.render_into(
            geometry.reconstruction,
            &k,
            &camera_from_world,
            RenderOutputs {
                normals: smooth,
                colors: smooth,
                ..RenderOutputs::default()
            },
            &mut view,
        );
        let rgb = if smooth {
            shaded_rgb(&view)
        } else {
            let forward = (self.camera.world_from_camera().matrix3 * DVec3::Z).as_vec3();
            flat_shaded_rgb(&view, geometry.face_normals, geometry.face_colors, forward)
        };
        let image =
            egui::ColorImage::from_rgb([size[0] as usize, size[1] as usize], rgb.as_flattened());
        match &mut self.texture {
            Some(texture) => texture.set(image, egui::TextureOptions::LINEAR),
            None => {
                self.texture =
                    Some(ctx.load_texture("kpa-scene", image, egui::TextureOptions::LINEAR));
            }
        }
        self.view = Some(view);
        self.pixels_per_point = pixels_per_point;
        self.rendered_for = Some(key);
        self.last_render_ms = start.elapsed().as_secs_f64() * 1e3;
    }

    /// Depth of the rendered surface at a screen position, metres.
    fn surface_depth_at(&self, position: Pos2) -> Option<f32> {
        let view = self.view.as_ref()?;
        let local = (position - self.rect.min) * self.pixels_per_point;
        if local.x < 0.0 || local.y < 0.0 {
            return None;
        }
        view.depth_at(local.x as u32, local.y as u32)
    }

    fn paint_markers(
        &self,
        painter: &egui::Painter,
        markers: &[Marker],
        hovered: Option<(usize, usize)>,
        names: bool,
        picker: Option<&SurfacePicker>,
    ) {
        let camera_from_world = self.camera.world_from_camera().inverse();
        let eye = self.camera.eye_m();
        for marker in markers {
            let Some(p) = self.screen_position(marker.position_m) else {
                continue;
            };
            let depth = camera_from_world.transform_point3(marker.position_m).z;
            let margin = |d: f64| d - 0.01 * d.max(0.5);
            // Hidden behind other surfaces: drawn as a ring only. The CPU's depth image
            // says so where the CPU drew the view; else a ray from the eye does.
            let hidden = if self.view.is_some() {
                self.surface_depth_at(p)
                    .is_some_and(|d| f64::from(d) < margin(depth))
            } else {
                let to_marker = marker.position_m - eye;
                picker
                    .and_then(|picker| picker.cast(eye, to_marker.normalize_or_zero()))
                    .is_some_and(|hit| hit.distance_m < margin(to_marker.length()))
            };
            let radius = if marker.selected { 7.0 } else { 5.0 };
            if hidden {
                painter.circle_stroke(p, radius, Stroke::new(2.0, marker.color));
            } else {
                painter.circle_filled(p, radius, marker.color);
                painter.circle_stroke(p, radius, Stroke::new(1.0, Color32::BLACK));
            }
            let pointed = marker.selected || hovered == Some((marker.object, marker.keypoint));
            if pointed {
                painter.circle_stroke(p, radius + 3.0, Stroke::new(2.0, Color32::WHITE));
            }
            if !(names || pointed) {
                continue;
            }
            painter.text(
                p + Vec2::new(radius + 3.0, -radius - 3.0),
                egui::Align2::LEFT_BOTTOM,
                &marker.name,
                egui::FontId::proportional(12.0),
                Color32::WHITE,
            );
        }
    }

    fn paint_trajectory(&self, painter: &egui::Painter, trajectory: &Trajectory) {
        let camera_from_world = self.camera.world_from_camera().inverse();
        let k = OrbitCamera::intrinsics(
            self.rect.width().round() as u32,
            self.rect.height().round() as u32,
        );
        let to_screen = |p: DVec3| -> Option<Pos2> {
            let c = camera_from_world.transform_point3(p);
            if c.z < 0.02 {
                return None;
            }
            let pixel = k.project(c)?;
            Some(self.rect.min + Vec2::new(pixel.x as f32 + 0.5, pixel.y as f32 + 0.5))
        };
        let eye = self.camera.eye_m();
        let too_near_m = NEAR_FRUSTUM_SHARE * self.camera.distance_m;
        for (i, pose) in trajectory.poses.iter().enumerate() {
            let current = trajectory.current == Some(i);
            if !current && i % trajectory.stride.max(1) != 0 {
                continue;
            }
            // Seen from a recording's camera, it and its neighbours would frame the view.
            if pose.translation.distance(eye) < too_near_m {
                continue;
            }
            let color = if current {
                Color32::from_rgb(255, 170, 0)
            } else {
                Color32::from_rgba_unmultiplied(120, 180, 255, 160)
            };
            let size = if current { 0.08 } else { 0.04 };
            let corners = trajectory.frustum_corners(pose, size);
            let apex = pose.translation;
            let lines = [
                (apex, corners[0]),
                (apex, corners[1]),
                (apex, corners[2]),
                (apex, corners[3]),
                (corners[0], corners[1]),
                (corners[1], corners[2]),
                (corners[2], corners[3]),
                (corners[3], corners[0]),
            ];
            for (a, b) in lines {
                if let (Some(a), Some(b)) = (to_screen(a), to_screen(b)) {
                    painter
                        .line_segment([a, b], Stroke::new(if current { 2.0 } else { 1.0 }, color));
                }
            }
        }
    }
}

/// The recording's camera poses, drawn as frusta.
#[derive(Debug, Clone, Default)]
pub struct Trajectory {
    /// Poses of the frames that have one.
    pub poses: Vec<DAffine3>,
    /// The frame shown in the frame view, as an index into `poses`.
    pub current: Option<usize>,
    /// Draw every n-th pose.
    pub stride: usize,
    /// The recording's camera.
    pub intrinsics: Option<Intrinsics>,
}

impl Trajectory {
    /// The four image corners of a camera at `pose`, `depth_m` in front of it.
    fn frustum_corners(&self, pose: &DAffine3, depth_m: f64) -> [DVec3; 4] {
        let k = self.intrinsics.unwrap_or(Intrinsics {
            fx_px: 525.0,
            fy_px: 525.0,
            cx_px: 319.5,
            cy_px: 239.5,
            width_px: 640,
            height_px: 480,
        });
        let (w, h) = (f64::from(k.width_px) - 0.5, f64::from(k.height_px) - 0.5);
        [(-0.5, -0.5), (w, -0.5), (w, h), (-0.5, h)]
            .map(|(u, v)| pose.transform_point3(k.unproject(DVec2::new(u, v), depth_m)))
    }
}
