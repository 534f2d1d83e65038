//! End-to-end labelling speed and memory: a 640×480 `kpa synth` crate sequence whose
//! reconstruction is subdivided to 375k triangles, exported with ICP and every format by
//! the `kpa` binary (one process per run, timed from start to exit, its peak resident
//! memory read from /proc), beside the decode-only floor (decoding every depth PNG on the
//! same threads) measured in the same run; then the same for 3000 frames (the long
//! sequence lists the same 300 image files ten times over with advancing timestamps, so
//! the work per frame is the same and only the length differs).
//! A one-frame export gives the part of each run that does not depend on its length
//! (starting, opening the sequence, finishing).
//!
//! Then the sequences where ICP costs most, each beside the decode-only floor of its own
//! frames (COCO only, ICP and no refinement): the real RealSense tabletop recording in
//! ../shared/data (when present) with an object as big as the open box in it (the box
//! around what its first frame measures there, in an annotation file the bench writes), a
//! `kpa synth` crate filmed close (its box covers a third of the image or more), and a
//! `kpa synth` surfel map of more than 500k surfels filmed as close.
//! `cargo bench --bench export` (a few minutes).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use kpa::io::annotation::write_annotation;
use kpa::io::sequence::{OpenOptions, Sequence};
use kpa::review::reference_check::{region_annotation, region_seen_m};
use kpa::synth::sequence::{SynthOptions, write_synthetic_sequence};
use rayon::prelude::*;

const FRAMES: usize = 300;
/// The camera loop of the close-up sequences, metres (the crate's box then covers a third
/// of the image or more).
const CLOSE_CAMERA_DISTANCE_M: f64 = 0.58;
const REPEATS: usize = 10;

/// A memory figure of process `pid`, MiB: `VmHWM` (the peak so far) or `VmRSS` (now).
fn memory_mib(pid: u32, field: &str) -> Option<f64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = status.lines().find(|l| l.starts_with(field))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib / 1024.0)
}

/// One `kpa --export` run: frames labelled, wall-clock seconds, peak resident memory
/// (MiB), and the resident memory at 10%, 50% and 90% of the run's time (MiB).
struct Run {
    frames: u64,
    /// The rate kpa prints (its labelling loop, without starting and opening).
    printed_frames_per_second: f64,
    seconds: f64,
    peak_mib: f64,
    resident_mib: [f64; 3],
}

/// Runs `kpa --export` on `sequence` into `out` with `extra` options, as a user would,
/// reading its memory every 5 ms until it exits (the peak only grows, so only the last
/// few milliseconds go unseen).
fn export(sequence: &Path, out: &Path, extra: &[&str]) -> Run {
    // Its messages go to a file: a pipe read only at the end could fill and block it.
    let log = out.with_extension("log");
    let stderr = std::fs::File::create(&log).expect("log file");
    let start = Instant::now();
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_kpa"))
        .arg("--export")
        .arg(sequence)
        .arg("--out")
        .arg(out)
        .arg("--quiet")
        .args(extra)
        .stdout(std::fs::File::create(out.with_extension("out")).expect("output file"))
        .stderr(stderr)
        .spawn()
        .expect("start kpa");
    let mut peak = f64::NAN;
    let mut resident: Vec<(f64, f64)> = Vec::new();
    let status = loop {
        if let Some(status) = child.try_wait().expect("wait") {
            break status;
        }
        if let Some(now) = memory_mib(child.id(), "VmHWM:") {
            peak = now;
        }
        if let Some(now) = memory_mib(child.id(), "VmRSS:") {
            resident.push((start.elapsed().as_secs_f64(), now));
        }
        std::thread::sleep(std::time::Duration::from_millis(5));
    };
    let seconds = start.elapsed().as_secs_f64();
    assert!(
        status.success(),
        "kpa --export failed: {status}\n{}",
        std::fs::read_to_string(&log).unwrap_or_default()
    );
    let at = |fraction: f64| {
        resident
            .iter()
            .find(|(t, _)| *t >= fraction * seconds)
            .map_or(f64::NAN, |(_, mib)| *mib)
    };
    let name = sequence.file_name().expect("sequence name");
    let summary: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out.join(name).join("summary.json")).expect("summary"),
    )
    .expect("summary json");
    Run {
        frames: summary["labelled"].as_u64().expect("labelled"),
        printed_frames_per_second: printed_rate(&out.with_extension("out")),
        seconds,
        peak_mib: peak,
        resident_mib: [at(0.1), at(0.5), at(0.9)],
    }
}

/// The rate on kpa's summary line ("labelled N of M frames (R frames/s)") in `output`.
fn printed_rate(output: &Path) -> f64 {
    let text = std::fs::read_to_string(output).expect("kpa's output");
    text.split(" frames (")
        .nth(1)
        .and_then(|rest| rest.split(' ').next())
        .and_then(|rate| rate.parse().ok())
        .expect("a rate on the summary line")
}

/// A sequence of `REPEATS × FRAMES` frames that lists the files of `short` again and again.
fn long_sequence(short: &Path, long: &Path) {
    std::fs::create_dir_all(long).expect("create");
    for name in ["mesh.ply", "annotation.json", "calibration.txt"] {
        std::fs::copy(short.join(name), long.join(name)).expect("copy");
    }
    let lines = |name: &str| -> Vec<String> {
        std::fs::read_to_string(short.join(name))
            .expect("read")
            .lines()
            .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
            .map(str::to_owned)
            .collect()
    };
    let period = FRAMES as f64 / 30.0;
    for name in ["rgb.txt", "depth.txt", "recording.freiburg"] {
        let mut text = String::new();
        for repeat in 0..REPEATS {
            for line in lines(name) {
                let mut fields = line.split(' ');
                let t: f64 = fields
                    .next()
                    .and_then(|t| t.parse().ok())
                    .expect("timestamp");
                let rest: Vec<&str> = fields.collect();
                let rest: Vec<String> = if name == "recording.freiburg" {
                    rest.iter().map(|s| (*s).to_owned()).collect()
                } else {
                    rest.iter().map(|p| format!("../short/{p}")).collect()
                };
                let _ = writeln!(text, "{:.6} {}", t + repeat as f64 * period, rest.join(" "));
            }
        }
        std::fs::write(long.join(name), text).expect("write");
    }
}

fn main() {
    let dir = std::env::temp_dir().join(format!("kpa-export-bench-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let short = dir.join("short");
    let options = SynthOptions {
        class: "crate".to_owned(),
        frames: FRAMES,
        seed: 3,
        subdivision: 6,
        ..SynthOptions::default()
    };
    write_synthetic_sequence(&short, &options, false).expect("synthetic sequence");
    let sequence = Sequence::open(&short, &OpenOptions::default()).expect("open");
    let opened = kpa::pipeline::open_for_labelling(
        &short,
        None,
        &OpenOptions::default(),
        kpa::pipeline::PipelineParams::default(),
    )
    .expect("open for labelling");
    println!(
        "sequence: {FRAMES} frames, 640×480, reconstruction {} triangles, {} of them near \
         the object (what refinement renders); {} threads",
        opened.scene.reconstruction.triangles.len(),
        opened.scene.surroundings[0].len(),
        rayon::current_num_threads()
    );
    drop(opened);

    // The floor: decode every depth PNG, in parallel as the export does.
    let start = Instant::now();
    (0..sequence.frames.len()).into_par_iter().for_each(|i| {
        let _ = sequence.load_depth(i).expect("decode");
    });
    let decode_s = start.elapsed().as_secs_f64();

    let mut rows = Vec::new();
    for (what, extra) in [
        ("--refine icp", &[][..]),
        (
            "--refine icp --icp-target-step 2",
            &["--icp-target-step", "2"][..],
        ),
        ("--refine none", &["--refine", "none"][..]),
        // What does not depend on the number of frames: start, open, finish.
        (
            "--refine icp --every 300 (one frame)",
            &["--every", "300"][..],
        ),
    ] {
        let out = dir.join(format!("labels-{}", rows.len()));
        let run = export(&short, &out, extra);
        rows.push((what, run.frames, run.seconds, run.peak_mib));
    }
    println!("\n| run | frames | seconds | frames/s | × decode-only | peak RSS MiB |");
    println!("|---|---:|---:|---:|---:|---:|");
    println!(
        "| decode every depth PNG (the floor) | {FRAMES} | {decode_s:.2} | {:.0} | 1.0 | |",
        FRAMES as f64 / decode_s
    );
    for (what, frames, seconds, rss) in &rows {
        if *frames == 1 {
            // A rate of one frame says nothing: only its time, the fixed part of the others.
            println!("| export, {what}, all formats | 1 | {seconds:.2} | | | {rss:.0} |");
            continue;
        }
        println!(
            "| export, {what}, all formats | {frames} | {seconds:.2} | {:.0} | {:.1} | {rss:.0} |",
            *frames as f64 / seconds,
            seconds / decode_s
        );
    }

    let long = dir.join("long");
    long_sequence(&short, &long);
    let run = export(&long, &dir.join("labels-long"), &[]);
    println!(
        "| export of the {}-frame sequence, --refine icp | {} | {:.2} | {:.0} | | {:.0} |",
        FRAMES * REPEATS,
        run.frames,
        run.seconds,
        run.frames as f64 / run.seconds,
        run.peak_mib
    );
    let [early, middle, late] = run.resident_mib;
    println!(
        "\nResident memory through the {}-frame run, at 10%, 50% and 90% of its time: \
         {early:.0}, {middle:.0} and {late:.0} MiB.",
        FRAMES * REPEATS
    );
    big_objects(&dir);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A sequence where ICP works hard.
struct Workload {
    name: String,
    sequence: PathBuf,
    /// An annotation file other than the sequence's own.
    annotation: Option<PathBuf>,
}

/// The share of the image the object's box covers, median over the frames: the box
/// around the object's mesh (the scene `kpa synth` built, rebuilt from the same seed)
/// projected with the true poses, clipped to the image.
fn object_box_fraction(sequence: &Path, options: &SynthOptions) -> f64 {
    let scene = kpa::synth::scene::SyntheticScene::new(
        &options.class,
        &mut kpa::synth::random::stream(options.seed, 1),
    )
    .expect("scene");
    let truth = Sequence::open(
        sequence,
        &OpenOptions {
            trajectory: Some(sequence.join("groundtruth.txt")),
            ..Default::default()
        },
    )
    .expect("open");
    let k = truth.intrinsics.value;
    let (w, h) = (f64::from(k.width_px), f64::from(k.height_px));
    let mut fractions: Vec<f64> = truth
        .frames
        .iter()
        .filter_map(|f| f.world_from_camera)
        .map(|world_from_camera| {
            let camera_from_world = world_from_camera.inverse();
            let (mut lo, mut hi) = (
                glam::DVec2::splat(f64::INFINITY),
                glam::DVec2::splat(f64::NEG_INFINITY),
            );
            for p in &scene.object.positions_m {
                if let Some(pixel) = k.project(camera_from_world.transform_point3(p.as_dvec3())) {
                    lo = lo.min(pixel);
                    hi = hi.max(pixel);
                }
            }
            let lo = lo.max(glam::DVec2::ZERO);
            let hi = hi.min(glam::DVec2::new(w, h));
            ((hi.x - lo.x).max(0.0) * (hi.y - lo.y).max(0.0)) / (w * h)
        })
        .collect();
    fractions.sort_by(f64::total_cmp);
    fractions[fractions.len() / 2]
}

/// The rows for sequences with big objects: decode floor, no refinement and ICP.
fn big_objects(dir: &Path) {
    let mut workloads = Vec::new();
    let mut facts = Vec::new();
    let tabletop =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/apc-tabletop-realsense");
    if tabletop.is_dir() {
        let sequence = Sequence::open(&tabletop, &OpenOptions::default()).expect("open tabletop");
        // The open box's pixels in the first frame (tests/common/real_regions.rs).
        let (lo, hi) =
            region_seen_m(&sequence, 0, [0, 500, 40, 470]).expect("the open box is measured");
        let annotation = dir.join("tabletop-open-box.json");
        write_annotation(&annotation, &region_annotation("open_box", lo, hi)).expect("annotation");
        facts.push(format!(
            "real RealSense tabletop: {} frames, an object box of {:.2} × {:.2} × {:.2} m (the open box)",
            sequence.frames.len(),
            hi.x - lo.x,
            hi.y - lo.y,
            hi.z - lo.z
        ));
        workloads.push(Workload {
            name: "real RealSense tabletop, open box".to_owned(),
            sequence: tabletop,
            annotation: Some(annotation),
        });
    }
    for (surfels, subdivision) in [(false, 6), (true, 3)] {
        let options = SynthOptions {
            class: "crate".to_owned(),
            frames: FRAMES,
            seed: 3,
            surfels,
            subdivision,
            camera_distance_m: CLOSE_CAMERA_DISTANCE_M,
            ..SynthOptions::default()
        };
        let kind = if surfels { "surfel map" } else { "mesh" };
        let folder = dir.join(format!("close-{kind}").replace(' ', "-"));
        write_synthetic_sequence(&folder, &options, false).expect("synthetic sequence");
        let sequence = Sequence::open(&folder, &OpenOptions::default()).expect("open");
        let (reconstruction, _) = sequence
            .load_reconstruction()
            .expect("a reconstruction")
            .expect("read");
        let primitives = if surfels {
            format!("{} surfels", reconstruction.positions_m.len())
        } else {
            format!("{} triangles", reconstruction.triangles.len())
        };
        facts.push(format!(
            "`kpa synth --class crate --seed 3 --camera-distance-m {CLOSE_CAMERA_DISTANCE_M} --subdivide {subdivision}{}`: {FRAMES} frames, {primitives}, the object's box covers {:.0}% of the image (median frame)",
            if surfels { " --surfels" } else { "" },
            100.0 * object_box_fraction(&folder, &options)
        ));
        workloads.push(Workload {
            name: format!("synthetic crate filmed close, {kind}"),
            sequence: folder,
            annotation: None,
        });
    }
    println!("\nBig objects, COCO only:\n");
    for fact in &facts {
        println!("- {fact}");
    }
    println!(
        "\n| sequence | run | frames | seconds | frames/s | frames/s as kpa prints it | × decode-only | peak RSS MiB |"
    );
    println!("|---|---|---:|---:|---:|---:|---:|---:|");
    for (index, workload) in workloads.iter().enumerate() {
        let sequence = Sequence::open(&workload.sequence, &OpenOptions::default()).expect("open");
        let start = Instant::now();
        (0..sequence.frames.len()).into_par_iter().for_each(|i| {
            let _ = sequence.load_depth(i).expect("decode");
        });
        let decode_s = start.elapsed().as_secs_f64();
        let frames = sequence.frames.len();
        println!(
            "| {} | decode every depth PNG (the floor) | {frames} | {decode_s:.2} | {:.0} | | 1.0 | |",
            workload.name,
            frames as f64 / decode_s
        );
        for refine in ["icp", "none"] {
            let mut extra = vec!["--formats", "coco", "--refine", refine];
            let annotation;
            if let Some(path) = &workload.annotation {
                annotation = path.to_string_lossy().into_owned();
                extra.extend(["--annotation", annotation.as_str()]);
            }
            let out = dir.join(format!("big-{index}-{refine}"));
            let run = export(&workload.sequence, &out, &extra);
            println!(
                "| {} | export, --refine {refine} | {} | {:.2} | {:.0} | {:.0} | {:.1} | {:.0} |",
                workload.name,
                run.frames,
                run.seconds,
                run.frames as f64 / run.seconds,
                run.printed_frames_per_second,
                run.seconds / decode_s,
                run.peak_mib
            );
        }
    }
}
