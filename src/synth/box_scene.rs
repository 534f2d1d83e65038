//! A box standing on a floor, seen by a camera orbiting it: the smallest scene with
//! occlusion, depth edges and texture, rendered exactly by analytic ray casting (the
//! independent truth for loader and convention tests).
//!
//! World frame: z up, floor at z = 0, box centred on the z axis.

use glam::{DAffine3, DMat3, DVec3, Vec3};

use crate::model::reconstruction::NormalSource;
use crate::model::{Intrinsics, Reconstruction, ReconstructionKind};

/// Farthest depth the synthetic sensor reports, metres.
pub const MAX_RANGE_M: f64 = 4.0;

/// The scene.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoxScene {
    /// Box minimum corner, world, metres (z = 0: on the floor).
    pub box_min_m: DVec3,
    /// Box maximum corner.
    pub box_max_m: DVec3,
    /// The floor spans ±this in x and y, metres.
    pub floor_half_size_m: f64,
}

impl Default for BoxScene {
    fn default() -> Self {
        Self {
            box_min_m: DVec3::new(-0.10, -0.075, 0.0),
            box_max_m: DVec3::new(0.10, 0.075, 0.15),
            floor_half_size_m: 1.0,
        }
    }
}

/// `world_from_camera` of a camera at `eye_m` looking at `target_m`, world z up, in the
/// camera convention x right, y down, z forward.
#[must_use]
pub fn look_at(eye_m: DVec3, target_m: DVec3) -> DAffine3 {
    let forward = (target_m - eye_m).try_normalize().unwrap_or(DVec3::Y);
    let right = forward
        .cross(DVec3::Z)
        .try_normalize()
        .unwrap_or_else(|| forward.any_orthonormal_vector());
    let down = forward.cross(right);
    DAffine3::from_mat3_translation(DMat3::from_cols(right, down, forward), eye_m)
}

/// What a camera ray hit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Surface {
    Floor,
    BoxFace(usize),
}

const BOX_FACE_COLORS: [[u8; 3]; 6] = [
    [200, 40, 40],
    [40, 160, 40],
    [40, 60, 200],
    [200, 200, 40],
    [200, 40, 200],
    [40, 200, 200],
];

impl BoxScene {
    /// Camera poses on a circle of `radius_m` at `height_m` around the box, `count` of
    /// them spread over `arc_rad`.
    #[must_use]
    pub fn orbit(&self, count: usize, radius_m: f64, height_m: f64, arc_rad: f64) -> Vec<DAffine3> {
        let target = DVec3::new(0.0, 0.0, 0.5 * self.box_max_m.z);
        (0..count)
            .map(|i| {
                let angle = arc_rad * i as f64 / count.max(1) as f64;
                look_at(
                    DVec3::new(radius_m * angle.cos(), radius_m * angle.sin(), height_m),
                    target,
                )
            })
            .collect()
    }

    /// Ray `origin + t·direction`: the nearest hit with t > 0, its surface and point.
    fn cast(&self, origin: DVec3, direction: DVec3) -> Option<(f64, Surface)> {
        let mut best: Option<(f64, Surface)> = None;
        // Floor.
        if direction.z.abs() > 1e-12 {
            let t = -origin.z / direction.z;
            let p = origin + t * direction;
            if t > 0.0 && p.x.abs() <= self.floor_half_size_m && p.y.abs() <= self.floor_half_size_m
            {
                best = Some((t, Surface::Floor));
            }
        }
        // Box, slab method; the entering face is the axis of the largest near t.
        let mut t_near = f64::NEG_INFINITY;
        let mut t_far = f64::INFINITY;
        let mut near_face = 0;
        for axis in 0..3 {
            let (o, d) = (origin[axis], direction[axis]);
            let (lo, hi) = (self.box_min_m[axis], self.box_max_m[axis]);
            if d.abs() < 1e-15 {
                if o < lo || o > hi {
                    return best;
                }
                continue;
            }
            let (t0, t1) = ((lo - o) / d, (hi - o) / d);
            let (entry, exit, face) = if t0 < t1 {
                (t0, t1, 2 * axis)
            } else {
                (t1, t0, 2 * axis + 1)
            };
            if entry > t_near {
                t_near = entry;
                near_face = face;
            }
            t_far = t_far.min(exit);
        }
        if t_near <= t_far && t_near > 0.0 && best.is_none_or(|(t, _)| t_near < t) {
            best = Some((t_near, Surface::BoxFace(near_face)));
        }
        best
    }

    fn color_at(surface: Surface, point: DVec3) -> [u8; 3] {
        match surface {
            Surface::Floor => {
                // A 5 cm checkerboard.
                let cell = ((point.x / 0.05).floor() + (point.y / 0.05).floor()) as i64;
                if cell.rem_euclid(2) == 0 {
                    [170, 170, 170]
                } else {
                    [90, 90, 90]
                }
            }
            Surface::BoxFace(face) => BOX_FACE_COLORS[face],
        }
    }

    /// Renders exact depth (metres, 0 = nothing within range) and colour for a camera.
    #[must_use]
    pub fn render(
        &self,
        intrinsics: &Intrinsics,
        world_from_camera: &DAffine3,
    ) -> (Vec<f32>, Vec<u8>) {
        let (w, h) = (intrinsics.width_px as usize, intrinsics.height_px as usize);
        let mut depth_m = vec![0.0f32; w * h];
        let mut rgb = vec![0u8; 3 * w * h];
        let origin = world_from_camera.translation;
        for v in 0..h {
            for u in 0..w {
                // Ray through the pixel centre with camera-frame z = 1, so t is depth.
                let ray_in_camera = intrinsics.unproject(glam::DVec2::new(u as f64, v as f64), 1.0);
                let direction = world_from_camera.transform_vector3(ray_in_camera);
                if let Some((t, surface)) = self.cast(origin, direction)
                    && t <= MAX_RANGE_M
                {
                    let i = v * w + u;
                    depth_m[i] = t as f32;
                    rgb[3 * i..3 * i + 3]
                        .copy_from_slice(&Self::color_at(surface, origin + t * direction));
                }
            }
        }
        (depth_m, rgb)
    }

    /// The scene as a coloured triangle mesh with outward, counter-clockwise faces: the
    /// floor as a grid of `floor_cells`² squares, the box as 12 triangles on its own
    /// vertices (so its normals stay sharp).
    #[must_use]
    pub fn mesh(&self, floor_cells: usize) -> Reconstruction {
        let mut positions = Vec::new();
        let mut normals = Vec::new();
        let mut colors = Vec::new();
        let mut triangles = Vec::new();
        let n = floor_cells.max(1);
        let s = self.floor_half_size_m;
        for j in 0..=n {
            for i in 0..=n {
                let p = DVec3::new(
                    -s + 2.0 * s * i as f64 / n as f64,
                    -s + 2.0 * s * j as f64 / n as f64,
                    0.0,
                );
                positions.push(p.as_vec3());
                normals.push(Vec3::Z);
                colors.push(Self::color_at(Surface::Floor, p + DVec3::splat(1e-6)));
            }
        }
        let row = (n + 1) as u32;
        for j in 0..n as u32 {
            for i in 0..n as u32 {
                let a = j * row + i;
                triangles.push([a, a + 1, a + row + 1]);
                triangles.push([a, a + row + 1, a + row]);
            }
        }
        let (lo, hi) = (self.box_min_m, self.box_max_m);
        // Face order matches the slab method: -x, +x, -y, +y, -z, +z.
        for (face, &color) in BOX_FACE_COLORS.iter().enumerate() {
            let axis = face / 2;
            let positive = face % 2 == 1;
            let mut normal = DVec3::ZERO;
            normal[axis] = if positive { 1.0 } else { -1.0 };
            let (u_axis, v_axis) = ((axis + 1) % 3, (axis + 2) % 3);
            let corner = |a: bool, b: bool| {
                let mut p = DVec3::ZERO;
                p[axis] = if positive { hi[axis] } else { lo[axis] };
                p[u_axis] = if a { hi[u_axis] } else { lo[u_axis] };
                p[v_axis] = if b { hi[v_axis] } else { lo[v_axis] };
                p
            };
            let base = positions.len() as u32;
            for (a, b) in [(false, false), (true, false), (true, true), (false, true)] {
                positions.push(corner(a, b).as_vec3());
                normals.push(normal.as_vec3());
                colors.push(color);
            }
            // u × v = +axis, so (00, 10, 11) is counter-clockwise seen from +axis.
            let (t0, t1) = if positive {
                ([base, base + 1, base + 2], [base, base + 2, base + 3])
            } else {
                ([base, base + 2, base + 1], [base, base + 3, base + 2])
            };
            triangles.push(t0);
            triangles.push(t1);
        }
        Reconstruction {
            kind: ReconstructionKind::Mesh,
            positions_m: positions,
            normals,
            normal_source: NormalSource::File,
            colors_rgb: Some(colors),
            radii_m: None,
            triangles,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn look_at_points_the_optical_axis_at_the_target() {
        let pose = look_at(DVec3::new(1.0, 0.0, 0.5), DVec3::ZERO);
        let axis = pose.transform_vector3(DVec3::Z);
        assert!(axis.abs_diff_eq(-DVec3::new(1.0, 0.0, 0.5).normalize_or_zero(), 1e-12));
        // y (down) has a negative world z component.
        assert!(pose.transform_vector3(DVec3::Y).z < 0.0);
        assert!((pose.matrix3.determinant() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn mesh_normals_agree_with_winding() {
        let mesh = BoxScene::default().mesh(2);
        for t in &mesh.triangles {
            let [a, b, c] = t.map(|i| mesh.positions_m[i as usize]);
            let face = (b - a).cross(c - a).normalize_or_zero();
            assert!(face.abs_diff_eq(mesh.normals[t[0] as usize], 1e-6));
        }
    }
}
