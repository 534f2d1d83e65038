//! kpa's visibility against the ray-cast truth of synthetic sequences (independent of
//! kpa's own tests, see `kpa::synth::truth`): corner and edge keypoints of every built-in
//! class, seen from a camera loop that shows each from some views and hides it in
//! others, on meshes and surfel maps; and with normals as a click near a corner would
//! leave them.
#![expect(
    clippy::unwrap_used,
    reason = "a test fails loudly on an unexpected error"
)]

use std::path::Path;

use kpa::geometry::visibility::{NormalRule, VisibilityParams};
use kpa::pipeline::PipelineParams;
use kpa::review::accuracy::evaluate_visibility;
use kpa::synth::classes::SYNTHETIC_CLASSES;
use kpa::synth::sequence::{SynthOptions, write_synthetic_sequence};

fn synth(folder: &Path, class: &str, surfels: bool) {
    let options = SynthOptions {
        class: class.to_owned(),
        frames: 30,
        seed: 7,
        surfels,
        width_px: 640,
        height_px: 480,
        subdivision: 1,
        camera_distance_m: kpa::synth::sequence::DEFAULT_CAMERA_DISTANCE_M,
        random_world_frame: false,
        // The visibility rules against the truth at the same instant (the colour
        // image's timing is tests/colour_time.rs's).
        colour_lag_s: 0.0,
    };
    write_synthetic_sequence(folder, &options, false).unwrap();
}

fn params(rule: NormalRule) -> PipelineParams {
    PipelineParams {
        visibility: VisibilityParams {
            normal_rule: rule,
            ..VisibilityParams::default()
        },
        ..PipelineParams::default()
    }
}

#[test]
fn visibility_agrees_with_ray_cast_truth_on_every_class_for_meshes_and_surfels() {
    let dir = tempfile::tempdir().unwrap();
    let mut worst = 1.0f64;
    for class in SYNTHETIC_CLASSES {
        for surfels in [false, true] {
            let folder = dir.path().join(format!("{class}-{surfels}"));
            synth(&folder, class, surfels);
            let now = evaluate_visibility(&folder, params(NormalRule::Neighbourhood)).unwrap();
            let paper = evaluate_visibility(&folder, params(NormalRule::SingleNormal)).unwrap();
            println!(
                "{class:>15} {:>7}: {:.1}% (single normal {:.1}%), {} slots; visible called occluded {}, occluded called visible {}",
                if surfels { "surfels" } else { "mesh" },
                100.0 * now.fraction(),
                100.0 * paper.fraction(),
                now.slots,
                now.visible_called_occluded,
                now.occluded_called_visible
            );
            assert!(now.slots > 100);
            let goal = 0.97;
            assert!(
                now.fraction() >= goal,
                "{class} surfels={surfels}: {}",
                now.fraction()
            );
            assert!(
                now.fraction() >= paper.fraction() - 0.01,
                "{class} surfels={surfels}"
            );
            worst = worst.min(now.fraction());
        }
    }
    println!("worst agreement {worst}");
}

/// Moves each keypoint of the sequence's annotation as a click near it would leave it:
/// 1 cm from where it is, onto the largest true face touching it, with that face's
/// normal saved.
fn move_like_clicks(folder: &Path) {
    let (mesh, _) = kpa::io::reconstruction::read_reconstruction(&folder.join("mesh.ply")).unwrap();
    let path = folder.join("annotation.json");
    let mut annotation = kpa::io::annotation::read_annotation(&path).unwrap();
    for keypoint in &mut annotation.objects[0].keypoints {
        let p = glam::DVec3::from_array(keypoint.position_m).as_vec3();
        let face = mesh
            .triangles
            .iter()
            .map(|t| t.map(|i| mesh.positions_m[i as usize]))
            .filter(|[a, b, c]| {
                kpa::geometry::surface_normal::closest_point_on_triangle(p, *a, *b, *c).distance(p)
                    < 1e-3
            })
            .max_by(|x, y| {
                let area = |[a, b, c]: &[glam::Vec3; 3]| (*b - *a).cross(*c - *a).length();
                area(x).total_cmp(&area(y))
            })
            .unwrap();
        let [a, b, c] = face;
        let centroid = (a + b + c) / 3.0;
        let step = (centroid - p).length().min(0.01) * 0.99;
        let moved = p + (centroid - p).normalize_or_zero() * step;
        keypoint.position_m = moved.as_dvec3().to_array();
        keypoint.normal = Some(
            (b - a)
                .cross(c - a)
                .normalize_or_zero()
                .as_dvec3()
                .to_array(),
        );
    }
    kpa::io::annotation::write_annotation(&path, &annotation).unwrap();
}

#[test]
fn clicks_a_centimetre_off_a_corner_with_one_faces_normal_keep_their_visibility() {
    let dir = tempfile::tempdir().unwrap();
    let mut worst = 1.0f64;
    for class in ["crate", "barrier", "robot", "car"] {
        let folder = dir.path().join(class);
        synth(&folder, class, false);
        move_like_clicks(&folder);
        let now = evaluate_visibility(&folder, params(NormalRule::Neighbourhood)).unwrap();
        let paper = evaluate_visibility(&folder, params(NormalRule::SingleNormal)).unwrap();
        println!(
            "{class:>8} clicked: {:.1}% (single normal {:.1}%)",
            100.0 * now.fraction(),
            100.0 * paper.fraction()
        );
        // A click a centimetre off also moves the pixel and the depth the other tests
        // read, so the truth of the corner cannot be met exactly; the normal test must
        // not be what fails.
        assert!(now.fraction() >= paper.fraction() - 0.01, "{class}");
        if ["crate", "barrier"].contains(&class) {
            // Boxes: the face a click lands on is often edge-on while the corner shows.
            assert!(now.fraction() >= paper.fraction() + 0.1, "{class}");
        }
        worst = worst.min(now.fraction());
    }
    assert!(worst >= 0.85, "worst agreement {worst}");
}
