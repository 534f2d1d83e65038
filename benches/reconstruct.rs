//! `kpa reconstruct`'s speed on the shared TUM fr1/rpy frames (640×480, 200 frames):
//! fusion at the motion-capture poses (the depth and colour images decoded beforehand, so
//! only fusion is timed) at 10 mm and 5 mm voxels, marching cubes with the fragment
//! clean-up, and tracking with fusion (decoding included, as `kpa reconstruct --track`
//! runs) at 10 mm and 8 mm, with the tracked trajectory's error against the motion
//! capture. Memory: the voxel storage, and the process's peak resident memory so far
//! after each row (it only grows). `cargo bench --bench reconstruct` (a few minutes);
//! prints a note and stops when ../shared/data is absent.

use std::time::Instant;

use kpa::io::sequence::{OpenOptions, Sequence};
use kpa::reconstruct::marching_cubes::extract_mesh;
use kpa::reconstruct::track::TrackParams;
use kpa::reconstruct::trajectory_error::{absolute_trajectory_error, frame_poses};
use kpa::reconstruct::tsdf::{TsdfParams, TsdfVolume};
use kpa::reconstruct::{ReconstructOptions, fragments, reconstruct_tracking};

/// The process's peak resident memory so far, MiB.
fn peak_mib() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            let line = s.lines().find(|l| l.starts_with("VmHWM:"))?.to_owned();
            line.split_whitespace().nth(1)?.parse::<f64>().ok()
        })
        .map_or(f64::NAN, |kib| kib / 1024.0)
}

fn main() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/data/tum-fr1-rpy-first200");
    if !path.is_dir() {
        println!("SKIPPED: {} is absent", path.display());
        return;
    }
    let sequence = Sequence::open(&path, &OpenOptions::default()).expect("open the TUM frames");
    let intrinsics = sequence.intrinsics.value;
    let frames: Vec<_> = (0..sequence.frames.len())
        .filter_map(|i| {
            let pose = sequence.frames[i].world_from_camera?;
            let depth = sequence.load_depth(i).ok()?;
            let rgb = sequence.load_rgb(i).ok().flatten();
            Some((pose, depth, rgb))
        })
        .collect();
    println!(
        "`kpa reconstruct` on the TUM fr1/rpy frames ({} frames, 640×480, 3 m range), {} threads:\n",
        frames.len(),
        rayon::current_num_threads()
    );
    println!(
        "| run | voxel | frames | seconds | frames/s | ms/frame | blocks | voxel MiB | peak RSS MiB so far |"
    );
    println!("|---|---:|---:|---:|---:|---:|---:|---:|---:|");
    for voxel_m in [0.010, 0.005] {
        let mut volume = TsdfVolume::new(TsdfParams::new(voxel_m, 3.0));
        let start = Instant::now();
        for (pose, depth, rgb) in &frames {
            volume.integrate(depth, rgb.as_ref(), &intrinsics, pose);
        }
        let seconds = start.elapsed().as_secs_f64();
        let mib = volume.voxel_bytes() as f64 / f64::from(1 << 20);
        println!(
            "| fusion at the motion-capture poses | {:.0} mm | {} | {seconds:.2} | {:.1} | {:.1} | {} | {mib:.0} | {:.0} |",
            voxel_m * 1e3,
            frames.len(),
            frames.len() as f64 / seconds,
            1e3 * seconds / frames.len() as f64,
            volume.block_count(),
            peak_mib()
        );
        let start = Instant::now();
        let mesh = extract_mesh(&volume, 3.0);
        let (mesh, _) = fragments::remove_small_fragments(&mesh, 5e-4);
        println!(
            "| marching cubes and clean-up ({} triangles) | {:.0} mm | | {:.2} | | | | | {:.0} |",
            mesh.triangles.len(),
            voxel_m * 1e3,
            start.elapsed().as_secs_f64(),
            peak_mib()
        );
    }
    let reference = frame_poses(&sequence, "motion capture");
    let mut errors = Vec::new();
    for voxel_m in [0.010, 0.008] {
        let options = ReconstructOptions {
            voxel_m,
            ..ReconstructOptions::default()
        };
        let start = Instant::now();
        let (_, summary, tracked) =
            reconstruct_tracking(&sequence, &options, &TrackParams::default(), |_, _| {
                std::ops::ControlFlow::Continue(())
            })
            .expect("track the TUM frames");
        let seconds = start.elapsed().as_secs_f64();
        println!(
            "| tracking and fusion, decoding included, with meshing ({} of {} frames tracked) | {:.0} mm | {} | {seconds:.2} | {:.1} | {:.1} | {} | {:.0} | {:.0} |",
            tracked.poses.len(),
            sequence.frames.len(),
            voxel_m * 1e3,
            sequence.frames.len(),
            sequence.frames.len() as f64 / seconds,
            1e3 * seconds / sequence.frames.len() as f64,
            summary.blocks,
            summary.voxel_bytes as f64 / f64::from(1 << 20),
            peak_mib()
        );
        errors.push((
            voxel_m,
            absolute_trajectory_error(&tracked.poses, &reference, 1e-6),
        ));
    }
    println!();
    for (voxel_m, error) in errors {
        match error {
            Some(e) => println!(
                "tracked at {:.0} mm voxels: absolute trajectory error {:.1} mm rms, {:.1} mm median, {:.1} mm at most, over {} poses",
                voxel_m * 1e3,
                e.rmse_m * 1e3,
                e.median_m * 1e3,
                e.max_m * 1e3,
                e.pairs
            ),
            None => println!(
                "tracked at {:.0} mm voxels: too few poses for an error",
                voxel_m * 1e3
            ),
        }
    }
}
