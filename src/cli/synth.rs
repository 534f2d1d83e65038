//! `kpa synth`: write a synthetic sequence with ground truth.

use std::path::PathBuf;

use crate::synth::sequence::{SceneFacts, SynthError, SynthOptions, write_synthetic_sequence};

/// Arguments of `kpa synth`.
#[derive(Debug, Clone, clap::Args)]
pub struct SynthArgs {
    /// Output folder (absent or empty, unless --force).
    pub out: PathBuf,
    /// Object class: barrel, barrier, crate, gas_can, czech_hedgehog, robot, car or keyboard.
    #[arg(long, default_value = "crate")]
    pub class: String,
    /// Number of frames (30 per second of the camera loop).
    #[arg(long, default_value_t = 300)]
    pub frames: usize,
    /// Seed of every random choice: the same seed writes the same files.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Write an ElasticFusion surfel map as the reconstruction instead of a mesh.
    #[arg(long)]
    pub surfels: bool,
    /// Image size, WIDTHxHEIGHT.
    #[arg(long, default_value = "640x480", value_parser = parse_resolution)]
    pub resolution: (u32, u32),
    /// Split every reconstruction triangle into N² (a denser mesh, as real ones are).
    #[arg(long, default_value_t = 1, value_name = "N")]
    pub subdivide: usize,
    /// Replace the output folder if it exists.
    #[arg(long)]
    pub force: bool,
}

fn parse_resolution(text: &str) -> Result<(u32, u32), String> {
    let (w, h) = text
        .split_once('x')
        .ok_or("expected WIDTHxHEIGHT, e.g. 640x480")?;
    let (w, h) = (
        w.parse().map_err(|_| "bad width")?,
        h.parse().map_err(|_| "bad height")?,
    );
    // The renderer holds a few buffers of this size: 4096² is about 1 GB with them.
    if w > 4096 || h > 4096 {
        return Err(format!(
            "{w}x{h}: at most 4096 px a side for synthetic sequences"
        ));
    }
    crate::model::camera::check_image_size(w, h)?;
    Ok((w, h))
}

/// Runs the command.
pub fn run(args: &SynthArgs) -> Result<SceneFacts, SynthError> {
    let options = SynthOptions {
        class: args.class.clone(),
        frames: args.frames,
        seed: args.seed,
        surfels: args.surfels,
        width_px: args.resolution.0,
        height_px: args.resolution.1,
        subdivision: args.subdivide,
    };
    write_synthetic_sequence(&args.out, &options, args.force)
}
