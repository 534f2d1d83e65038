//! The 3D view's virtual camera: it orbits a target point at a distance, with the scene's
//! up direction kept vertical on screen. Camera frame as everywhere in kpa: x right, y
//! down, z forward (OpenCV), so the pipeline's renderer draws the view.

use glam::{DAffine3, DMat3, DVec2, DVec3};

use crate::model::Intrinsics;

/// Vertical field of view of the 3D view.
pub const VERTICAL_FOV_RAD: f64 = 0.8;

/// Pitch is kept inside ± this, so up never flips.
const PITCH_LIMIT_RAD: f64 = 1.55;

/// An orbiting camera.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrbitCamera {
    /// Point looked at, world frame, metres.
    pub target_m: DVec3,
    /// Unit up direction of the scene, world frame.
    pub up: DVec3,
    /// Angle around `up`.
    pub yaw_rad: f64,
    /// Elevation above the plane normal to `up`.
    pub pitch_rad: f64,
    /// Distance from the target, metres.
    pub distance_m: f64,
}

impl OrbitCamera {
    /// A view of the box `min_m`..`max_m` from above at 35°, the whole box in view.
    #[must_use]
    pub fn framing(min_m: DVec3, max_m: DVec3, up: DVec3) -> Self {
        let radius = ((max_m - min_m).length() * 0.5).max(0.05);
        Self {
            target_m: (min_m + max_m) * 0.5,
            up: up.try_normalize().unwrap_or(DVec3::Z),
            yaw_rad: 0.6,
            pitch_rad: 0.6,
            distance_m: radius / (VERTICAL_FOV_RAD * 0.5).tan() * 1.1,
        }
    }

    /// Two unit vectors spanning the plane normal to `up`.
    fn horizontal_basis(&self) -> (DVec3, DVec3) {
        let helper = if self.up.x.abs() < 0.9 {
            DVec3::X
        } else {
            DVec3::Y
        };
        let e1 = self.up.cross(helper).normalize();
        let e2 = self.up.cross(e1);
        (e1, e2)
    }

    /// The camera position, world frame.
    #[must_use]
    pub fn eye_m(&self) -> DVec3 {
        let (e1, e2) = self.horizontal_basis();
        let (sy, cy) = self.yaw_rad.sin_cos();
        let (sp, cp) = self.pitch_rad.sin_cos();
        self.target_m + self.distance_m * (cp * (cy * e1 + sy * e2) + sp * self.up)
    }

    /// The camera's pose.
    #[must_use]
    pub fn world_from_camera(&self) -> DAffine3 {
        let eye = self.eye_m();
        let forward = (self.target_m - eye).normalize();
        let right = forward.cross(self.up).normalize();
        let down = forward.cross(right);
        DAffine3::from_mat3_translation(DMat3::from_cols(right, down, forward), eye)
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

    /// Turns the camera by a drag of `delta_px` on a view `height_px` tall.
    pub fn orbit(&mut self, delta_px: DVec2, height_px: f64) {
        let radians_per_px = std::f64::consts::PI / height_px.max(1.0);
        self.yaw_rad -= delta_px.x * radians_per_px;
        self.pitch_rad =
            (self.pitch_rad + delta_px.y * radians_per_px).clamp(-PITCH_LIMIT_RAD, PITCH_LIMIT_RAD);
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
        (pose.translation, direction.normalize())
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
}
