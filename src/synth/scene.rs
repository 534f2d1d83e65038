//! The synthetic scene: an object of a class standing on a textured table, a few clutter
//! items around it that hide it from part of the camera loop, a floor below, and a
//! "hand" that is not in the reconstruction and passes in front of the camera for part of
//! the sequence.
//!
//! World frame: z up, the table top at z = 0, the object's base centred at the origin.

use glam::{DAffine3, DVec3, Mat3, Vec3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::model::Reconstruction;
use crate::synth::classes::synthetic_object;
use crate::synth::mesh_builder::MeshBuilder;

/// Table top half extents, metres.
pub const TABLE_HALF_SIZE_M: (f32, f32) = (0.65, 0.5);
/// Height of the table top above the floor, metres.
pub const TABLE_HEIGHT_M: f32 = 0.75;

/// A built scene.
#[derive(Debug, Clone)]
pub struct SyntheticScene {
    /// The class of the object.
    pub class: String,
    /// Everything a reconstruction would hold: table, floor, clutter, object. World frame.
    pub reconstruction: Reconstruction,
    /// The object alone, world frame (for its true box).
    pub object: Reconstruction,
    /// The object's pose on the table.
    pub world_from_object: DAffine3,
    /// The object's keypoints in the world frame, in the schema's order.
    pub keypoints_m: Vec<(String, DVec3)>,
    /// Centre of the object's bounding box, world frame: what the camera looks at.
    pub object_centre_m: DVec3,
    /// The hand, in the camera frame of the frames that see it, moved by
    /// [`SyntheticScene::hand_at`].
    pub hand: Reconstruction,
    /// Where the table's frame (z up, table top at z = 0, the object's base at the
    /// origin) lies in the world: the identity unless [`SyntheticScene::move_world`] moved it.
    pub world_from_table: DAffine3,
}

impl SyntheticScene {
    /// Builds the scene for `class` (`None` when no generator exists for it).
    #[must_use]
    pub fn new(class: &str, rng: &mut ChaCha8Rng) -> Option<Self> {
        let object = synthetic_object(class)?;
        let yaw: f32 = rng.random_range(0.0..std::f32::consts::TAU);
        let rotation = Mat3::from_rotation_z(yaw);
        let mut object_mesh = object.mesh.clone();
        object_mesh.transform(|p| rotation * p);
        let keypoints_m = object
            .keypoints
            .iter()
            .map(|(name, p)| (name.clone(), (rotation * *p).as_dvec3()))
            .collect();
        let (lo, hi) = object_mesh.bounds();
        let object_centre_m = ((lo + hi) / 2.0).as_dvec3();

        let mut scene = MeshBuilder::new();
        // Table top with a wood-like random texture, and legs.
        let (tx, ty) = TABLE_HALF_SIZE_M;
        let mut table = MeshBuilder::new();
        table.aligned_box(
            Vec3::new(-tx, -ty, -0.03),
            Vec3::new(tx, ty, 0.0),
            [160, 120, 80],
            24,
        );
        let grain: f32 = rng.random_range(0.0..10.0);
        table.recolor(|p, c| {
            let stripe = 0.5 + 0.5 * (40.0 * p.x + 6.0 * (9.0 * p.y + grain).sin()).sin();
            c.map(|v| (f32::from(v) * (0.8 + 0.3 * stripe)).min(255.0) as u8)
        });
        scene.append(&table);
        for (x, y) in [(-1.0f32, -1.0f32), (1.0, -1.0), (-1.0, 1.0), (1.0, 1.0)] {
            let centre = Vec3::new(x * (tx - 0.06), y * (ty - 0.06), -TABLE_HEIGHT_M / 2.0);
            scene.aligned_box(
                centre - Vec3::new(0.025, 0.025, TABLE_HEIGHT_M / 2.0 - 0.03),
                centre + Vec3::new(0.025, 0.025, TABLE_HEIGHT_M / 2.0 - 0.03),
                [90, 70, 50],
                1,
            );
        }
        let mut floor = MeshBuilder::new();
        floor.aligned_box(
            Vec3::new(-2.0, -2.0, -TABLE_HEIGHT_M - 0.05),
            Vec3::new(2.0, 2.0, -TABLE_HEIGHT_M),
            [120, 120, 125],
            16,
        );
        floor.recolor(|p, c| {
            let tile = ((p.x / 0.25).floor() + (p.y / 0.25).floor()) as i64;
            if tile.rem_euclid(2) == 0 {
                c
            } else {
                c.map(|v| v / 2)
            }
        });
        scene.append(&floor);
        // Clutter: boxes and cylinders around the object, on the table.
        for _ in 0..3 {
            let angle: f32 = rng.random_range(0.0..std::f32::consts::TAU);
            let distance: f32 = rng.random_range(0.36..0.5);
            let half: Vec3 = Vec3::new(
                rng.random_range(0.03..0.07),
                rng.random_range(0.03..0.07),
                rng.random_range(0.04..0.15),
            );
            let x = (distance * angle.cos()).clamp(-tx + half.x, tx - half.x);
            let y = (distance * angle.sin()).clamp(-ty + half.y, ty - half.y);
            let color = [
                rng.random_range(40..230),
                rng.random_range(40..230),
                rng.random_range(40..230),
            ];
            if rng.random::<bool>() {
                scene.cuboid(
                    Vec3::new(x, y, half.z),
                    half,
                    Mat3::from_rotation_z(rng.random_range(0.0..3.0)),
                    color,
                    2,
                );
            } else {
                scene.cylinder(
                    Vec3::new(x, y, 0.0),
                    Vec3::new(x, y, 2.0 * half.z),
                    half.x,
                    24,
                    Vec3::X,
                    color,
                );
            }
        }
        scene.append(&object_mesh);
        let mut hand = MeshBuilder::new();
        hand.aligned_box(
            Vec3::new(-0.035, -0.09, -0.02),
            Vec3::new(0.035, 0.09, 0.02),
            [210, 160, 130],
            2,
        );
        Some(Self {
            class: class.to_owned(),
            reconstruction: scene.build(),
            object: object_mesh.build(),
            world_from_object: DAffine3::from_mat3(glam::DMat3::from_rotation_z(f64::from(yaw))),
            keypoints_m,
            object_centre_m,
            hand: hand.build(),
            world_from_table: DAffine3::IDENTITY,
        })
    }

    /// Moves everything in the world frame (reconstruction, object, keypoints) by
    /// `motion`; the hand stays in the camera frame.
    pub fn move_world(&mut self, motion: DAffine3) {
        let rotation = motion.matrix3.as_mat3();
        let moved = |r: &mut Reconstruction| {
            for p in &mut r.positions_m {
                *p = motion.transform_point3(p.as_dvec3()).as_vec3();
            }
            for n in &mut r.normals {
                *n = rotation * *n;
            }
        };
        moved(&mut self.reconstruction);
        moved(&mut self.object);
        self.world_from_object = motion * self.world_from_object;
        for (_, p) in &mut self.keypoints_m {
            *p = motion.transform_point3(*p);
        }
        self.object_centre_m = motion.transform_point3(self.object_centre_m);
        self.world_from_table = motion * self.world_from_table;
    }

    /// The annotation a user would have made: the object's true keypoints, normals left
    /// to be computed from the reconstruction.
    #[must_use]
    pub fn annotation(&self, instance: &str) -> crate::model::annotation::Annotation {
        use crate::model::annotation::{AnnotatedKeypoint, AnnotatedObject, Annotation};
        Annotation {
            objects: vec![AnnotatedObject {
                class: self.class.clone(),
                instance: instance.to_owned(),
                keypoints: self
                    .keypoints_m
                    .iter()
                    .map(|(name, p)| AnnotatedKeypoint {
                        name: name.clone(),
                        position_m: p.to_array(),
                        normal: None,
                        extra: serde_json::Map::new(),
                    })
                    .collect(),
                extra: serde_json::Map::new(),
            }],
            ..Annotation::default()
        }
    }

    /// The hand's pose in the camera frame at `progress` ∈ [0, 1] of its pass: 45 cm in
    /// front of the camera, sweeping from right to left across the view.
    #[must_use]
    pub fn hand_at(progress: f64) -> DAffine3 {
        DAffine3::from_translation(DVec3::new(0.14 - 0.28 * progress, 0.03, 0.45))
    }
}
