//! `kpa transfer` on synthetic scene pairs and at scale: per class, 20 pairs of scenes
//! holding the same object instance (scene `s` to scene `s + 1000`, its world moved by a
//! seeded rigid motion): how many placements were trusted, whether any trusted one was
//! wrong (more than 5 mm mean keypoint error), the median error of the trusted ones, and
//! whether the right placement was among those offered when not trusted. Then the time
//! of one transfer into a scene of 300k+ triangles and into the real RealSense recording,
//! beside the time to sample the scene's surface once.
//! `cargo bench --no-default-features --bench transfer` (about six minutes on 2 cores;
//! `-- speed` or `-- accuracy` runs one part).

use std::time::Instant;

use glam::{DAffine3, DQuat, DVec3};

use kpa::model::Reconstruction;
use kpa::synth::random::stream;
use kpa::synth::scene::SyntheticScene;
use kpa::synth::sequence::random_world_from_table;
use kpa::transfer::carry::{TransferParams, find_object};
use kpa::transfer::cloud::OrientedCloud;

const PAIRS: u64 = 20;
const WRONG_M: f64 = 0.005;

/// The scene of `class` from `seed`, its world moved by a seeded rigid motion when
/// `moved`, subdivided `subdivision`² times.
fn scene(class: &str, seed: u64, moved: bool, subdivision: usize) -> SyntheticScene {
    let mut scene = SyntheticScene::new(class, &mut stream(seed, 1)).expect("class");
    if moved {
        scene.move_world(random_world_from_table(&mut stream(seed, 7)));
    }
    if subdivision > 1 {
        scene.reconstruction =
            kpa::synth::mesh_builder::subdivide(&scene.reconstruction, subdivision);
    }
    scene
}

fn median(values: &mut [f64]) -> f64 {
    if values.is_empty() {
        return f64::NAN;
    }
    values.sort_by(f64::total_cmp);
    values[values.len() / 2]
}

/// Mean distance between the keypoints `motion` puts and the true ones.
fn error_m(motion: &DAffine3, from: &SyntheticScene, to: &SyntheticScene) -> f64 {
    let errors: Vec<f64> = from
        .keypoints_m
        .iter()
        .zip(&to.keypoints_m)
        .map(|((_, p), (_, truth))| motion.transform_point3(*p).distance(*truth))
        .collect();
    errors.iter().sum::<f64>() / errors.len() as f64
}

fn accuracy() {
    println!(
        "Transfer between {PAIRS} scene pairs per class (mesh to mesh; scene s to scene s + 1000 \
         with its world moved); keypoint error against the true keypoints:\n"
    );
    println!(
        "| class | pairs | trusted | trusted but wrong (> 5 mm) | trusted: median error | unsure: right one offered | median time |"
    );
    println!("|---|---:|---:|---:|---:|---:|---:|");
    let params = TransferParams::default();
    for class in kpa::synth::classes::SYNTHETIC_CLASSES {
        let (mut trusted, mut wrong, mut offered, mut unsure) = (0, 0, 0, 0);
        let (mut errors_mm, mut seconds) = (Vec::new(), Vec::new());
        for seed in 1..=PAIRS {
            let (a, b) = (
                scene(class, seed, false, 1),
                scene(class, seed + 1000, true, 1),
            );
            let object = a.annotation("a").objects.remove(0);
            let started = Instant::now();
            let transfer = find_object(&a.reconstruction, &object, &b.reconstruction, &params)
                .expect("transfer");
            seconds.push(started.elapsed().as_secs_f64());
            if transfer.doubt.is_none() {
                trusted += 1;
                let e = transfer
                    .best()
                    .map_or(f64::INFINITY, |p| error_m(&p.scene_from_object, &a, &b));
                if e > WRONG_M {
                    wrong += 1;
                }
                errors_mm.push(e * 1e3);
            } else {
                unsure += 1;
                let right_offered = transfer
                    .placements
                    .iter()
                    .enumerate()
                    .filter(|(i, p)| *i == 0 || p.worse_than_best_z < params.min_better_z)
                    .any(|(_, p)| error_m(&p.scene_from_object, &a, &b) <= WRONG_M);
                if right_offered {
                    offered += 1;
                }
            }
        }
        let trusted_median = if errors_mm.is_empty() {
            "-".to_owned()
        } else {
            format!("{:.2} mm", median(&mut errors_mm))
        };
        println!(
            "| {class} | {PAIRS} | {trusted} | {wrong} | {trusted_median} | {offered} of {unsure} | {:.2} s |",
            median(&mut seconds)
        );
    }
}

/// Times one transfer from `from` into `to`, beside one sampling of `to`'s surface.
fn time_one(
    name: &str,
    from: &Reconstruction,
    object: &kpa::model::annotation::AnnotatedObject,
    to: &Reconstruction,
) {
    let params = TransferParams::default();
    let started = Instant::now();
    let transfer = find_object(from, object, to, &params).expect("transfer");
    let total = started.elapsed().as_secs_f64();
    let voxel = 3.0 * transfer.voxel_m;
    let started = Instant::now();
    let cloud = OrientedCloud::sample(to, voxel, |_| true);
    let sampling = started.elapsed().as_secs_f64();
    println!(
        "| {name} | {} | {} | {:.2} s | {:.2} s | {} |",
        to.triangles.len(),
        cloud.len(),
        total,
        sampling,
        transfer
            .doubt
            .as_ref()
            .map_or_else(|| "trusted".to_owned(), ToString::to_string)
    );
}

fn speed() {
    println!("\nOne transfer, whole process of `find_object`, on this machine's cores:\n");
    println!(
        "| scene | triangles | scene points (coarse voxel) | transfer | sampling the scene once | verdict |"
    );
    println!("|---|---:|---:|---:|---:|---|");
    let a = scene("gas_can", 1, false, 1);
    let object = a.annotation("a").objects.remove(0);
    let big = scene("gas_can", 1001, true, 6);
    time_one(
        "`kpa synth --class gas_can --subdivide 6` scene, world moved",
        &a.reconstruction,
        &object,
        &big.reconstruction,
    );
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/data/apc-tabletop-realsense");
    if path.is_dir() {
        let sequence =
            kpa::io::sequence::Sequence::open(&path, &kpa::io::sequence::OpenOptions::default())
                .expect("open");
        let (mesh, _) = sequence.load_reconstruction().expect("mesh").expect("read");
        let (lo, hi) =
            kpa::review::reference_check::region_seen_m(&sequence, 0, [505, 635, 150, 235])
                .expect("region");
        let object = kpa::review::reference_check::region_annotation("cracker_box", lo, hi)
            .objects
            .remove(0);
        let motion = DAffine3::from_rotation_translation(
            DQuat::from_euler(glam::EulerRot::ZYX, 2.4, -0.5, 0.9),
            DVec3::new(-0.7, 1.3, 0.25),
        );
        let mut moved = mesh.clone();
        for p in &mut moved.positions_m {
            *p = motion.transform_point3(p.as_dvec3()).as_vec3();
        }
        for n in &mut moved.normals {
            *n = motion.transform_vector3(n.as_dvec3()).as_vec3();
        }
        time_one(
            "real RealSense tabletop, moved (cracker box region)",
            &mesh,
            &object,
            &moved,
        );
    }
}

fn main() {
    // `cargo bench --bench transfer -- speed` (or `accuracy`) runs one part.
    let only: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with('-'))
        .collect();
    let wanted = |part: &str| only.is_empty() || only.iter().any(|a| a == part);
    println!("threads: {}", rayon::current_num_threads());
    if wanted("speed") {
        speed();
        println!();
    }
    if wanted("accuracy") {
        accuracy();
    }
}
