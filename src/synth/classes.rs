//! Procedural objects that look like each built-in class, at tabletop size, with their
//! keypoints placed on the surface. Object frame as the class schemas describe it: x
//! right, y front, z up, origin at the centre of the base on the ground.

use glam::{Mat3, Vec3};

use crate::synth::mesh_builder::MeshBuilder;

/// A built object: its mesh (object frame) and its keypoints by schema name.
#[derive(Debug, Clone)]
pub struct SyntheticObject {
    /// Class name.
    pub class: String,
    /// The surface.
    pub mesh: MeshBuilder,
    /// (name, position in the object frame, metres), in the schema's order.
    pub keypoints: Vec<(String, Vec3)>,
}

/// Classes `synthetic_object` can build.
pub const SYNTHETIC_CLASSES: [&str; 8] = [
    "barrel",
    "barrier",
    "crate",
    "gas_can",
    "czech_hedgehog",
    "robot",
    "car",
    "keyboard",
];

fn named(points: &[(&str, Vec3)]) -> Vec<(String, Vec3)> {
    points.iter().map(|(n, p)| ((*n).to_owned(), *p)).collect()
}

/// Cube-order corners (bit 0: x, bit 1: y, bit 2: z) of the box `min..max`.
fn corners(min: Vec3, max: Vec3) -> [Vec3; 8] {
    std::array::from_fn(|i| {
        Vec3::new(
            if i & 1 == 0 { min.x } else { max.x },
            if i & 2 == 0 { min.y } else { max.y },
            if i & 4 == 0 { min.z } else { max.z },
        )
    })
}

/// The eight corner keypoints of a box, in the schemas' order: bottom front left/right,
/// bottom back left/right, top front left/right, top back left/right (front = +y).
fn box_corner_keypoints(c: &[Vec3; 8]) -> Vec<(&'static str, Vec3)> {
    vec![
        ("bottom_front_left", c[2]),
        ("bottom_front_right", c[3]),
        ("bottom_back_left", c[0]),
        ("bottom_back_right", c[1]),
        ("top_front_left", c[6]),
        ("top_front_right", c[7]),
        ("top_back_left", c[4]),
        ("top_back_right", c[5]),
    ]
}

/// Builds the object of a class, or `None` for a class without a generator.
#[must_use]
pub fn synthetic_object(class: &str) -> Option<SyntheticObject> {
    let mut mesh = MeshBuilder::new();
    let keypoints = match class {
        "barrel" => build_barrel(&mut mesh),
        "barrier" => build_barrier(&mut mesh),
        "crate" => build_crate(&mut mesh),
        "gas_can" => build_gas_can(&mut mesh),
        "czech_hedgehog" => build_czech_hedgehog(&mut mesh),
        "robot" => build_robot(&mut mesh),
        "car" => build_car(&mut mesh),
        "keyboard" => build_keyboard(&mut mesh),
        _ => return None,
    };
    Some(SyntheticObject {
        class: class.to_owned(),
        mesh,
        keypoints,
    })
}

/// The barrel's mesh (added to `mesh`) and its keypoints.
fn build_barrel(mesh: &mut MeshBuilder) -> Vec<(String, Vec3)> {
    let (r, h) = (0.12, 0.36);
    mesh.cylinder(
        Vec3::ZERO,
        Vec3::new(0.0, 0.0, h),
        r,
        32,
        Vec3::X,
        [30, 80, 160],
    );
    // Two raised hoops and a bung, for shape.
    for z in [0.12, 0.24] {
        mesh.cylinder(
            Vec3::new(0.0, 0.0, z - 0.006),
            Vec3::new(0.0, 0.0, z + 0.006),
            r + 0.006,
            32,
            Vec3::X,
            [20, 60, 130],
        );
    }
    mesh.cylinder(
        Vec3::new(0.05, 0.05, h),
        Vec3::new(0.05, 0.05, h + 0.012),
        0.018,
        12,
        Vec3::X,
        [200, 200, 200],
    );
    named(&[
        ("top_rim_front", Vec3::new(0.0, r, h)),
        ("top_rim_back", Vec3::new(0.0, -r, h)),
        ("top_rim_left", Vec3::new(-r, 0.0, h)),
        ("top_rim_right", Vec3::new(r, 0.0, h)),
        ("bottom_rim_left", Vec3::new(-r, 0.0, 0.0)),
        ("bottom_rim_right", Vec3::new(r, 0.0, 0.0)),
    ])
}

/// The keyboard's mesh (added to `mesh`) and its keypoints: a 44 × 15 × 1.8 cm slab with
/// five rows of keys 6 mm high on a 19 mm pitch (flat but for small bumps).
fn build_keyboard(mesh: &mut MeshBuilder) -> Vec<(String, Vec3)> {
    let (min, max) = (Vec3::new(-0.22, -0.075, 0.0), Vec3::new(0.22, 0.075, 0.018));
    mesh.aligned_box(min, max, [225, 225, 220], 4);
    let (pitch, key, height) = (0.019, 0.015, 0.006);
    for row in 0..5 {
        let y = -0.05 + pitch * row as f32;
        for column in 0..21 {
            let x = -0.19 + pitch * column as f32;
            mesh.aligned_box(
                Vec3::new(x - key / 2.0, y - key / 2.0, max.z),
                Vec3::new(x + key / 2.0, y + key / 2.0, max.z + height),
                [200, 200, 195],
                1,
            );
        }
    }
    named(&box_corner_keypoints(&corners(min, max)))
}

/// The barrier's mesh (added to `mesh`) and its keypoints.
fn build_barrier(mesh: &mut MeshBuilder) -> Vec<(String, Vec3)> {
    let (half_length, base, top, h) = (0.25, 0.08, 0.03, 0.20);
    let c = [
        Vec3::new(-half_length, -base, 0.0),
        Vec3::new(half_length, -base, 0.0),
        Vec3::new(-half_length, base, 0.0),
        Vec3::new(half_length, base, 0.0),
        Vec3::new(-half_length, -top, h),
        Vec3::new(half_length, -top, h),
        Vec3::new(-half_length, top, h),
        Vec3::new(half_length, top, h),
    ];
    mesh.hexahedron(c, [220, 220, 210], 4);
    let mut points = box_corner_keypoints(&c);
    points.push(("top_center", Vec3::new(0.0, 0.0, h)));
    named(&points)
}

/// The crate's mesh (added to `mesh`) and its keypoints.
fn build_crate(mesh: &mut MeshBuilder) -> Vec<(String, Vec3)> {
    let (min, max) = (Vec3::new(-0.18, -0.13, 0.0), Vec3::new(0.18, 0.13, 0.22));
    mesh.aligned_box(min, max, [150, 110, 60], 3);
    let (hx, hy, hz) = (0.025, 0.06, 0.17);
    mesh.aligned_box(
        Vec3::new(min.x - hx, -hy, hz - 0.012),
        Vec3::new(min.x, hy, hz),
        [90, 60, 30],
        1,
    );
    mesh.aligned_box(
        Vec3::new(max.x, -hy, hz - 0.012),
        Vec3::new(max.x + hx, hy, hz),
        [90, 60, 30],
        1,
    );
    let mut points = box_corner_keypoints(&corners(min, max));
    points.extend([
        ("handle_left_front", Vec3::new(min.x - hx, hy, hz)),
        ("handle_left_back", Vec3::new(min.x - hx, -hy, hz)),
        ("handle_right_front", Vec3::new(max.x + hx, hy, hz)),
        ("handle_right_back", Vec3::new(max.x + hx, -hy, hz)),
    ]);
    named(&points)
}

/// The gas can's mesh (added to `mesh`) and its keypoints.
fn build_gas_can(mesh: &mut MeshBuilder) -> Vec<(String, Vec3)> {
    let (min, max) = (Vec3::new(-0.06, -0.15, 0.0), Vec3::new(0.06, 0.15, 0.34));
    mesh.aligned_box(min, max, [190, 30, 30], 3);
    let handle_top = max.z + 0.05;
    mesh.aligned_box(
        Vec3::new(-0.015, -0.12, max.z),
        Vec3::new(0.015, 0.0, handle_top),
        [160, 25, 25],
        1,
    );
    let spout_base = Vec3::new(0.0, 0.11, max.z);
    let spout_tip = spout_base + Vec3::new(0.0, 0.06, 0.08);
    mesh.cylinder(spout_base, spout_tip, 0.015, 12, Vec3::X, [40, 40, 40]);
    let mut points = box_corner_keypoints(&corners(min, max));
    points.extend([
        ("spout_tip", spout_tip),
        ("handle_center", Vec3::new(0.0, -0.06, handle_top)),
    ]);
    named(&points)
}

/// The czech hedgehog's mesh (added to `mesh`) and its keypoints.
fn build_czech_hedgehog(mesh: &mut MeshBuilder) -> Vec<(String, Vec3)> {
    let half_length = 0.225;
    // Rotate the x, y, z axes so that (1, 1, 1) points up: three ends rest below.
    let up = Vec3::ONE.normalize_or_zero();
    let rotation = Mat3::from_quat(glam::Quat::from_rotation_arc(up, Vec3::Z));
    let lift = half_length / 3.0_f32.sqrt() + 0.02;
    let centre = Vec3::new(0.0, 0.0, lift);
    let mut points = Vec::new();
    for (axis, name) in [(Vec3::X, "a"), (Vec3::Y, "b"), (Vec3::Z, "c")] {
        let half = Vec3::splat(0.015) + axis * (half_length - 0.015);
        mesh.cuboid(centre, half, rotation, [70, 70, 75], 4);
        let end = rotation * axis * half_length;
        let (top, bottom) = if end.z > 0.0 {
            (end, -end)
        } else {
            (-end, end)
        };
        // The centre of each beam's end face.
        points.push((format!("beam_{name}_top"), centre + top));
        points.push((format!("beam_{name}_bottom"), centre + bottom));
    }
    // Rest the lowest ends on the ground.
    let lowest = mesh.bounds().0.z;
    mesh.transform(|p| p - Vec3::new(0.0, 0.0, lowest));
    for p in &mut points {
        p.1.z -= lowest;
    }
    points
}

/// The robot's mesh (added to `mesh`) and its keypoints.
fn build_robot(mesh: &mut MeshBuilder) -> Vec<(String, Vec3)> {
    let (min, max) = (Vec3::new(-0.15, -0.20, 0.05), Vec3::new(0.15, 0.20, 0.15));
    mesh.aligned_box(min, max, [80, 90, 70], 3);
    let (wheel_r, wheel_y) = (0.05, 0.13);
    for x in [-1.0f32, 1.0] {
        for y in [-1.0f32, 1.0] {
            let inner = Vec3::new(x * 0.15, y * wheel_y, wheel_r);
            mesh.cylinder(
                inner,
                inner + Vec3::new(x * 0.04, 0.0, 0.0),
                wheel_r,
                24,
                Vec3::Z,
                [25, 25, 25],
            );
        }
    }
    mesh.aligned_box(
        Vec3::new(-0.015, -0.115, 0.15),
        Vec3::new(0.015, -0.085, 0.40),
        [120, 120, 120],
        1,
    );
    mesh.aligned_box(
        Vec3::new(-0.04, -0.13, 0.40),
        Vec3::new(0.04, -0.07, 0.45),
        [30, 30, 160],
        1,
    );
    named(&[
        ("wheel_front_left", Vec3::new(-0.19, wheel_y, wheel_r)),
        ("wheel_front_right", Vec3::new(0.19, wheel_y, wheel_r)),
        ("wheel_back_left", Vec3::new(-0.19, -wheel_y, wheel_r)),
        ("wheel_back_right", Vec3::new(0.19, -wheel_y, wheel_r)),
        ("chassis_top_front_left", Vec3::new(min.x, max.y, max.z)),
        ("chassis_top_front_right", Vec3::new(max.x, max.y, max.z)),
        ("chassis_top_back_left", Vec3::new(min.x, min.y, max.z)),
        ("chassis_top_back_right", Vec3::new(max.x, min.y, max.z)),
        ("bumper_front_center", Vec3::new(0.0, max.y, 0.10)),
        ("mast_top", Vec3::new(0.0, -0.10, 0.45)),
        ("sensor_head_front", Vec3::new(0.0, -0.07, 0.425)),
    ])
}

/// The car's mesh (added to `mesh`) and its keypoints.
fn build_car(mesh: &mut MeshBuilder) -> Vec<(String, Vec3)> {
    let (body_min, body_max) = (Vec3::new(-0.09, -0.21, 0.03), Vec3::new(0.09, 0.21, 0.10));
    mesh.aligned_box(body_min, body_max, [180, 20, 40], 3);
    let cabin = [
        Vec3::new(-0.085, -0.11, 0.10),
        Vec3::new(0.085, -0.11, 0.10),
        Vec3::new(-0.085, 0.10, 0.10),
        Vec3::new(0.085, 0.10, 0.10),
        Vec3::new(-0.07, -0.06, 0.16),
        Vec3::new(0.07, -0.06, 0.16),
        Vec3::new(-0.07, 0.05, 0.16),
        Vec3::new(0.07, 0.05, 0.16),
    ];
    mesh.hexahedron(cabin, [120, 160, 200], 2);
    let wheel_r = 0.035;
    for x in [-1.0f32, 1.0] {
        for y in [-0.13f32, 0.13] {
            let inner = Vec3::new(x * 0.07, y, wheel_r);
            mesh.cylinder(
                inner,
                inner + Vec3::new(x * 0.03, 0.0, 0.0),
                wheel_r,
                20,
                Vec3::Z,
                [20, 20, 20],
            );
        }
    }
    named(&[
        ("left_front_wheel", Vec3::new(-0.10, 0.13, wheel_r)),
        ("left_back_wheel", Vec3::new(-0.10, -0.13, wheel_r)),
        ("right_front_wheel", Vec3::new(0.10, 0.13, wheel_r)),
        ("right_back_wheel", Vec3::new(0.10, -0.13, wheel_r)),
        ("upper_left_windshield", cabin[6]),
        ("upper_right_windshield", cabin[7]),
        ("upper_left_rearwindow", cabin[4]),
        ("upper_right_rearwindow", cabin[5]),
        ("left_front_light", Vec3::new(-0.07, body_max.y, 0.08)),
        ("right_front_light", Vec3::new(0.07, body_max.y, 0.08)),
        ("left_back_trunk", Vec3::new(-0.07, body_min.y, body_max.z)),
        ("right_back_trunk", Vec3::new(0.07, body_min.y, body_max.z)),
    ])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::surface_normal::surface_normal_near;
    use crate::io::class_schema::ClassLibrary;

    #[test]
    fn every_class_has_its_schemas_keypoints_in_order_on_its_surface() {
        let library = ClassLibrary::built_in();
        for class in SYNTHETIC_CLASSES {
            let object = synthetic_object(class).unwrap();
            let schema = library.get(class).unwrap();
            let names: Vec<&str> = object.keypoints.iter().map(|k| k.0.as_str()).collect();
            assert_eq!(names, schema.keypoints, "{class}");
            let mesh = object.mesh.build();
            for (name, position) in &object.keypoints {
                let (_, distance) = surface_normal_near(&mesh, *position).unwrap();
                assert!(
                    distance < 1e-5,
                    "{class}/{name} is {distance} m off the surface"
                );
            }
            let lowest = mesh
                .positions_m
                .iter()
                .map(|p| p.z)
                .fold(f32::INFINITY, f32::min);
            assert!(
                lowest.abs() < 1e-4,
                "{class} must stand on the ground, lowest z {lowest}"
            );
        }
    }
}
