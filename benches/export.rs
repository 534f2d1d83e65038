//! End-to-end labelling speed and memory: a 640×480 `kpa synth` crate sequence whose
//! reconstruction is subdivided to 371k triangles, exported with ICP and every format,
//! beside the decode-only floor (decoding every depth PNG on the same threads) measured
//! in the same run; then peak memory for 300 and 3000 frames (the long sequence lists the
//! same 300 image files ten times over with advancing timestamps, so the work per frame is
//! the same and only the length differs). `cargo bench --bench export` (a few minutes).

use std::fmt::Write as _;
use std::path::Path;
use std::time::Instant;

use kpa::export::run::{ExportOptions, export_sequences};
use kpa::io::sequence::{OpenOptions, Sequence};
use kpa::synth::sequence::{SynthOptions, write_synthetic_sequence};
use rayon::prelude::*;

const FRAMES: usize = 300;
const REPEATS: usize = 10;

fn peak_rss_mib() -> f64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    status
        .lines()
        .find(|l| l.starts_with("VmHWM:"))
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|kb| kb.parse::<f64>().ok())
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

fn reset_peak_rss() {
    // Linux: writing 5 resets the peak resident set size to the current one.
    let _ = std::fs::write("/proc/self/clear_refs", "5");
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
    let icp = kpa::refine::RefineMethod::Icp;
    for (what, refine, target_pixel_step) in [
        ("--refine icp", icp, 1),
        ("--refine icp --icp-target-step 2", icp, 2),
        ("--refine none", kpa::refine::RefineMethod::None, 1),
    ] {
        let out = dir.join(format!("labels-{}-{target_pixel_step}", refine.name()));
        let mut params = kpa::pipeline::PipelineParams::default();
        params.icp.target_pixel_step = target_pixel_step;
        let export = ExportOptions {
            out: Some(out),
            quiet: true,
            refine,
            params,
            ..ExportOptions::default()
        };
        reset_peak_rss();
        let start = Instant::now();
        let summary = export_sequences(std::slice::from_ref(&short), &export)
            .remove(0)
            .expect("export");
        let seconds = start.elapsed().as_secs_f64();
        rows.push((what, summary.labelled, seconds, peak_rss_mib()));
    }
    println!("\n| run | frames | seconds | frames/s | × decode-only | peak RSS MiB |");
    println!("|---|---:|---:|---:|---:|---:|");
    println!(
        "| decode every depth PNG (the floor) | {FRAMES} | {decode_s:.2} | {:.0} | 1.0 | |",
        FRAMES as f64 / decode_s
    );
    for (what, frames, seconds, rss) in &rows {
        println!(
            "| export, {what}, all formats | {frames} | {seconds:.2} | {:.0} | {:.1} | {rss:.0} |",
            *frames as f64 / seconds,
            seconds / decode_s
        );
    }

    let long = dir.join("long");
    long_sequence(&short, &long);
    let export = ExportOptions {
        out: Some(dir.join("labels-long")),
        quiet: true,
        ..ExportOptions::default()
    };
    reset_peak_rss();
    let start = Instant::now();
    let summary = export_sequences(&[long], &export)
        .remove(0)
        .expect("export long");
    let seconds = start.elapsed().as_secs_f64();
    println!(
        "| export of the {}-frame sequence, --refine icp | {} | {seconds:.2} | {:.0} | | {:.0} |",
        FRAMES * REPEATS,
        summary.labelled,
        summary.labelled as f64 / seconds,
        peak_rss_mib()
    );
    let _ = std::fs::remove_dir_all(&dir);
}
