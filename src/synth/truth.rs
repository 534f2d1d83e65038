//! The visibility truth of a synthetic sequence, decided on the true scene geometry
//! without any of kpa's visibility tests: a keypoint is visible when the ray from the
//! camera's centre reaches it (parry's ray cast against the scene's triangles and the
//! hand's, nothing nearer than [`REACH_TOLERANCE_M`] short of it) and some face of the
//! true surface that touches it faces the camera by the paper's rule (`v·n ≤ τ` with `v`
//! the principal axis). A regression of the labels' visibility therefore shows up against
//! it; kpa's own rules (z-buffer, per-keypoint normals) are never consulted.

use glam::{DAffine3, DVec3};
use parry3d::query::{Ray, RayCast as _};
use parry3d::shape::TriMesh;

use crate::geometry::surface_normal::closest_point_on_triangle;
use crate::model::labels::Visibility;
use crate::model::{Intrinsics, Reconstruction};

/// A ray reaches the keypoint when nothing is hit nearer than this short of it, metres.
pub const REACH_TOLERANCE_M: f64 = 0.01;

/// Faces within this distance of a keypoint touch it, metres.
pub const ADJACENT_M: f32 = 0.001;

/// The paper's normal threshold τ: a face turns away when `v·n > τ`.
pub const NORMAL_THRESHOLD: f64 = -0.15;

/// The true geometry of a synthetic scene, ready for ray casts.
pub struct TrueGeometry {
    scene: Option<TriMesh>,
    hand: Option<TriMesh>,
}

/// A keypoint with the unit normals of the true faces touching it, world frame.
#[derive(Debug, Clone, PartialEq)]
pub struct TrueKeypoint {
    /// World position, metres.
    pub position_m: DVec3,
    /// Normals of the faces within [`ADJACENT_M`].
    pub adjacent_normals: Vec<DVec3>,
}

impl TrueKeypoint {
    /// The keypoint at `position_m` on `object`'s surface.
    #[must_use]
    pub fn on(object: &Reconstruction, position_m: DVec3) -> Self {
        let p = position_m.as_vec3();
        let adjacent_normals = object
            .triangles
            .iter()
            .filter_map(|t| {
                let [a, b, c] = t.map(|i| object.positions_m[i as usize]);
                (closest_point_on_triangle(p, a, b, c).distance(p) <= ADJACENT_M)
                    .then(|| (b - a).cross(c - a).as_dvec3().try_normalize())
                    .flatten()
            })
            .collect();
        Self {
            position_m,
            adjacent_normals,
        }
    }
}

fn tri_mesh(mesh: &Reconstruction) -> Option<TriMesh> {
    TriMesh::new(mesh.positions_m.clone(), mesh.triangles.clone()).ok()
}

/// Whether `mesh` is hit along the ray from `origin` in unit `direction` before `max_m`.
fn blocked(mesh: Option<&TriMesh>, origin: DVec3, direction: DVec3, max_m: f64) -> bool {
    mesh.is_some_and(|mesh| {
        let ray = Ray::new(origin.as_vec3(), direction.as_vec3());
        mesh.cast_local_ray(&ray, max_m as f32, true).is_some()
    })
}

impl TrueGeometry {
    /// The scene's triangles (world frame) and the hand's (its own frame).
    #[must_use]
    pub fn new(scene: &Reconstruction, hand: &Reconstruction) -> Self {
        Self {
            scene: tri_mesh(scene),
            hand: tri_mesh(hand),
        }
    }

    /// The keypoint's true pixel (pinhole model) and visibility in a frame, with the hand
    /// at `camera_from_hand` when it is in view.
    #[must_use]
    pub fn visibility(
        &self,
        keypoint: &TrueKeypoint,
        world_from_camera: &DAffine3,
        intrinsics: &Intrinsics,
        camera_from_hand: Option<&DAffine3>,
    ) -> (Option<[f64; 2]>, Visibility) {
        let camera_from_world = world_from_camera.inverse();
        let p = camera_from_world.transform_point3(keypoint.position_m);
        if p.z <= 0.0 {
            return (None, Visibility::BehindCamera);
        }
        let pixel = [
            intrinsics.fx_px * p.x / p.z + intrinsics.cx_px,
            intrinsics.fy_px * p.y / p.z + intrinsics.cy_px,
        ];
        let (w, h) = (
            f64::from(intrinsics.width_px) - 0.5,
            f64::from(intrinsics.height_px) - 0.5,
        );
        if !(pixel[0] >= -0.5 && pixel[0] < w && pixel[1] >= -0.5 && pixel[1] < h) {
            return (Some(pixel), Visibility::OutsideImage);
        }
        let distance_m = p.length();
        let reach_m = distance_m - REACH_TOLERANCE_M;
        let centre = world_from_camera.translation;
        let direction = (keypoint.position_m - centre) / distance_m;
        if blocked(self.scene.as_ref(), centre, direction, reach_m) {
            return (Some(pixel), Visibility::OccludedByModel);
        }
        if let Some(camera_from_hand) = camera_from_hand {
            let hand_from_camera = camera_from_hand.inverse();
            let origin = hand_from_camera.transform_point3(DVec3::ZERO);
            let along = hand_from_camera.transform_vector3(p / distance_m);
            if blocked(self.hand.as_ref(), origin, along, reach_m) {
                return (Some(pixel), Visibility::OccludedByUnmodelled);
            }
        }
        let faces_camera = keypoint
            .adjacent_normals
            .iter()
            .any(|n| camera_from_world.transform_vector3(*n).z <= NORMAL_THRESHOLD);
        if !keypoint.adjacent_normals.is_empty() && !faces_camera {
            return (Some(pixel), Visibility::OccludedBySelf);
        }
        (Some(pixel), Visibility::Visible)
    }
}
