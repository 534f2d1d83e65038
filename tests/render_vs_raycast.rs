//! The z-buffer renderer against independent truth: parry's BVH ray casting on the same
//! mesh, and brute-force ray/disc intersection for surfel maps.

use glam::{DAffine3, DVec3, Vec3};
use kpa::geometry::render::{NO_FACE, PixelWindow, RenderOutputs, render};
use kpa::model::reconstruction::NormalSource;
use kpa::model::{Intrinsics, Reconstruction, ReconstructionKind};
use kpa::synth::box_scene::look_at;
use parry3d::query::{Ray, RayCast};
use parry3d::shape::TriMesh;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const CAMERA: Intrinsics = Intrinsics {
    fx_px: 300.0,
    fy_px: 300.0,
    cx_px: 159.5,
    cy_px: 119.5,
    width_px: 320,
    height_px: 240,
};

/// A bumpy sphere on a wavy ground sheet: curved, self-occluding, with silhouettes.
fn bumpy_scene(rng: &mut ChaCha8Rng) -> Reconstruction {
    let mut positions = Vec::new();
    let mut triangles = Vec::new();
    let (rings, segments) = (40u32, 80u32);
    let phases: [f32; 3] = [rng.random(), rng.random(), rng.random()];
    for i in 0..=rings {
        let theta = std::f32::consts::PI * i as f32 / rings as f32;
        for j in 0..segments {
            let phi = std::f32::consts::TAU * j as f32 / segments as f32;
            let r = 0.25
                * (1.0
                    + 0.08
                        * (5.0 * phi + 6.0 * phases[0]).sin()
                        * (4.0 * theta + 6.0 * phases[1]).sin());
            positions.push(Vec3::new(
                r * theta.sin() * phi.cos(),
                r * theta.sin() * phi.sin(),
                0.3 + r * theta.cos(),
            ));
        }
    }
    for i in 0..rings {
        for j in 0..segments {
            let a = i * segments + j;
            let b = i * segments + (j + 1) % segments;
            triangles.push([a, a + segments, b]);
            triangles.push([b, a + segments, b + segments]);
        }
    }
    let base = positions.len() as u32;
    let n = 60u32;
    for i in 0..=n {
        for j in 0..=n {
            let (x, y) = (
                -1.5 + 3.0 * i as f32 / n as f32,
                -1.5 + 3.0 * j as f32 / n as f32,
            );
            positions.push(Vec3::new(
                x,
                y,
                0.03 * (3.0 * x + phases[2]).sin() * (2.0 * y).cos(),
            ));
        }
    }
    for i in 0..n {
        for j in 0..n {
            let a = base + i * (n + 1) + j;
            triangles.push([a, a + n + 1, a + 1]);
            triangles.push([a + 1, a + n + 1, a + n + 2]);
        }
    }
    let normals = kpa::geometry::normals::vertex_normals_from_faces(&positions, &triangles);
    Reconstruction {
        kind: ReconstructionKind::Mesh,
        positions_m: positions,
        normals,
        normal_source: NormalSource::ComputedFromFaces,
        colors_rgb: None,
        radii_m: None,
        triangles,
    }
}

fn random_camera(rng: &mut ChaCha8Rng) -> DAffine3 {
    let distance: f64 = rng.random_range(0.6..2.0);
    let azimuth = rng.random_range(0.0..std::f64::consts::TAU);
    let elevation: f64 = rng.random_range(0.2..1.2);
    let eye = DVec3::new(
        distance * elevation.cos() * azimuth.cos(),
        distance * elevation.cos() * azimuth.sin(),
        0.3 + distance * elevation.sin(),
    );
    let target = DVec3::new(
        rng.random_range(-0.1..0.1),
        rng.random_range(-0.1..0.1),
        rng.random_range(0.2..0.4),
    );
    look_at(eye, target)
}

/// Depth by ray casting every pixel centre; 0 where the ray misses.
fn ray_cast_depth(mesh: &TriMesh, world_from_camera: &DAffine3) -> Vec<f32> {
    let origin = world_from_camera.translation.as_vec3();
    let mut depth = vec![0.0f32; (CAMERA.width_px * CAMERA.height_px) as usize];
    for v in 0..CAMERA.height_px {
        for u in 0..CAMERA.width_px {
            let ray_in_camera = CAMERA.unproject(glam::DVec2::new(f64::from(u), f64::from(v)), 1.0);
            // With z = 1 in the camera frame the time of impact is the depth.
            let direction = world_from_camera.transform_vector3(ray_in_camera).as_vec3();
            if let Some(t) = mesh.cast_local_ray(&Ray::new(origin, direction), 100.0, false) {
                depth[(v * CAMERA.width_px + u) as usize] = t;
            }
        }
    }
    depth
}

/// Pixels whose 4-neighbours all agree with them on hit or miss and lie within 2% in
/// depth: away from silhouettes and depth jumps.
fn non_edge_pixels(depth: &[f32]) -> Vec<usize> {
    let (w, h) = (CAMERA.width_px as usize, CAMERA.height_px as usize);
    let mut pixels = Vec::new();
    for v in 1..h - 1 {
        for u in 1..w - 1 {
            let i = v * w + u;
            let centre = depth[i];
            let smooth = [i - 1, i + 1, i - w, i + w].iter().all(|&j| {
                let d = depth[j];
                (centre == 0.0) == (d == 0.0)
                    && (centre == 0.0 || (d - centre).abs() <= 0.02 * centre)
            });
            if smooth {
                pixels.push(i);
            }
        }
    }
    pixels
}

#[test]
fn rendered_mesh_depth_matches_bvh_ray_casting_on_random_poses() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let scene = bumpy_scene(&mut rng);
    let mesh = TriMesh::new(scene.positions_m.clone(), scene.triangles.clone()).unwrap();
    let mut compared = 0usize;
    let mut agreeing = 0usize;
    for _ in 0..6 {
        let world_from_camera = random_camera(&mut rng);
        let truth = ray_cast_depth(&mesh, &world_from_camera);
        let view = render(
            &scene,
            &CAMERA,
            &world_from_camera.inverse(),
            PixelWindow::full(&CAMERA),
            RenderOutputs::default(),
        );
        for i in non_edge_pixels(&truth) {
            compared += 1;
            let (t, r) = (truth[i], view.depth_m[i]);
            let agree = if t == 0.0 {
                r == 0.0
            } else {
                (r - t).abs() <= 1e-5 * t
            };
            agreeing += usize::from(agree);
        }
    }
    let fraction = agreeing as f64 / compared as f64;
    assert!(compared > 300_000, "{compared}");
    assert!(
        fraction >= 0.999,
        "{agreeing} of {compared} pixels agree ({fraction})"
    );
}

#[test]
fn a_crop_window_renders_the_same_pixels_as_the_full_image() {
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let scene = bumpy_scene(&mut rng);
    let camera_from_world = random_camera(&mut rng).inverse();
    let outputs = RenderOutputs {
        normals: true,
        colors: false,
        ..RenderOutputs::default()
    };
    let full = render(
        &scene,
        &CAMERA,
        &camera_from_world,
        PixelWindow::full(&CAMERA),
        outputs,
    );
    let window = PixelWindow {
        u0: 101,
        v0: 37,
        width: 90,
        height: 61,
    };
    let crop = render(&scene, &CAMERA, &camera_from_world, window, outputs);
    let mut same_face = 0;
    for v in 0..window.height {
        for u in 0..window.width {
            let i = (v * window.width + u) as usize;
            let j = ((v + window.v0) * CAMERA.width_px + u + window.u0) as usize;
            // The window shifts the principal point: rounding differs in the last bits.
            assert!(
                (crop.depth_m[i] - full.depth_m[j]).abs() <= 1e-5 * full.depth_m[j],
                "{} vs {}",
                crop.depth_m[i],
                full.depth_m[j]
            );
            same_face += usize::from(crop.face_ids[i] == full.face_ids[j]);
        }
    }
    // Only pixel centres exactly on a shared triangle edge may pick the other triangle.
    assert!(
        same_face as f64 >= 0.995 * window.len() as f64,
        "{same_face} of {}",
        window.len()
    );
    // Normals face the camera where the surface is seen from its front side.
    let normals = full.normals.unwrap();
    let front = (0..normals.len())
        .filter(|&i| full.face_ids[i] != NO_FACE)
        .filter(|&i| {
            let ray = Vec3::new(
                ((i % 320) as f32 - 159.5) / 300.0,
                ((i / 320) as f32 - 119.5) / 300.0,
                1.0,
            );
            normals[i].dot(ray) < 0.0
        })
        .count();
    let seen = full.face_ids.iter().filter(|f| **f != NO_FACE).count();
    assert!(front as f64 > 0.97 * seen as f64, "{front} of {seen}");
}

#[test]
fn rendered_surfels_match_brute_force_ray_disc_intersection() {
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let count = 400;
    let positions: Vec<Vec3> = (0..count)
        .map(|_| {
            Vec3::new(
                rng.random_range(-0.3..0.3),
                rng.random_range(-0.3..0.3),
                rng.random_range(0.0..0.4),
            )
        })
        .collect();
    let normals: Vec<Vec3> = (0..count)
        .map(|_| {
            Vec3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            )
            .normalize_or_zero()
        })
        .collect();
    let radii: Vec<f32> = (0..count).map(|_| rng.random_range(0.01..0.05)).collect();
    let map = Reconstruction {
        kind: ReconstructionKind::Surfels,
        positions_m: positions.clone(),
        normals: normals.clone(),
        normal_source: NormalSource::File,
        colors_rgb: None,
        radii_m: Some(radii.clone()),
        triangles: Vec::new(),
    };
    // The index's window render draws nearest first and skips what is hidden: it must
    // show the same, and the discs cross and hide each other everywhere here. With
    // `front_faces_only` (ICP's renders) a disc the camera sees from behind is not drawn:
    // the truth then casts rays against the discs whose normal side holds the camera.
    let index = kpa::geometry::render::ClusterIndex::new(&map);
    // An object's surroundings keep a copy of their discs in cluster order: the same.
    let surroundings =
        kpa::geometry::render::ClusterIndex::within(&map, Vec3::splat(-1.0), Vec3::splat(1.0));
    assert_eq!(surroundings.len(), count);
    let mut renderer = kpa::geometry::render::Renderer::new();
    for round in 0..6 {
        let front_faces_only = round % 2 == 1;
        let outputs = RenderOutputs {
            front_faces_only,
            ..RenderOutputs::default()
        };
        let world_from_camera = random_camera(&mut rng);
        let camera_from_world = world_from_camera.inverse();
        let view = render(
            &map,
            &CAMERA,
            &camera_from_world,
            PixelWindow::full(&CAMERA),
            outputs,
        );
        let mut indexed = view.clone();
        renderer.render_indexed_into(
            &map,
            &index,
            &CAMERA,
            &camera_from_world,
            outputs,
            &mut indexed,
        );
        assert_eq!(indexed, view);
        renderer.render_indexed_into(
            &map,
            &surroundings,
            &CAMERA,
            &camera_from_world,
            outputs,
            &mut indexed,
        );
        assert_eq!(indexed, view);
        let origin = world_from_camera.translation;
        let (mut checked, mut behind) = (0, 0);
        for v in (0..CAMERA.height_px).step_by(3) {
            for u in (0..CAMERA.width_px).step_by(3) {
                let direction = world_from_camera.transform_vector3(
                    CAMERA.unproject(glam::DVec2::new(f64::from(u), f64::from(v)), 1.0),
                );
                let (mut nearest, mut nearest_of_all) = (f64::INFINITY, f64::INFINITY);
                for k in 0..count {
                    let (c, n) = (positions[k].as_dvec3(), normals[k].as_dvec3());
                    let facing = n.dot(direction);
                    if facing.abs() < 1e-9 {
                        continue;
                    }
                    let t = n.dot(c - origin) / facing;
                    if t > 0.01 && (origin + t * direction - c).length() <= f64::from(radii[k]) {
                        nearest_of_all = nearest_of_all.min(t);
                        if !front_faces_only || n.dot(origin - c) > 0.0 {
                            nearest = nearest.min(t);
                        }
                    }
                }
                behind += usize::from(nearest_of_all < nearest);
                let rendered = f64::from(view.depth_m[(v * CAMERA.width_px + u) as usize]);
                if nearest.is_finite() {
                    checked += 1;
                    assert!(
                        (rendered - nearest).abs() <= 1e-4 * nearest,
                        "pixel ({u}, {v}): {rendered} vs {nearest}"
                    );
                } else {
                    assert!(
                        rendered == 0.0,
                        "pixel ({u}, {v}): rendered {rendered}, no disc on the ray"
                    );
                }
            }
        }
        // Seen from behind, the nearest disc is the one left out on many rays.
        assert_eq!(behind > 100, front_faces_only, "{behind} rays");
        assert!(checked > 200, "{checked}");
    }
}

#[test]
fn only_surfel_maps_with_their_files_normals_leave_out_discs_seen_from_behind() {
    // A disc facing away from the camera in front of one facing it.
    let map = |kind, normal_source| Reconstruction {
        kind,
        positions_m: vec![Vec3::new(0.0, 0.0, 1.0), Vec3::new(0.0, 0.0, 2.0)],
        normals: vec![Vec3::Z, -Vec3::Z],
        normal_source,
        colors_rgb: None,
        radii_m: Some(vec![0.2, 0.5]),
        triangles: Vec::new(),
    };
    // The depth seen at the centre pixel, millimetres.
    let centre_depth_mm = |map: &Reconstruction, front_faces_only| {
        let view = render(
            map,
            &CAMERA,
            &DAffine3::IDENTITY,
            PixelWindow::full(&CAMERA),
            RenderOutputs {
                front_faces_only,
                ..RenderOutputs::default()
            },
        );
        (view.depth_m[(120 * CAMERA.width_px + 160) as usize] * 1000.0).round() as i32
    };
    let from_file = map(ReconstructionKind::Surfels, NormalSource::File);
    assert_eq!(centre_depth_mm(&from_file, false), 1000);
    assert_eq!(centre_depth_mm(&from_file, true), 2000);
    // Fitted normals are oriented by a guess (towards the world origin), so nothing is
    // left out; nor from a point cloud.
    for (kind, source) in [
        (
            ReconstructionKind::Surfels,
            NormalSource::ComputedFromNeighbours,
        ),
        (ReconstructionKind::PointCloud, NormalSource::File),
    ] {
        assert_eq!(centre_depth_mm(&map(kind, source), true), 1000, "{kind:?}");
    }
}

#[test]
fn triangles_crossing_the_near_plane_are_clipped_not_dropped() {
    // A floor running from behind the camera to far ahead of it.
    let floor = Reconstruction {
        kind: ReconstructionKind::Mesh,
        positions_m: vec![
            Vec3::new(-5.0, 1.0, -2.0),
            Vec3::new(5.0, 1.0, -2.0),
            Vec3::new(0.0, 1.0, 100.0),
        ],
        normals: vec![-Vec3::Y; 3],
        normal_source: NormalSource::File,
        colors_rgb: None,
        radii_m: None,
        triangles: vec![[0, 1, 2]],
    };
    let view = render(
        &floor,
        &CAMERA,
        &DAffine3::IDENTITY,
        PixelWindow::full(&CAMERA),
        RenderOutputs::default(),
    );
    // Row v sees the plane y = 1 at depth fy / (v − cy).
    for v in [130u32, 180, 239] {
        let expected = 300.0 / (f64::from(v) - 119.5);
        let depth = f64::from(view.depth_at(160, v).unwrap());
        assert!(
            (depth - expected).abs() < 1e-5 * expected,
            "row {v}: {depth} vs {expected}"
        );
    }
    assert!(
        view.depth_at(160, 100).is_none(),
        "above the horizon nothing is seen"
    );
}

#[test]
fn the_cluster_index_renders_exactly_what_the_plain_renderer_does() {
    let mut rng = ChaCha8Rng::seed_from_u64(10);
    let scene = bumpy_scene(&mut rng);
    let index = kpa::geometry::render::ClusterIndex::new(&scene);
    let mut renderer = kpa::geometry::render::Renderer::new();
    for window in [
        PixelWindow::full(&CAMERA),
        PixelWindow {
            u0: 40,
            v0: 100,
            width: 70,
            height: 50,
        },
    ] {
        for _ in 0..3 {
            let camera_from_world = random_camera(&mut rng).inverse();
            let outputs = RenderOutputs {
                normals: true,
                colors: false,
                ..RenderOutputs::default()
            };
            let plain = render(&scene, &CAMERA, &camera_from_world, window, outputs);
            let mut indexed = plain.clone();
            renderer.render_indexed_into(
                &scene,
                &index,
                &CAMERA,
                &camera_from_world,
                outputs,
                &mut indexed,
            );
            assert_eq!(plain, indexed);
        }
    }
}

/// A camera low over the ground sheet, so the sheet runs from behind it to far ahead:
/// cluster boxes straddle the near plane.
fn low_camera(rng: &mut ChaCha8Rng) -> DAffine3 {
    let azimuth = rng.random_range(0.0..std::f64::consts::TAU);
    let eye = DVec3::new(0.5 * azimuth.cos(), 0.5 * azimuth.sin(), 0.05);
    look_at(eye, DVec3::new(0.0, 0.0, 0.15))
}

#[test]
fn small_tiles_render_the_pixels_of_the_full_image() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let scene = bumpy_scene(&mut rng);
    let index = kpa::geometry::render::ClusterIndex::new(&scene);
    let mut renderer = kpa::geometry::render::Renderer::new();
    let (mut compared, mut same_face, mut seen) = (0, 0, 0);
    for pose in 0..6 {
        let world_from_camera = if pose % 2 == 0 {
            random_camera(&mut rng)
        } else {
            low_camera(&mut rng)
        };
        let camera_from_world = world_from_camera.inverse();
        let full = render(
            &scene,
            &CAMERA,
            &camera_from_world,
            PixelWindow::full(&CAMERA),
            RenderOutputs::default(),
        );
        // 2×2 tiles as the visibility tests ask for, a few larger ones, and tiles at the
        // image's last row and column.
        let mut tiles: Vec<PixelWindow> = (0..70)
            .map(|_| {
                let (width, height) = if rng.random_bool(0.8) {
                    (2, 2)
                } else {
                    (rng.random_range(1..6), rng.random_range(1..6))
                };
                PixelWindow {
                    u0: rng.random_range(0..CAMERA.width_px - width),
                    v0: rng.random_range(0..CAMERA.height_px - height),
                    width,
                    height,
                }
            })
            .collect();
        tiles.push(PixelWindow {
            u0: CAMERA.width_px - 1,
            v0: CAMERA.height_px - 1,
            width: 1,
            height: 1,
        });
        let rendered =
            renderer.render_tiles_indexed(&scene, &index, &CAMERA, &camera_from_world, &tiles);
        assert_eq!(rendered.tiles.len(), tiles.len());
        for tile in &rendered.tiles {
            for v in tile.window.v0..tile.window.v0 + tile.window.height {
                for u in tile.window.u0..tile.window.u0 + tile.window.width {
                    let i =
                        ((v - tile.window.v0) * tile.window.width + u - tile.window.u0) as usize;
                    let j = (v * CAMERA.width_px + u) as usize;
                    let (a, b) = (tile.depth_m[i], full.depth_m[j]);
                    // A window shifts the principal point: rounding differs in the last
                    // bits, and a centre exactly on an edge may pick the other triangle.
                    assert_eq!(a > 0.0, b > 0.0, "pixel ({u}, {v}), pose {pose}");
                    assert!((a - b).abs() <= 1e-5 * b, "{a} vs {b}");
                    compared += 1;
                    seen += usize::from(b > 0.0);
                    same_face += usize::from(tile.face_ids[i] == full.face_ids[j]);
                    assert_eq!(
                        kpa::geometry::render::RenderedDepth::depth_at(&rendered, u, v),
                        (a > 0.0).then_some(a)
                    );
                }
            }
        }
    }
    assert!(
        seen > compared / 2,
        "the tiles see the scene: {seen} of {compared}"
    );
    assert!(
        same_face as f64 >= 0.995 * compared as f64,
        "{same_face} of {compared}"
    );
}

#[test]
fn an_index_of_the_surroundings_of_a_box_renders_what_the_full_scene_shows_in_it() {
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    let scene = bumpy_scene(&mut rng);
    let (lo, hi) = (Vec3::new(0.0, -0.2, 0.2), Vec3::new(0.35, 0.2, 0.6));
    let near = kpa::geometry::render::ClusterIndex::within(&scene, lo, hi);
    assert!(
        near.len() < scene.triangles.len() / 2,
        "{} kept",
        near.len()
    );
    let mut renderer = kpa::geometry::render::Renderer::new();
    let mut inside = 0;
    for _ in 0..4 {
        let world_from_camera = random_camera(&mut rng);
        let camera_from_world = world_from_camera.inverse();
        let full = render(
            &scene,
            &CAMERA,
            &camera_from_world,
            PixelWindow::full(&CAMERA),
            RenderOutputs::default(),
        );
        let mut cropped = full.clone();
        renderer.render_indexed_into(
            &scene,
            &near,
            &CAMERA,
            &camera_from_world,
            RenderOutputs::default(),
            &mut cropped,
        );
        for (i, (&depth, &face)) in full.depth_m.iter().zip(&full.face_ids).enumerate() {
            if face == NO_FACE {
                continue;
            }
            let pixel = glam::DVec2::new((i % 320) as f64, (i / 320) as f64);
            let point = world_from_camera
                .transform_point3(CAMERA.unproject(pixel, f64::from(depth)))
                .as_vec3();
            // Where the scene shows a point of the box, the nearest surface is in the
            // index, and so is everything in front of it that the index keeps.
            if point.cmpge(lo).all() && point.cmple(hi).all() {
                inside += 1;
                assert_eq!(cropped.face_ids[i], face, "pixel {i}");
                assert_eq!(cropped.depth_m[i].to_bits(), depth.to_bits());
            }
        }
    }
    assert!(inside > 1000, "{inside} pixels see the box");
}
