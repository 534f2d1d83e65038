//! The frame view: one recorded frame with the keypoints projected onto its colour image,
//! coloured by visibility, the refined positions with arrows from the projected ones, the
//! objects' boxes, and beside it the reconstruction rendered from the frame's pose and the
//! measured depth.
//!
//! Frames are prepared on a worker thread (decode, render, label), newest request first,
//! so scrubbing never blocks the window.

use std::sync::mpsc::{Receiver, Sender, channel};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use egui::{Color32, Pos2, Rect, Stroke, Vec2};

use crate::geometry::render::{PixelWindow, RenderOutputs, Renderer};
use crate::gui::shading::{depth_rgb, face_colors, flat_shaded_rgb};
use crate::io::class_schema::ClassLibrary;
use crate::io::sequence::Sequence;
use crate::model::annotation::Annotation;
use crate::model::labels::{ObjectLabel, Visibility};
use crate::pipeline::colour_image::label_colour_image;
use crate::pipeline::{LabellingScene, ObjectResult};
use crate::refine::RefineMethod;

/// What to prepare.
#[derive(Debug, Clone)]
pub struct FrameRequest {
    /// Frame index.
    pub frame: usize,
    /// Refinement to run.
    pub method: RefineMethod,
    /// The annotation to label with.
    pub annotation: Arc<Annotation>,
    /// Its document revision.
    pub revision: u64,
}

/// A prepared frame.
#[derive(Debug, Clone)]
pub struct PreparedFrame {
    /// Frame index.
    pub frame: usize,
    /// Refinement run.
    pub method: RefineMethod,
    /// Document revision labelled with.
    pub revision: u64,
    /// Colour image, when the frame has one.
    pub rgb: Option<egui::ColorImage>,
    /// The reconstruction rendered at the frame's pose.
    pub rendered: Option<egui::ColorImage>,
    /// The measured depth, coloured.
    pub depth: Option<egui::ColorImage>,
    /// Labels of every object.
    pub objects: Vec<ObjectResult>,
    /// What went wrong, in words.
    pub problem: Option<String>,
    /// Time the worker took, ms.
    pub prepare_ms: f64,
}

/// The worker thread and its latest result.
#[derive(Debug)]
pub struct FrameWorker {
    requests: Sender<FrameRequest>,
    latest: Arc<Mutex<Option<PreparedFrame>>>,
    last_request: Option<(usize, RefineMethod, u64)>,
}

impl FrameWorker {
    /// Starts the worker; it asks `ctx` to repaint when a frame is ready.
    #[must_use]
    pub fn start(
        sequence: Arc<Sequence>,
        scene: LabellingScene,
        library: ClassLibrary,
        ctx: egui::Context,
    ) -> Self {
        let (requests, receiver) = channel();
        let latest = Arc::new(Mutex::new(None));
        let output = Arc::clone(&latest);
        let colors = face_colors(&scene.reconstruction);
        std::thread::Builder::new()
            .name("kpa-frames".to_owned())
            .spawn(move || {
                work(
                    &sequence,
                    scene,
                    colors.as_deref(),
                    &library,
                    &receiver,
                    &output,
                    &ctx,
                );
            })
            .ok();
        Self {
            requests,
            latest,
            last_request: None,
        }
    }

    /// Asks for a frame unless it was the last thing asked for.
    pub fn request(&mut self, request: FrameRequest) {
        let key = (request.frame, request.method, request.revision);
        if self.last_request != Some(key) {
            self.last_request = Some(key);
            let _ = self.requests.send(request);
        }
    }

    /// What was asked for last: frame, method and document revision.
    #[must_use]
    pub fn last_request(&self) -> Option<(usize, RefineMethod, u64)> {
        self.last_request
    }

    /// The newest prepared frame, taken.
    #[must_use]
    pub fn take(&self) -> Option<PreparedFrame> {
        self.latest.lock().ok()?.take()
    }
}

fn work(
    sequence: &Sequence,
    mut scene: LabellingScene,
    face_colors: Option<&[[u8; 3]]>,
    library: &ClassLibrary,
    receiver: &Receiver<FrameRequest>,
    output: &Mutex<Option<PreparedFrame>>,
    ctx: &egui::Context,
) {
    let mut renderer = Renderer::new();
    let mut scene_revision = None;
    while let Ok(mut request) = receiver.recv() {
        // Only the newest request matters.
        while let Ok(newer) = receiver.try_recv() {
            request = newer;
        }
        if scene_revision != Some(request.revision) {
            scene.set_annotation(&request.annotation, library);
            scene_revision = Some(request.revision);
        }
        let prepared = prepare(sequence, &scene, face_colors, &mut renderer, &request);
        if let Ok(mut slot) = output.lock() {
            *slot = Some(prepared);
        }
        ctx.request_repaint();
    }
}

fn color_image(width: u32, height: u32, rgb: &[u8]) -> egui::ColorImage {
    egui::ColorImage::from_rgb([width as usize, height as usize], rgb)
}

/// Decodes, renders and labels one frame; `face_colors` (from
/// [`crate::gui::shading::face_colors`]) colour the side view.
#[must_use]
pub fn prepare(
    sequence: &Sequence,
    scene: &LabellingScene,
    face_colors: Option<&[[u8; 3]]>,
    renderer: &mut Renderer,
    request: &FrameRequest,
) -> PreparedFrame {
    let start = Instant::now();
    let mut prepared = PreparedFrame {
        frame: request.frame,
        method: request.method,
        revision: request.revision,
        rgb: None,
        rendered: None,
        depth: None,
        objects: Vec::new(),
        problem: None,
        prepare_ms: 0.0,
    };
    let mut problems = Vec::new();
    let k = scene.intrinsics;
    let pose = sequence
        .frames
        .get(request.frame)
        .and_then(|f| f.world_from_camera);
    // Decoding is single-threaded: overlap the two images with each other and with the
    // render of the side view.
    let ((rgb, depth), side_view) = rayon::join(
        || {
            rayon::join(
                || sequence.load_rgb(request.frame),
                || sequence.load_depth(request.frame),
            )
        },
        || {
            pose.map(|world_from_camera| {
                let view = renderer.render(
                    &scene.reconstruction,
                    &k,
                    &world_from_camera.inverse(),
                    PixelWindow::full(&k),
                    RenderOutputs::default(),
                );
                let forward = (world_from_camera.matrix3 * glam::DVec3::Z).as_vec3();
                flat_shaded_rgb(&view, &scene.face_normals, face_colors, forward)
            })
        },
    );
    match rgb {
        Ok(Some(image)) => {
            prepared.rgb = Some(color_image(image.width_px, image.height_px, &image.rgb));
        }
        Ok(None) => problems.push("no colour image".to_owned()),
        Err(e) => problems.push(e.to_string()),
    }
    let measured = match depth {
        Ok(depth) => Some(depth),
        Err(e) => {
            problems.push(e.to_string());
            None
        }
    };
    let far_m = sequence.median_depth_m.map_or(3.0, |d| (d * 2.0) as f32);
    if let Some(depth) = &measured {
        let rgb = depth_rgb(&depth.depth_m, 0.2, far_m);
        prepared.depth = Some(color_image(
            depth.width_px,
            depth.height_px,
            rgb.as_flattened(),
        ));
    }
    if let Some(rgb) = side_view {
        prepared.rendered = Some(color_image(k.width_px, k.height_px, rgb.as_flattened()));
    }
    match pose {
        Some(world_from_camera) => {
            // The overlay is drawn on the colour image.
            prepared.objects = label_colour_image(
                scene,
                renderer,
                &world_from_camera,
                &sequence.frames[request.frame].colour_from_depth_camera,
                measured.as_ref(),
                request.method,
            );
        }
        None => problems.push("no pose in the trajectory".to_owned()),
    }
    if !problems.is_empty() {
        prepared.problem = Some(format!("frame {}: {}", request.frame, problems.join("; ")));
    }
    prepared.prepare_ms = start.elapsed().as_secs_f64() * 1e3;
    prepared
}

/// Colour of a keypoint of each visibility in the overlay.
#[must_use]
pub fn visibility_color(visibility: Visibility) -> Color32 {
    match visibility {
        Visibility::Visible => Color32::from_rgb(60, 220, 90),
        Visibility::OccludedByModel => Color32::from_rgb(255, 150, 30),
        Visibility::OccludedBySelf => Color32::from_rgb(240, 230, 60),
        Visibility::OccludedByUnmodelled => Color32::from_rgb(240, 60, 60),
        Visibility::OutsideImage | Visibility::BehindCamera => Color32::GRAY,
    }
}

/// Colour of reference (manual) keypoints in the overlay.
pub const REFERENCE_COLOR: Color32 = Color32::from_rgb(230, 60, 230);

/// Keypoints of the refined labels by visibility, as the overlay draws them.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct OverlayCounts {
    /// Visible.
    pub visible: usize,
    /// Hidden by another part of the reconstruction.
    pub occluded_by_model: usize,
    /// Facing away.
    pub occluded_by_normal: usize,
    /// Hidden by something not in the reconstruction.
    pub occluded_by_unmodelled: usize,
    /// Outside the image or behind the camera (not drawn).
    pub outside: usize,
}

impl OverlayCounts {
    /// Counts over all objects of a frame.
    #[must_use]
    pub fn of(objects: &[ObjectResult]) -> Self {
        let mut counts = Self::default();
        for label in objects
            .iter()
            .flat_map(|o| o.refined.keypoints.iter().flatten())
        {
            match label.visibility {
                Visibility::Visible => counts.visible += 1,
                Visibility::OccludedByModel => counts.occluded_by_model += 1,
                Visibility::OccludedBySelf => counts.occluded_by_normal += 1,
                Visibility::OccludedByUnmodelled => counts.occluded_by_unmodelled += 1,
                Visibility::OutsideImage | Visibility::BehindCamera => counts.outside += 1,
            }
        }
        counts
    }

    /// One line for the status bar.
    #[must_use]
    pub fn describe(&self) -> String {
        format!(
            "visible {} · occluded by model {} · by normal {} · by unmodelled {} · outside {}",
            self.visible,
            self.occluded_by_model,
            self.occluded_by_normal,
            self.occluded_by_unmodelled,
            self.outside
        )
    }
}

/// Draws `image` fitted into `rect` (aspect kept); returns the image's screen rectangle.
#[must_use]
pub fn paint_image(painter: &egui::Painter, texture: &egui::TextureHandle, rect: Rect) -> Rect {
    let size = texture.size_vec2();
    let scale = (rect.width() / size.x).min(rect.height() / size.y);
    let shown = Rect::from_center_size(rect.center(), size * scale);
    painter.image(
        texture.id(),
        shown,
        Rect::from_min_max(Pos2::ZERO, Pos2::new(1.0, 1.0)),
        Color32::WHITE,
    );
    shown
}

/// Maps image pixels (centres at integers) into a shown image rectangle.
#[derive(Debug, Clone, Copy)]
pub struct ImageToScreen {
    /// The image on screen.
    pub shown: Rect,
    /// Image width and height, pixels.
    pub size_px: Vec2,
}

impl ImageToScreen {
    /// Screen position of pixel (u, v).
    #[must_use]
    pub fn point(&self, pixel: [f64; 2]) -> Pos2 {
        let scale = self.shown.width() / self.size_px.x;
        self.shown.min + Vec2::new(pixel[0] as f32 + 0.5, pixel[1] as f32 + 0.5) * scale
    }
}

/// Keypoints named and placed in an image: (name, pixel).
pub type NamedPixels = Vec<(String, [f64; 2])>;

/// The class's skeleton between an object's keypoints that are in the image.
fn paint_skeleton(
    painter: &egui::Painter,
    map: ImageToScreen,
    label: &ObjectLabel,
    library: &ClassLibrary,
) {
    let Some(schema) = library.get(&label.class) else {
        return;
    };
    let at = |name: &str| {
        let i = label.keypoint_names.iter().position(|n| n == name)?;
        let keypoint = label.keypoints.get(i)?.as_ref()?;
        keypoint
            .pixel
            .filter(|_| keypoint.visibility.in_image())
            .map(|p| map.point(p))
    };
    for [a, b] in &schema.skeleton {
        if let (Some(a), Some(b)) = (at(a), at(b)) {
            painter.line_segment([a, b], Stroke::new(1.5, Color32::from_white_alpha(150)));
        }
    }
}

/// Each keypoint's name beside it, for those in the image.
fn paint_names(painter: &egui::Painter, map: ImageToScreen, label: &ObjectLabel) {
    for (name, keypoint) in label.keypoint_names.iter().zip(&label.keypoints) {
        let Some(keypoint) = keypoint else { continue };
        let Some(pixel) = keypoint.pixel.filter(|_| keypoint.visibility.in_image()) else {
            continue;
        };
        let p = map.point(pixel) + Vec2::new(6.0, -6.0);
        let font = egui::FontId::proportional(11.0);
        // A dark halo keeps the name legible on any image.
        for offset in [Vec2::new(1.0, 1.0), Vec2::new(-1.0, -1.0)] {
            painter.text(
                p + offset,
                egui::Align2::LEFT_BOTTOM,
                name,
                font.clone(),
                Color32::BLACK,
            );
        }
        painter.text(p, egui::Align2::LEFT_BOTTOM, name, font, Color32::WHITE);
    }
}

/// Draws the labels of every object over the colour image: boxes, projected keypoints as
/// rings, refined ones as dots coloured by visibility with an arrow from the projection,
/// and reference keypoints (from a review) as crosses. With `skeletons`, each class's
/// skeleton joins its keypoints in the image and every keypoint is named.
pub fn paint_overlay(
    painter: &egui::Painter,
    map: ImageToScreen,
    objects: &[ObjectResult],
    reference: &[(String, [f64; 2])],
    skeletons: Option<&ClassLibrary>,
) {
    for object in objects {
        if let Some(library) = skeletons {
            paint_skeleton(painter, map, &object.refined, library);
        }
        if let Some([x_min, y_min, x_max, y_max]) = object.refined.bbox_px {
            let rect = Rect::from_min_max(map.point([x_min, y_min]), map.point([x_max, y_max]));
            painter.rect_stroke(
                rect,
                0.0,
                Stroke::new(1.5, Color32::from_rgb(90, 170, 255)),
                egui::StrokeKind::Middle,
            );
        }
        for (projected, refined) in object
            .projected
            .keypoints
            .iter()
            .zip(&object.refined.keypoints)
        {
            let Some(refined) = refined else { continue };
            let Some(to) = refined.pixel.filter(|_| refined.visibility.in_image()) else {
                continue;
            };
            let color = visibility_color(refined.visibility);
            let to = map.point(to);
            if let Some(from) = projected.as_ref().and_then(|p| p.pixel) {
                let from = map.point(from);
                if from.distance(to) > 1.0 {
                    painter.circle_stroke(from, 4.0, Stroke::new(1.5, Color32::WHITE));
                    painter.arrow(from, to - from, Stroke::new(1.5, Color32::WHITE));
                }
            }
            painter.circle_filled(to, 4.5, color);
            painter.circle_stroke(to, 4.5, Stroke::new(1.0, Color32::BLACK));
        }
    }
    if skeletons.is_some() {
        for object in objects {
            paint_names(painter, map, &object.refined);
        }
    }
    for (name, pixel) in reference {
        let p = map.point(*pixel);
        let s = 5.0;
        let stroke = Stroke::new(2.0, REFERENCE_COLOR);
        painter.line_segment([p - Vec2::splat(s), p + Vec2::splat(s)], stroke);
        painter.line_segment([p + Vec2::new(-s, s), p + Vec2::new(s, -s)], stroke);
        // Which keypoint each cross is, below it (the labels' names sit above theirs).
        painter.text(
            p + Vec2::new(6.0, 6.0),
            egui::Align2::LEFT_TOP,
            name,
            egui::FontId::proportional(11.0),
            REFERENCE_COLOR,
        );
    }
}
