//! Property test of the whole path: each input file of a bundled sample, mutated in seeded
//! random ways, then `kpa info` and the export on the sequence. Neither may panic (the
//! export turns a panic into an error of its own kind, which must never appear), and when
//! the export succeeds every label it wrote must refer to a readable frame of the size it
//! states.
#![expect(
    clippy::unwrap_used,
    reason = "a test fails loudly on an unexpected error"
)]

mod common;

use std::path::Path;

use kpa::export::format::Formats;
use kpa::export::run::{ExportError, ExportOptions, export_sequences};
use kpa::refine::RefineMethod;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn mutate(rng: &mut ChaCha8Rng, bytes: &mut Vec<u8>) {
    if bytes.is_empty() {
        return;
    }
    match rng.random_range(0..4) {
        0 => {
            for _ in 0..rng.random_range(1..9) {
                let i = rng.random_range(0..bytes.len());
                bytes[i] ^= 1 << rng.random_range(0..8);
            }
        }
        1 => {
            let at = rng.random_range(0..bytes.len());
            let end = (at + rng.random_range(1..32)).min(bytes.len());
            rng.fill(&mut bytes[at..end]);
        }
        2 => bytes.truncate(rng.random_range(0..bytes.len())),
        _ => {
            // A hostile number in place of a token of a text file.
            let words = ["nan", "-1", "0", "1e39", "4294967295", "-inf", "\"\""];
            let at = rng.random_range(0..bytes.len());
            let word = words[rng.random_range(0..words.len())].as_bytes();
            let end = (at + word.len()).min(bytes.len());
            bytes.splice(at..end, word.iter().copied());
        }
    }
}

/// Every image the COCO file names exists, has the stated size, and every annotation
/// names an image of the file.
fn check_labels(sequence: &Path, coco_path: &Path) {
    let coco = kpa::io::coco::read_coco(coco_path).unwrap();
    for image in &coco.images {
        let path = sequence.join(&image.file_name);
        let (w, h) = image::image_dimensions(&path)
            .unwrap_or_else(|e| panic!("{}: labelled but unreadable: {e}", path.display()));
        assert_eq!((w, h), (image.width, image.height), "{}", path.display());
    }
    for annotation in &coco.annotations {
        assert!(coco.images.iter().any(|i| i.id == annotation.image_id));
        for k in &annotation.keypoints {
            assert!(k.x_px.is_finite() && k.y_px.is_finite());
        }
    }
}

#[test]
fn info_and_export_survive_mutated_inputs_and_only_label_readable_frames() {
    let dir = tempfile::tempdir().unwrap();
    common::sample(dir.path(), "crate-mesh");
    let files = [
        "annotation.json",
        "calibration.txt",
        "rgb.txt",
        "depth.txt",
        "recording.freiburg",
        "mesh.ply",
        "depth/1305031102.275304.png",
        "rgb/1305031102.279304.png",
    ];
    let mut rng = ChaCha8Rng::seed_from_u64(1616);
    let (mut exported, mut refused) = (0, 0);
    for (f, file) in files.iter().enumerate() {
        for round in 0..5 {
            let name = format!("seq-{f}-{round}");
            let sequence = dir.path().join(&name);
            common::copy_dir(&dir.path().join("crate-mesh"), &sequence);
            let path = sequence.join(file);
            let mut bytes = std::fs::read(&path).unwrap_or_else(|_| panic!("{file}"));
            mutate(&mut rng, &mut bytes);
            std::fs::write(&path, &bytes).unwrap();

            let info = std::panic::catch_unwind(|| {
                let args = kpa::cli::info::InfoArgs {
                    sequence: kpa::cli::SequenceArgs {
                        sequence: sequence.clone(),
                        trajectory: None,
                    },
                    json: false,
                    verify: false,
                    class_folders: Vec::new(),
                };
                kpa::cli::info::report(&args).map(|r| kpa::cli::info::format_text(&r))
            });
            assert!(
                info.is_ok(),
                "kpa info panicked on mutated {file} (round {round})"
            );

            let options = ExportOptions {
                out: Some(dir.path().join("out")),
                refine: RefineMethod::None,
                formats: Formats::parse("coco").unwrap(),
                quiet: true,
                ..ExportOptions::default()
            };
            match export_sequences(std::slice::from_ref(&sequence), &options)
                .pop()
                .unwrap()
            {
                Ok(_) => {
                    exported += 1;
                    check_labels(
                        &sequence,
                        &dir.path().join("out").join(&name).join("coco.json"),
                    );
                }
                Err(ExportError::Panicked { message, .. }) => {
                    panic!("the export panicked on mutated {file} (round {round}): {message}")
                }
                Err(_) => refused += 1,
            }
        }
    }
    println!("{exported} mutated sequences exported, {refused} refused with an error");
    assert!(exported > 0 && refused > 0);
}
