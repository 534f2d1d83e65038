//! The 3D view's virtual camera: it orbits a target point at a distance. Horizontal drags
//! turn it about the scene's up direction, vertical drags about its own right axis, with
//! no limit: it passes over the top of the scene instead of locking there. Camera frame as
//! everywhere in kpa: x right, y down, z forward (OpenCV), so the pipeline's renderer draws
//! the view.

use glam::{DAffine3, DMat3, DQuat, DVec2, DVec3};

use crate::model::Intrinsics;

/// Vertical field of view of the 3D view.
pub const VERTICAL_FOV_RAD: f64 = 0.8;

/// The nearest a target may be put in front of a recording's camera, metres.
const MIN_TARGET_DISTANCE_M: f64 = 0.05;

/// An orbiting camera.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrbitCamera {
    /// Point looked at, world frame, metres.
    pub target_m: DVec3,
    /// Unit up direction of the scene, world frame: the axis horizontal drags turn about.
    pub up: DVec3,
    /// The camera's rotation, world from camera.
    pub orientation: DQuat,
    /// Distance from the target, metres.
    pub distance_m: f64,
}

/// The rotation of a camera looking along `forward` with `up` up on screen (any up when
/// the two are parallel).
fn looking_along(forward: DVec3, up: DVec3) -> DQuat {
    let forward = forward.try_normalize().unwrap_or(DVec3::Z);
    let right = forward
        .cross(up)
        .try_normalize()
        .unwrap_or_else(|| forward.any_orthonormal_vector());
    let down = forward.cross(right);
    DQuat::from_mat3(&DMat3::from_cols(right, down, forward)).normalize()
}

impl OrbitCamera {
    /// A view of the box `min_m`..`max_m` from above at 35°, the whole box in view.
    #[must_use]
    pub fn framing(min_m: DVec3, max_m: DVec3, up: DVec3) -> Self {
        let up = up.try_normalize().unwrap_or(DVec3::Z);
        let helper = if up.x.abs() < 0.9 { DVec3::X } else { DVec3::Y };
        let e1 = up
            .cross(helper)
            .try_normalize()
            .unwrap_or_else(|| up.any_orthonormal_vector());
        let e2 = up.cross(e1);
        let (yaw, pitch) = (0.6f64, 0.6f64);
        let towards_eye = pitch.cos() * (yaw.cos() * e1 + yaw.sin() * e2) + pitch.sin() * up;
        Self {
            target_m: (min_m + max_m) * 0.5,
            up,
            orientation: looking_along(-towards_eye, up),
            distance_m: Self::framing_distance_m(min_m, max_m),
        }
    }

    /// The distance at which a box `min_m`..`max_m` fills the view.
    #[must_use]
    pub fn framing_distance_m(min_m: DVec3, max_m: DVec3) -> f64 {
        let radius = ((max_m - min_m).length() * 0.5).max(0.05);
        radius / (VERTICAL_FOV_RAD * 0.5).tan() * 1.1
    }

    /// The view of a recording's camera at `world_from_camera`, orbiting the point
    /// `target_distance_m` in front of it.
    #[must_use]
    pub fn from_pose(world_from_camera: &DAffine3, target_distance_m: f64, up: DVec3) -> Self {
        let orientation = DQuat::from_mat3(&world_from_camera.matrix3).normalize();
        let distance_m = target_distance_m.max(MIN_TARGET_DISTANCE_M);
        Self {
            target_m: world_from_camera.translation + orientation * DVec3::Z * distance_m,
            up: up.try_normalize().unwrap_or(DVec3::Z),
            orientation,
            distance_m,
        }
    }

    /// The camera position, world frame.
    #[must_use]
    pub fn eye_m(&self) -> DVec3 {
        self.target_m - self.distance_m * (self.orientation * DVec3::Z)
    }

    /// The camera's pose.
    #[must_use]
    pub fn world_from_camera(&self) -> DAffine3 {
        DAffine3::from_rotation_translation(self.orientation, self.eye_m())
    }

    /// A pinhole camera of `width_px` × `height_px` with the view's field of view.
    #[must_use]
    pub fn intrinsics(width_px: u32, height_px: u32) -> Intrinsics {
        let f = f64::from(height_px.max(1)) * 0.5 / (VERTICAL_FOV_RAD * 0.5).tan();
        Intrinsics {
            fx_px: f,
            fy_px: f,
            cx_px: f64::from(width_px) * 0.5 - 0.5,
            cy_px: f64::from(height_px) * 0.5 - 0.5,
            width_px,
            height_px,
        }
    }

    /// Turns the camera by a drag of `delta_px` on a view `height_px` tall: across, about
    /// the scene's up; along, about the camera's own right axis (over the top if dragged
    /// on).
    pub fn orbit(&mut self, delta_px: DVec2, height_px: f64) {
        let radians_per_px = std::f64::consts::PI / height_px.max(1.0);
        let about_up = DQuat::from_axis_angle(self.up, -delta_px.x * radians_per_px);
        let about_right = DQuat::from_axis_angle(DVec3::X, -delta_px.y * radians_per_px);
        self.orientation = (about_up * self.orientation * about_right).normalize();
    }

    /// Moves the target with a drag of `delta_px`, so the surface under the cursor at
    /// the target's depth follows it.
    pub fn pan(&mut self, delta_px: DVec2, height_px: f64) {
        let pose = self.world_from_camera();
        let metres_per_px =
            self.distance_m * 2.0 * (VERTICAL_FOV_RAD * 0.5).tan() / height_px.max(1.0);
        self.target_m -= pose.matrix3 * DVec3::new(delta_px.x, delta_px.y, 0.0) * metres_per_px;
    }

    /// Moves closer (positive `steps`) or away, by 10 % a step.
    pub fn zoom(&mut self, steps: f64) {
        self.distance_m = (self.distance_m * 0.9f64.powf(steps)).clamp(1e-3, 1e4);
    }

    /// The world-frame ray (origin, unit direction) through pixel `pixel` of a view of
    /// `width_px` × `height_px`.
    #[must_use]
    pub fn ray(&self, pixel: DVec2, width_px: u32, height_px: u32) -> (DVec3, DVec3) {
        let k = Self::intrinsics(width_px, height_px);
        let pose = self.world_from_camera();
        let direction = pose.matrix3 * k.unproject(pixel, 1.0);
        (pose.translation, direction.normalize_or_zero())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_target_projects_to_the_centre_and_rays_return_to_it() {
        let mut camera = OrbitCamera::framing(DVec3::ZERO, DVec3::ONE, DVec3::Z);
        camera.orbit(DVec2::new(37.0, -12.0), 480.0);
        camera.pan(DVec2::new(5.0, 9.0), 480.0);
        let k = OrbitCamera::intrinsics(640, 480);
        let pose = camera.world_from_camera();
        let in_camera = pose.inverse().transform_point3(camera.target_m);
        let pixel = k.project(in_camera).expect("in front");
        assert!((pixel - DVec2::new(319.5, 239.5)).length() < 1e-9);
        let (origin, direction) = camera.ray(DVec2::new(100.0, 50.0), 640, 480);
        let hit = origin + direction * 2.0;
        let back = k
            .project(pose.inverse().transform_point3(hit))
            .expect("in front");
        assert!((back - DVec2::new(100.0, 50.0)).length() < 1e-9);
    }

    #[test]
    fn up_stays_up_on_screen() {
        let camera = OrbitCamera::framing(DVec3::ZERO, DVec3::ONE, DVec3::Z);
        let pose = camera.world_from_camera();
        // The camera's y axis (image down) has a negative component along world up.
        assert!((pose.matrix3 * DVec3::Y).dot(DVec3::Z) < 0.0);
        assert!((pose.matrix3 * DVec3::X).dot(DVec3::Z).abs() < 1e-12);
    }

    #[test]
    fn a_vertical_drag_goes_over_the_top_and_a_horizontal_one_turns_about_up() {
        let mut camera = OrbitCamera::framing(DVec3::ZERO, DVec3::ONE, DVec3::Z);
        let start_height = camera.eye_m().z;
        let height = |c: &OrbitCamera| (c.eye_m() - c.target_m).dot(c.up) / c.distance_m;
        // Half a view's height turns a quarter turn; four of them go all the way round,
        // through the point straight above the target, without stopping there.
        let mut highest = f64::MIN;
        for _ in 0..40 {
            camera.orbit(DVec2::new(0.0, 48.0), 480.0);
            highest = highest.max(height(&camera));
        }
        assert!(highest > 0.999, "{highest}");
        assert!((camera.eye_m().z - start_height).abs() < 1e-9);
        // A horizontal drag keeps the height above the target.
        let before = height(&camera);
        camera.orbit(DVec2::new(123.0, 0.0), 480.0);
        assert!((height(&camera) - before).abs() < 1e-12);
        // The target stays in the middle of the view whatever the drags did.
        let k = OrbitCamera::intrinsics(640, 480);
        let in_camera = camera
            .world_from_camera()
            .inverse()
            .transform_point3(camera.target_m);
        let pixel = k.project(in_camera).expect("in front");
        assert!((pixel - DVec2::new(319.5, 239.5)).length() < 1e-9);
    }

    #[test]
    fn a_recordings_camera_pose_is_the_view_itself() {
        let pose = DAffine3::from_rotation_translation(
            DQuat::from_euler(glam::EulerRot::XYZ, 0.3, -1.1, 2.0),
            DVec3::new(0.4, -0.2, 1.5),
        );
        let camera = OrbitCamera::from_pose(&pose, 0.8, DVec3::NEG_Y);
        let view = camera.world_from_camera();
        assert!(view.matrix3.abs_diff_eq(pose.matrix3, 1e-12));
        assert!(view.translation.abs_diff_eq(pose.translation, 1e-12));
        assert!(
            (camera.target_m - pose.transform_point3(DVec3::new(0.0, 0.0, 0.8))).length() < 1e-12
        );
    }
}
