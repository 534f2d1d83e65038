//! End-to-end labelling speed and memory: a 640×480 `kpa synth` crate sequence whose
//! reconstruction is subdivided to 375k triangles, exported with ICP and every format by
//! the `kpa` binary (one process per run, timed from start to exit, its peak resident
//! memory read from /proc), beside the decode-only floor (decoding every depth PNG on the
//! same threads) measured in the same run; then the same for 3000 frames (the long
//! sequence lists the same 300 image files ten times over with advancing timestamps, so
//! the work per frame is the same and only the length differs).
//! A one-frame export gives the part of each run that does not depend on its length
//! (starting, opening the sequence, finishing). `cargo bench --bench export` (a few
//! minutes).

use std::fmt::Write as _;
use std::path::Path;
use std::time::Instant;

use kpa::io::sequence::{OpenOptions, Sequence};
use kpa::synth::sequence::{SynthOptions, write_synthetic_sequence};
use rayon::prelude::*;

const FRAMES: usize = 300;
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
        .stdout(std::process::Stdio::null())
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
        seconds,
        peak_mib: peak,
        resident_mib: [at(0.1), at(0.5), at(0.9)],
    }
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
    let _ = std::fs::remove_dir_all(&dir);
}
