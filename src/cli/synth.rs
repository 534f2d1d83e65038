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
    /// A reconstruction N² times as dense, as real ones are: every mesh triangle split
    /// into N², or N² times as many surfels.
    #[arg(long, default_value_t = 1, value_name = "N")]
    pub subdivide: usize,
    /// The camera loop's mean horizontal distance from the object, metres (it swings 42%
    /// nearer and farther at the same heights; 0.95 is a loop at 0.6-1.5 m; at 0.58 the
    /// crate's box covers a third of the image). A loop through the object is refused.
    #[arg(long, default_value_t = crate::synth::sequence::DEFAULT_CAMERA_DISTANCE_M, value_name = "M")]
    pub camera_distance_m: f64,
    /// Move the whole world (scene, trajectories, annotation) by a seeded random rigid
    /// motion, as a SLAM system's world frame lies wherever its first camera was: with
    /// another seed, the same object instance in another scene and frame (for `kpa
    /// transfer`).
    #[arg(long)]
    pub random_world_frame: bool,
    /// The colour image is taken this many milliseconds after the depth image (negative:
    /// before), rendered at the camera's pose then, with its true labels there; a Kinect
    /// v1 takes them up to 15 ms apart.
    #[arg(long, default_value_t = crate::synth::sequence::DEFAULT_COLOUR_LAG_S * 1e3, value_name = "MS", allow_negative_numbers = true)]
    pub colour_lag_ms: f64,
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
    crate::model::camera::check_image_size(w, h).map_err(|e| e.to_string())?;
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
        camera_distance_m: args.camera_distance_m,
        random_world_frame: args.random_world_frame,
        colour_lag_s: args.colour_lag_ms * 1e-3,
    };
    write_synthetic_sequence(&args.out, &options, args.force)
}

/// `kpa synth`: writes the sequence and prints what it holds.
pub fn main(args: &SynthArgs) -> anyhow::Result<std::process::ExitCode> {
    let facts = run(args)?;
    println!(
        "wrote {}: {} frames of a {} ({}), drift up to {:.1} mm and {:.2}°, hand in frames {}–{}",
        args.out.display(),
        facts.frames,
        facts.class,
        facts.reconstruction,
        facts.drift_peak_translation_m * 1e3,
        facts.drift_peak_rotation_deg,
        facts.hand_frames[0],
        facts.hand_frames[1]
    );
    Ok(std::process::ExitCode::SUCCESS)
}
