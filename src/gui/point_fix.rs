//! Placing a transferred object by hand: the other recording's object region in a view
//! of its own beside this recording's, points clicked on both, aligned by ICP when three
//! or more pairs are in (`transfer::by_points`).

use std::sync::Arc;

use egui::Color32;
use glam::{DAffine3, DQuat, DVec3, Vec3};

use crate::gui::jobs::TransferOffer;
use crate::gui::orbit::OrbitCamera;
use crate::gui::picking::SurfacePicker;
use crate::gui::scene_view::{HomeView, Marker, Overlay, SceneGeometry, SceneView, Trajectory};
use crate::model::Reconstruction;

/// The object index of the clicked points' markers: no annotation's object.
pub const FIX_MARKER_OBJECT: usize = usize::MAX;

/// Colour of the clicked points' markers.
const FIX_MARKER_COLOR: Color32 = Color32::from_rgb(255, 200, 40);

/// The points clicked so far and the other recording's view.
pub struct PointFix {
    /// The other recording's folder name.
    pub source_name: String,
    /// The other recording's reconstruction cut to the object's region.
    pub source: Arc<Reconstruction>,
    face_normals: Vec<Vec3>,
    face_colors: Option<Vec<[u8; 3]>>,
    picker: SurfacePicker,
    /// The view of the other recording's region.
    pub view: SceneView,
    /// Points clicked on this recording's surface, its world frame, metres.
    pub here_m: Vec<DVec3>,
    /// Points clicked on the other recording's surface, its world frame, metres.
    pub there_m: Vec<DVec3>,
    /// Which surface each click went to, in order (true: here), for taking back.
    clicks: Vec<bool>,
    /// Why the last alignment gave no placement.
    pub message: Option<String>,
}

impl std::fmt::Debug for PointFix {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PointFix")
            .field("here_m", &self.here_m)
            .field("there_m", &self.there_m)
            .field("message", &self.message)
            .finish_non_exhaustive()
    }
}

impl PointFix {
    /// Starts with no points. The other recording's view looks at its object as
    /// `here_camera` looks at this one where `here_from_there` puts it (the placement in
    /// use), so that the two views show the same side when the placement is right.
    #[must_use]
    pub fn new(
        offer: &TransferOffer,
        here_camera: &OrbitCamera,
        here_from_there: &DAffine3,
    ) -> Self {
        let source = Arc::clone(&offer.source_region);
        let there_from_here = here_from_there.inverse();
        let mut view = SceneView::new(
            &source,
            HomeView {
                focus_m: source
                    .bounding_box_m()
                    .map(|(lo, hi)| (lo.as_dvec3(), hi.as_dvec3())),
                up: there_from_here
                    .transform_vector3(here_camera.up)
                    .normalize_or_zero(),
                first_camera: None,
            },
        );
        view.camera = OrbitCamera {
            target_m: there_from_here.transform_point3(here_camera.target_m),
            up: there_from_here
                .transform_vector3(here_camera.up)
                .try_normalize()
                .unwrap_or(DVec3::Z),
            orientation: (DQuat::from_mat3(&there_from_here.matrix3) * here_camera.orientation)
                .normalize(),
            distance_m: here_camera.distance_m,
        };
        Self {
            source_name: offer.source.file_name().map_or_else(
                || offer.source.display().to_string(),
                |n| n.to_string_lossy().into_owned(),
            ),
            face_normals: crate::pipeline::face_normals_of(&source),
            face_colors: crate::gui::shading::face_colors(&source),
            picker: SurfacePicker::new(&source),
            source,
            view,
            here_m: Vec::new(),
            there_m: Vec::new(),
            clicks: Vec::new(),
            message: None,
        }
    }

    /// Adds a clicked point: on this recording's surface when `here`, else the other's.
    pub fn add(&mut self, here: bool, position_m: DVec3) {
        if here {
            self.here_m.push(position_m);
        } else {
            self.there_m.push(position_m);
        }
        self.clicks.push(here);
        self.message = None;
    }

    /// Takes back the last point clicked.
    pub fn undo(&mut self) {
        match self.clicks.pop() {
            Some(true) => {
                self.here_m.pop();
            }
            Some(false) => {
                self.there_m.pop();
            }
            None => {}
        }
        self.message = None;
    }

    /// Whether any point is clicked.
    #[must_use]
    pub fn has_points(&self) -> bool {
        !self.clicks.is_empty()
    }

    /// Complete pairs so far.
    #[must_use]
    pub fn pairs(&self) -> usize {
        self.here_m.len().min(self.there_m.len())
    }

    /// Markers of the points clicked on one surface, numbered from 1 as they pair.
    #[must_use]
    pub fn markers(&self, here: bool) -> Vec<Marker> {
        let points = if here { &self.here_m } else { &self.there_m };
        points
            .iter()
            .enumerate()
            .map(|(i, p)| Marker {
                object: FIX_MARKER_OBJECT,
                keypoint: i,
                name: (i + 1).to_string(),
                position_m: *p,
                color: FIX_MARKER_COLOR,
                selected: false,
            })
            .collect()
    }

    /// Draws the other recording's view; a click on its surface adds a point there.
    pub fn show_source(&mut self, ui: &mut egui::Ui) {
        let markers = self.markers(false);
        let no_trajectory = Trajectory {
            poses: Vec::new(),
            current: None,
            stride: 1,
            intrinsics: None,
        };
        // The CPU draws it: the region is small, and the GPU pipeline holds one view.
        let response = self.view.show(
            ui,
            SceneGeometry {
                reconstruction: &self.source,
                gpu: None,
                face_normals: &self.face_normals,
                face_colors: self.face_colors.as_deref(),
            },
            Some(&self.picker),
            &markers,
            &Overlay {
                skeleton: &[],
                names: true,
                surface_points_m: &[],
            },
            &no_trajectory,
        );
        if let Some(hit) = response.clicked_surface {
            self.add(false, hit.position_m);
        }
        if response.missed_surface {
            self.message = Some("that click missed the other recording's surface".to_owned());
        }
    }
}
