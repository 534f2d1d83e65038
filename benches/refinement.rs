//! Drift refinement on synthetic sequences with known truth: per class, the pixel error of
//! each method against the true labels (all / visible / occluded keypoints), visibility
//! agreement, flagged frames and frames made worse without a flag; then the per-frame time
//! of each method at 640×480 beside the time to decode one depth PNG; then ICP on close
//! surfel maps, at the full-resolution target and at one pixel per 2×2.
//! `cargo bench --bench refinement` (about six minutes on 2 cores);
//! `cargo bench --bench refinement -- surfels` for the surfel-map table alone.

use std::time::Instant;

use rayon::prelude::*;

use kpa::geometry::render::Renderer;
use kpa::io::annotation::read_annotation;
use kpa::io::class_schema::ClassLibrary;
use kpa::io::sequence::{OpenOptions, Sequence};
use kpa::pipeline::{LabellingScene, PipelineParams, WARM_RUN_FRAMES, WarmStarts, label_frame};
use kpa::refine::RefineMethod;
use kpa::review::accuracy::evaluate_synthetic;
use kpa::synth::sequence::{SynthOptions, write_synthetic_sequence};

const FRAMES: usize = 60;

#[path = "../tests/common/real_regions.rs"]
mod real_regions;

/// ICP started at each frame's known pose and from a seeded drift away from it, on the
/// real recordings in ../shared/data (regions of their first frame) when present.
fn reference_checks() {
    use kpa::review::reference_check::{
        FrameOrder, check_with_seeded_drift, region_annotation, region_seen_m,
    };
    println!(
        "\nICP started at the known pose (recorded or motion-capture) and from a seeded drift \
         (seed 99) away from it; pixel distances to the known pose's labels, per frame:\n"
    );
    println!(
        "| recording | region | frames labelled | frames | at known pose: flagged | median move | moved > 1 px unflagged | drifted: projection median | ICP median | flagged | worse unflagged |"
    );
    println!("|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|");
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data");
    let mut recordings = Vec::new();
    let realsense = root.join("apc-tabletop-realsense");
    if realsense.is_dir() {
        let sequence = Sequence::open(&realsense, &OpenOptions::default()).expect("open");
        let (mesh, _) = sequence.load_reconstruction().expect("mesh").expect("read");
        recordings.push((
            "RealSense tabletop".to_owned(),
            sequence,
            std::sync::Arc::new(mesh),
            &real_regions::REALSENSE_OBJECTS[..],
        ));
    }
    let tum = root.join("tum-fr1-rpy-first200");
    if tum.is_dir() {
        let (sequence, mesh) = real_regions::tum_with_reconstruction(&tum);
        // The same frames with their poses looked up at the clock offset the depth
        // suggests (what `kpa info` estimates), the model fused there.
        let offset_s = kpa::io::trajectory_clock::estimate_trajectory_offset(
            &sequence,
            &kpa::io::trajectory_clock::ClockParams::default(),
        )
        .expect("estimate")
        .map(|e| e.best_offset_s);
        recordings.push((
            "TUM fr1/rpy (kpa reconstruct)".to_owned(),
            sequence,
            mesh,
            &real_regions::TUM_OBJECTS[..],
        ));
        if let Some(offset_s) = offset_s {
            let (sequence, mesh) = real_regions::tum_with_reconstruction_at(&tum, Some(offset_s));
            recordings.push((
                format!(
                    "TUM fr1/rpy, trajectory_offset_s {:+.1} ms (kpa reconstruct)",
                    offset_s * 1e3
                ),
                sequence,
                mesh,
                &real_regions::TUM_OBJECTS[..],
            ));
        }
    }
    for (recording, sequence, mesh, regions) in &recordings {
        for (name, rect) in *regions {
            let Some((lo, hi)) = region_seen_m(sequence, 0, *rect) else {
                continue;
            };
            let scene = LabellingScene::new(
                std::sync::Arc::clone(mesh),
                &region_annotation(name, lo, hi),
                &ClassLibrary::built_in(),
                sequence.intrinsics.value,
                PipelineParams::default(),
            );
            for (order, words) in [
                (FrameOrder::OneByOne, "one by one (window)"),
                (FrameOrder::InRuns, "in the export's runs"),
            ] {
                let c = check_with_seeded_drift(&scene, sequence, 0, 99, RefineMethod::Icp, order);
                println!(
                    "| {recording} | {name} | {words} | {} | {} | {:.2} | {} | {:.2} | {:.2} | {} | {} |",
                    c.frames,
                    c.flagged_at_reference,
                    c.moves_at_reference.median_px,
                    c.moved_unflagged,
                    c.drifted_projection.median_px,
                    c.drifted_refined.median_px,
                    c.flagged_from_drift,
                    c.worse_unflagged
                );
            }
        }
    }
    if recordings.is_empty() {
        println!("(no ../shared/data beside the repository: no real recordings measured)");
    }
}

/// ICP's accuracy on `kpa synth` surfel maps filmed close (0.58 m, spacing a third of the
/// generator's, over 500k surfels), at each target resolution: what a level of detail
/// for surfel maps would be measured against.
fn surfel_map_accuracy(dir: &std::path::Path) {
    println!(
        "\nICP on close `kpa synth` surfel maps ({FRAMES} frames, 640×480, seed 7, camera loop at \
         0.58 m, `--surfels --subdivide 3`), by the target's resolution:\n"
    );
    println!(
        "| class | surfels | ICP target | none median | ICP median | ICP p95 | flagged frames | worse unflagged | ms per frame |"
    );
    println!("|---|---:|---|---:|---:|---:|---:|---:|---:|");
    for class in ["crate", "barrel", "keyboard"] {
        let folder = dir.join(format!("{class}-surfels"));
        let options = SynthOptions {
            class: class.to_owned(),
            frames: FRAMES,
            seed: 7,
            surfels: true,
            subdivision: 3,
            camera_distance_m: 0.58,
            ..SynthOptions::default()
        };
        write_synthetic_sequence(&folder, &options, false).expect("write a surfel sequence");
        let surfels = Sequence::open(&folder, &OpenOptions::default())
            .expect("open")
            .load_reconstruction()
            .expect("reconstruction")
            .expect("read")
            .0
            .positions_m
            .len();
        for step in [1, 2] {
            let mut params = PipelineParams::default();
            params.icp.target_pixel_step = step;
            let start = Instant::now();
            let results =
                evaluate_synthetic(&folder, &[RefineMethod::None, RefineMethod::Icp], params)
                    .expect("evaluate");
            let ms = start.elapsed().as_secs_f64() * 1e3 / FRAMES as f64;
            let (none, icp) = (&results[0], &results[1]);
            println!(
                "| {class} | {surfels} | one pixel per {step}×{step} | {:.2} | {:.2} | {:.2} | {}/{} | {} | {ms:.1} |",
                none.all.median_px,
                icp.all.median_px,
                icp.all.p95_px,
                icp.flagged_frames,
                icp.frames,
                icp.worse_unflagged_frames
            );
        }
    }
}

fn main() {
    let dir = std::env::temp_dir().join(format!("kpa-refinement-bench-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    if std::env::args().any(|a| a == "surfels") {
        surfel_map_accuracy(&dir);
        let _ = std::fs::remove_dir_all(&dir);
        return;
    }
    println!(
        "Accuracy on `kpa synth` sequences ({FRAMES} frames, 640×480, seed 7, drifting `recording.freiburg`); pixel error against the true labels:\n"
    );
    println!(
        "| class | method | all median | all p95 | visible median | visible p95 | occluded median | occluded p95 | visibility agreement | flagged frames | worse unflagged |"
    );
    println!("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
    for class in kpa::synth::classes::SYNTHETIC_CLASSES {
        let folder = dir.join(class);
        let options = SynthOptions {
            class: class.to_owned(),
            frames: FRAMES,
            seed: 7,
            ..SynthOptions::default()
        };
        write_synthetic_sequence(&folder, &options, false).expect("write a synthetic sequence");
        let results = evaluate_synthetic(&folder, &RefineMethod::ALL, PipelineParams::default())
            .expect("evaluate");
        for r in results {
            println!(
                "| {class} | {} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.1}% | {}/{} | {} |",
                r.method.name(),
                r.all.median_px,
                r.all.p95_px,
                r.visible.median_px,
                r.visible.p95_px,
                r.occluded.median_px,
                r.occluded.p95_px,
                100.0 * r.visibility_agreement,
                r.flagged_frames,
                r.frames,
                r.worse_unflagged_frames
            );
        }
    }

    reference_checks();

    // Timing on the crate sequence: every frame, each method, decode excluded.
    let folder = dir.join("crate");
    let sequence = Sequence::open(&folder, &OpenOptions::default()).expect("open");
    let (mesh, _) = sequence
        .load_reconstruction()
        .expect("reconstruction")
        .expect("read");
    let annotation = read_annotation(&folder.join("annotation.json")).expect("annotation");
    let scene = LabellingScene::new(
        mesh,
        &annotation,
        &ClassLibrary::built_in(),
        sequence.intrinsics.value,
        PipelineParams::default(),
    );
    let depths: Vec<_> = (0..sequence.frames.len())
        .map(|i| sequence.load_depth(i).expect("depth"))
        .collect();
    let frames = sequence.frames.len();
    let decode_start = Instant::now();
    for i in 0..frames {
        let _ = sequence.load_depth(i).expect("depth");
    }
    let decode_ms = decode_start.elapsed().as_secs_f64() * 1e3 / frames as f64;
    let decode_start = Instant::now();
    (0..frames).into_par_iter().for_each(|i| {
        let _ = sequence.load_depth(i).expect("depth");
    });
    let decode_parallel_ms = decode_start.elapsed().as_secs_f64() * 1e3 / frames as f64;
    println!(
        "\nPer-frame time at 640×480 (crate, 12 keypoints, {frames} frames, {} threads): one \
         frame after another (what the window waits for), and frames in parallel with a \
         renderer per thread (what the export gets from the machine):\n",
        rayon::current_num_threads()
    );
    println!("| work | ms per frame, one at a time | ms per frame, frames in parallel |");
    println!("|---|---:|---:|");
    println!("| decode one depth PNG (the floor) | {decode_ms:.2} | {decode_parallel_ms:.2} |");
    let mut renderer = Renderer::new();
    for method in RefineMethod::ALL {
        let label = |renderer: &mut Renderer, i: usize| {
            let _ = label_frame(
                &scene,
                renderer,
                &sequence.frames[i].world_from_camera.expect("pose"),
                Some(&depths[i]),
                method,
            );
        };
        let start = Instant::now();
        for _ in 0..3 {
            for i in 0..frames {
                label(&mut renderer, i);
            }
        }
        let ms = start.elapsed().as_secs_f64() * 1e3 / (3 * frames) as f64;
        let start = Instant::now();
        (0..3 * frames)
            .into_par_iter()
            .for_each_init(Renderer::new, |renderer, i| label(renderer, i % frames));
        let parallel_ms = start.elapsed().as_secs_f64() * 1e3 / (3 * frames) as f64;
        let what = match method {
            RefineMethod::None => "projection and visibility (2×2 pixels per keypoint)",
            RefineMethod::JumpEdge => "projection + jump-edge",
            RefineMethod::Fpfh => "projection + jump-edge/FPFH matching",
            RefineMethod::Icp => "projection + ICP + re-projection",
        };
        println!("| {what} | {ms:.2} | {parallel_ms:.2} |");
    }
    // The export's way: runs of WARM_RUN_FRAMES frames in order, each frame's ICP started
    // from the frame before, the runs in parallel.
    let runs: Vec<Vec<usize>> = (0..3)
        .flat_map(|_| {
            (0..frames)
                .collect::<Vec<_>>()
                .chunks(WARM_RUN_FRAMES)
                .map(<[usize]>::to_vec)
                .collect::<Vec<_>>()
        })
        .collect();
    let start = Instant::now();
    runs.par_iter()
        .for_each_init(Renderer::new, |renderer, run| {
            let mut warm = WarmStarts::new();
            for &i in run {
                let _ = warm.label_frame(
                    &scene,
                    renderer,
                    &sequence.frames[i].world_from_camera.expect("pose"),
                    Some(&depths[i]),
                    RefineMethod::Icp,
                );
            }
        });
    let warm_ms = start.elapsed().as_secs_f64() * 1e3 / (3 * frames) as f64;
    println!(
        "| projection + ICP + re-projection, in the export's runs of {WARM_RUN_FRAMES} (warm starts) | | {warm_ms:.2} |"
    );
    surfel_map_accuracy(&dir);
    let _ = std::fs::remove_dir_all(&dir);
}
