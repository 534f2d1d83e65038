//! Writes `sample_sequences/tiny-box`: a box on a floor seen from 8 cameras at 160×120, in
//! the TUM RGB-D layout, rendered exactly. `cargo run --example write_tiny_sample`.

use std::path::Path;

use kpa::model::Intrinsics;
use kpa::synth::SyntheticRecording;

fn main() -> anyhow::Result<()> {
    let intrinsics = Intrinsics {
        fx_px: 132.0,
        fy_px: 132.0,
        cx_px: 79.5,
        cy_px: 59.5,
        width_px: 160,
        height_px: 120,
    };
    let folder = Path::new(env!("CARGO_MANIFEST_DIR")).join("sample_sequences/tiny-box");
    std::fs::create_dir_all(&folder)?;
    SyntheticRecording::box_orbit(intrinsics, 8).write_tum(&folder)?;
    println!("wrote {}", folder.display());
    Ok(())
}
