//! Every visibility reason, each by a constructed case with an obvious answer.

use glam::{DAffine3, DVec3};
use kpa::geometry::render::{PixelWindow, RenderOutputs, render};
use kpa::geometry::visibility::{PreparedKeypoint, VisibilityParams, label_keypoint};
use kpa::model::labels::Visibility;
use kpa::model::{DepthImage, Intrinsics};
use kpa::synth::BoxScene;
use kpa::synth::box_scene::look_at;

const CAMERA: Intrinsics = Intrinsics {
    fx_px: 300.0,
    fy_px: 300.0,
    cx_px: 159.5,
    cy_px: 119.5,
    width_px: 320,
    height_px: 240,
};

struct Case {
    scene: kpa::model::Reconstruction,
    world_from_camera: DAffine3,
}

impl Case {
    /// The box scene seen from the front (−y side), above.
    fn front() -> Self {
        Self {
            scene: BoxScene::default().mesh(20),
            world_from_camera: look_at(DVec3::new(0.0, -0.8, 0.5), DVec3::new(0.0, 0.0, 0.07)),
        }
    }

    fn label(
        &self,
        position_m: DVec3,
        normal: DVec3,
        measured: Option<&DepthImage>,
    ) -> kpa::model::labels::KeypointLabel {
        let camera_from_world = self.world_from_camera.inverse();
        let view = render(
            &self.scene,
            &CAMERA,
            &camera_from_world,
            PixelWindow::full(&CAMERA),
            RenderOutputs::default(),
        );
        label_keypoint(
            &PreparedKeypoint {
                position_m,
                normal,
                directions: Vec::new(),
                annotated_normal: None,
                own_surfels: Vec::new(),
                discs_overhang: false,
            },
            &CAMERA,
            &camera_from_world,
            &view,
            measured,
            &VisibilityParams::default(),
        )
    }
}

const TOP_FRONT_LEFT: DVec3 = DVec3::new(-0.10, -0.075, 0.15);

#[test]
fn a_corner_facing_the_camera_is_visible_at_its_exact_projection() {
    let case = Case::front();
    let normal = DVec3::new(-1.0, -1.0, 1.0).normalize_or_zero();
    let label = case.label(TOP_FRONT_LEFT, normal, None);
    assert_eq!(label.visibility, Visibility::Visible);
    let in_camera = case
        .world_from_camera
        .inverse()
        .transform_point3(TOP_FRONT_LEFT);
    let [u, v] = label.pixel.unwrap();
    assert!((u - (300.0 * in_camera.x / in_camera.z + 159.5)).abs() < 1e-9);
    assert!((v - (300.0 * in_camera.y / in_camera.z + 119.5)).abs() < 1e-9);
    assert!((label.depth_m - in_camera.z).abs() < 1e-12);
}

#[test]
fn the_floor_behind_the_box_is_occluded_by_the_model() {
    let case = Case::front();
    // On the floor just behind the box, on the line of sight through the box.
    let label = case.label(DVec3::new(0.0, 0.12, 0.0), DVec3::Z, None);
    assert_eq!(label.visibility, Visibility::OccludedByModel);
    assert!(label.pixel.is_some());
}

#[test]
fn the_back_corner_is_occluded_by_the_model_before_the_normal_test() {
    let case = Case::front();
    let bottom_back_left = DVec3::new(-0.10, 0.075, 0.0);
    let label = case.label(
        bottom_back_left,
        DVec3::new(-1.0, 1.0, -1.0).normalize_or_zero(),
        None,
    );
    assert_eq!(label.visibility, Visibility::OccludedByModel);
}

#[test]
fn a_surface_seen_edge_on_is_occluded_by_its_normal() {
    // The floor seen by a camera 5 cm above it, looking along it.
    let case = Case {
        scene: BoxScene::default().mesh(20),
        world_from_camera: look_at(DVec3::new(-0.8, -0.8, 0.05), DVec3::new(-0.8, 0.2, 0.05)),
    };
    let on_floor = DVec3::new(-0.8, 0.2, 0.0);
    let label = case.label(on_floor, DVec3::Z, None);
    assert_eq!(label.visibility, Visibility::OccludedBySelf);
    // The same point with a normal facing the camera passes.
    let label = case.label(on_floor, DVec3::new(0.0, -1.0, 0.0), None);
    assert_eq!(label.visibility, Visibility::Visible);
}

#[test]
fn measured_depth_in_front_means_an_unmodelled_occluder_and_noise_does_not() {
    let case = Case::front();
    let normal = DVec3::new(-1.0, -1.0, 1.0).normalize_or_zero();
    let depth = case
        .world_from_camera
        .inverse()
        .transform_point3(TOP_FRONT_LEFT)
        .z as f32;
    let hand = DepthImage {
        width_px: 320,
        height_px: 240,
        depth_m: vec![depth - 0.2; 320 * 240],
    };
    assert_eq!(
        case.label(TOP_FRONT_LEFT, normal, Some(&hand)).visibility,
        Visibility::OccludedByUnmodelled
    );
    let noisy = DepthImage {
        depth_m: vec![depth - 0.01; 320 * 240],
        ..hand.clone()
    };
    assert_eq!(
        case.label(TOP_FRONT_LEFT, normal, Some(&noisy)).visibility,
        Visibility::Visible
    );
    let holes = DepthImage {
        depth_m: vec![0.0; 320 * 240],
        ..hand
    };
    assert_eq!(
        case.label(TOP_FRONT_LEFT, normal, Some(&holes)).visibility,
        Visibility::Visible
    );
}

#[test]
fn a_keypoint_behind_the_camera_never_gets_a_pixel() {
    let case = Case::front();
    let behind = case
        .world_from_camera
        .transform_point3(DVec3::new(0.05, 0.02, -0.3));
    let label = case.label(behind, DVec3::Z, None);
    assert_eq!(label.visibility, Visibility::BehindCamera);
    assert_eq!(label.pixel, None);
    assert!(label.depth_m < 0.0);
    // On the camera plane itself.
    let beside = case
        .world_from_camera
        .transform_point3(DVec3::new(0.3, 0.0, 0.0));
    assert_eq!(case.label(beside, DVec3::Z, None).pixel, None);
}

#[test]
fn a_keypoint_beside_the_view_is_outside_the_image() {
    let case = Case::front();
    let aside = case
        .world_from_camera
        .transform_point3(DVec3::new(2.0, 0.0, 1.0));
    let label = case.label(aside, DVec3::Z, None);
    assert_eq!(label.visibility, Visibility::OutsideImage);
    assert!(label.pixel.unwrap()[0] > 319.5);
}

/// A surfel map of three discs near the origin: one of its own surface reaching it, one
/// whose disc reaches into the normal test's radius from outside it, and one far off.
fn three_surfels() -> kpa::model::Reconstruction {
    use glam::Vec3;
    kpa::model::Reconstruction {
        kind: kpa::model::ReconstructionKind::Surfels,
        positions_m: vec![
            Vec3::new(0.0, 0.0, 0.004),
            Vec3::new(0.0, 0.019, 0.0),
            Vec3::new(0.0, 0.025, 0.0),
        ],
        normals: vec![Vec3::Z, Vec3::NEG_Y, Vec3::NEG_Y],
        normal_source: kpa::model::reconstruction::NormalSource::File,
        colors_rgb: None,
        radii_m: Some(vec![0.005, 0.006, 0.006]),
        triangles: Vec::new(),
    }
}

#[test]
fn a_keypoints_own_surfels_are_the_discs_reaching_into_its_normal_radius() {
    let surface =
        kpa::geometry::keypoint_normals::keypoint_surface(&three_surfels(), DVec3::ZERO, 0.015);
    assert!((surface.radius_m - 0.015).abs() < 1e-9);
    // 19 mm away with a 6 mm radius reaches to 13 mm; 25 mm away only to 19 mm.
    assert_eq!(surface.own_surfels, vec![0, 1]);
}

#[test]
fn a_disc_of_the_keypoints_own_surface_in_front_of_it_does_not_hide_it() {
    // The 2 × 2 pixels around the keypoint all show a surfel 1.5 cm nearer than it, as
    // a disc overhanging an edge just in front of the keypoint does at a grazing angle.
    let case = Case::front();
    let camera_from_world = case.world_from_camera.inverse();
    let position_m = TOP_FRONT_LEFT;
    let in_camera = camera_from_world.transform_point3(position_m);
    let pixel = CAMERA.project(in_camera).unwrap();
    let (u0, v0) = (pixel.x.floor() as u32, pixel.y.floor() as u32);
    let view = kpa::geometry::render::RenderedView {
        window: PixelWindow {
            u0,
            v0,
            width: 2,
            height: 2,
        },
        depth_m: vec![(in_camera.z - 0.015) as f32; 4],
        face_ids: vec![7; 4],
        normals: None,
        colors: None,
    };
    let towards_camera = DVec3::new(0.0, -1.0, 1.0).normalize_or_zero();
    let label = |own_surfels: Vec<u32>, normal: DVec3| {
        let keypoint = PreparedKeypoint {
            position_m,
            normal,
            directions: Vec::new(),
            annotated_normal: None,
            own_surfels,
            discs_overhang: true,
        };
        label_keypoint(
            &keypoint,
            &CAMERA,
            &camera_from_world,
            &view,
            None,
            &VisibilityParams::default(),
        )
        .visibility
    };
    // A face of the keypoint faces the camera: its own surface, convex there, cannot be
    // in front of it, so the disc is an overhang.
    assert_eq!(label(vec![3, 7, 9], towards_camera), Visibility::Visible);
    // Not one of its own discs, or none of its faces towards the camera: an occluder.
    assert_eq!(
        label(vec![3, 9], towards_camera),
        Visibility::OccludedByModel
    );
    assert_eq!(
        label(Vec::new(), towards_camera),
        Visibility::OccludedByModel
    );
    assert_eq!(
        label(vec![3, 7, 9], -towards_camera),
        Visibility::OccludedByModel
    );
}

#[test]
fn on_a_surfel_map_an_occluder_the_sensor_does_not_see_does_not_hide_the_keypoint() {
    // The 2 × 2 pixels around the keypoint all show a disc 1.5 cm nearer than it, not of
    // its own surface (an overhang from a surface farther away).
    let case = Case::front();
    let camera_from_world = case.world_from_camera.inverse();
    let position_m = TOP_FRONT_LEFT;
    let in_camera = camera_from_world.transform_point3(position_m);
    let pixel = CAMERA.project(in_camera).unwrap();
    let (u0, v0) = (pixel.x.floor() as u32, pixel.y.floor() as u32);
    let view = kpa::geometry::render::RenderedView {
        window: PixelWindow {
            u0,
            v0,
            width: 2,
            height: 2,
        },
        depth_m: vec![(in_camera.z - 0.015) as f32; 4],
        face_ids: vec![7; 4],
        normals: None,
        colors: None,
    };
    let measured = |offset_m: f64| {
        let (w, h) = (CAMERA.width_px, CAMERA.height_px);
        let mut depth_m = vec![0.0f32; (w * h) as usize];
        depth_m[(v0 * w + u0 + 1) as usize] = (in_camera.z + offset_m) as f32;
        kpa::model::DepthImage {
            width_px: w,
            height_px: h,
            depth_m,
        }
    };
    let label = |discs_overhang: bool, measured: Option<&kpa::model::DepthImage>| {
        let keypoint = PreparedKeypoint {
            position_m,
            normal: DVec3::new(0.0, -1.0, 1.0).normalize_or_zero(),
            directions: Vec::new(),
            annotated_normal: None,
            own_surfels: Vec::new(),
            discs_overhang,
        };
        label_keypoint(
            &keypoint,
            &CAMERA,
            &camera_from_world,
            &view,
            measured,
            &VisibilityParams::default(),
        )
        .visibility
    };
    // The sensor measures the keypoint's own depth at one of its pixels (4 mm off): seen.
    assert_eq!(label(true, Some(&measured(0.004))), Visibility::Visible);
    // The sensor measures the occluder, or nothing: occluded.
    assert_eq!(
        label(true, Some(&measured(-0.015))),
        Visibility::OccludedByModel
    );
    assert_eq!(label(true, None), Visibility::OccludedByModel);
    // A mesh's occluder is real whatever the sensor says.
    assert_eq!(
        label(false, Some(&measured(0.004))),
        Visibility::OccludedByModel
    );
    // And the rule can be turned off.
    let keypoint = PreparedKeypoint {
        position_m,
        normal: DVec3::new(0.0, -1.0, 1.0).normalize_or_zero(),
        directions: Vec::new(),
        annotated_normal: None,
        own_surfels: Vec::new(),
        discs_overhang: true,
    };
    let off = VisibilityParams {
        measured_confirms_visible: false,
        ..VisibilityParams::default()
    };
    assert_eq!(
        label_keypoint(
            &keypoint,
            &CAMERA,
            &camera_from_world,
            &view,
            Some(&measured(0.004)),
            &off
        )
        .visibility,
        Visibility::OccludedByModel
    );
}
