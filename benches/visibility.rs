//! Visibility against the ray-cast truth of `kpa synth` sequences (see
//! `kpa::synth::truth`), per class, on meshes and surfel maps, labelled at the true poses
//! without refinement: the fraction of keypoint slots whose COCO flag matches the truth,
//! with kpa's normal test at the keypoint's scale (the default) and with the paper's
//! single normal side by side. `cargo bench --bench visibility` (about two minutes).

use kpa::geometry::visibility::{NormalRule, VisibilityParams};
use kpa::pipeline::PipelineParams;
use kpa::review::accuracy::evaluate_visibility;
use kpa::synth::sequence::{SynthOptions, write_synthetic_sequence};

const FRAMES: usize = 90;

fn params(rule: NormalRule) -> PipelineParams {
    PipelineParams {
        visibility: VisibilityParams {
            normal_rule: rule,
            ..VisibilityParams::default()
        },
        ..PipelineParams::default()
    }
}

fn main() {
    let dir = std::env::temp_dir().join(format!("kpa-visibility-bench-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    println!(
        "Visibility agreement with ray-cast truth (`kpa synth`, {FRAMES} frames, 640×480, seed 11, true poses, no refinement):\n"
    );
    println!(
        "| class | reconstruction | keypoint slots | agreement, normals around the keypoint (default) | agreement, single normal (paper) | visible called occluded (of which by the z-buffer) | occluded called visible |"
    );
    println!("|---|---|---:|---:|---:|---:|---:|");
    for class in kpa::synth::classes::SYNTHETIC_CLASSES {
        for surfels in [false, true] {
            let folder = dir.join(format!("{class}-{surfels}"));
            let options = SynthOptions {
                class: class.to_owned(),
                frames: FRAMES,
                seed: 11,
                surfels,
                ..SynthOptions::default()
            };
            write_synthetic_sequence(&folder, &options, false).expect("write a synthetic sequence");
            let now = evaluate_visibility(&folder, params(NormalRule::Neighbourhood))
                .expect("evaluate the default rule");
            let paper = evaluate_visibility(&folder, params(NormalRule::SingleNormal))
                .expect("evaluate the single normal");
            println!(
                "| {class} | {} | {} | {:.1}% | {:.1}% | {} ({}) | {} |",
                if surfels { "surfel map" } else { "mesh" },
                now.slots,
                100.0 * now.fraction(),
                100.0 * paper.fraction(),
                now.visible_called_occluded,
                now.visible_called_occluded_by_model,
                now.occluded_called_visible
            );
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}
