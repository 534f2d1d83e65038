//! Property tests: every parser, fed real and written files mutated in seeded random ways
//! (bit flips, overwritten ranges, boundary values in length fields, truncation, spliced
//! chunks, hostile numbers in text), returns a value or an error and never panics.
#![expect(
    clippy::unwrap_used,
    reason = "a test fails loudly on an unexpected error"
)]

mod common;

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};

use common::{SMALL_CAMERA, shared_data};
use kpa::io::klg::{KlgDepthEncoding, KlgImageEncoding, KlgLog};
use kpa::io::sequence::{OpenOptions, Sequence};
use kpa::synth::SyntheticRecording;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const HOSTILE_TEXT: [&str; 10] = [
    "nan",
    "-inf",
    "1e309",
    "-1",
    "0",
    "4294967296",
    "99999999999999999999",
    "#",
    ",",
    "\n",
];
const HOSTILE_WORDS: [u32; 5] = [0, u32::MAX, i32::MAX as u32, 0x8000_0000, 0x0001_0000];

fn mutate(rng: &mut ChaCha8Rng, original: &[u8]) -> Vec<u8> {
    let mut bytes = original.to_vec();
    if bytes.is_empty() {
        return bytes;
    }
    for _ in 0..rng.random_range(1..4) {
        let at = rng.random_range(0..bytes.len().max(1));
        match rng.random_range(0..7) {
            0 => {
                for _ in 0..rng.random_range(1..9) {
                    let i = rng.random_range(0..bytes.len());
                    bytes[i] ^= 1 << rng.random_range(0..8);
                }
            }
            1 => {
                let end = (at + rng.random_range(1..64)).min(bytes.len());
                rng.fill(&mut bytes[at..end]);
            }
            2 if bytes.len() >= 4 => {
                let at = at.min(bytes.len() - 4);
                let word = HOSTILE_WORDS[rng.random_range(0..HOSTILE_WORDS.len())];
                bytes[at..at + 4].copy_from_slice(&word.to_le_bytes());
            }
            3 => bytes.truncate(at),
            4 => {
                let end = (at + rng.random_range(1..256)).min(bytes.len());
                let chunk = bytes[at..end].to_vec();
                let to = rng.random_range(0..=bytes.len());
                bytes.splice(to..to, chunk);
            }
            5 => {
                let end = (at + rng.random_range(1..256)).min(bytes.len());
                bytes.drain(at..end);
            }
            _ => {
                let word = HOSTILE_TEXT[rng.random_range(0..HOSTILE_TEXT.len())];
                let end = (at + rng.random_range(0..4)).min(bytes.len());
                bytes.splice(at..end, word.bytes());
            }
        }
        if bytes.is_empty() {
            break;
        }
    }
    bytes
}

/// Runs `parse` on `iterations` mutations of `original`; fails listing every input that
/// panicked, saved under `keep` for replay.
fn never_panics(name: &str, original: &[u8], iterations: u64, parse: impl Fn(&[u8])) {
    let keep = std::env::temp_dir().join("kpa-mutated-inputs");
    let mut panicked: Vec<PathBuf> = Vec::new();
    for seed in 0..iterations {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let input = mutate(&mut rng, original);
        if catch_unwind(AssertUnwindSafe(|| parse(&input))).is_err() {
            std::fs::create_dir_all(&keep).unwrap();
            let path = keep.join(format!("{name}-seed{seed}"));
            std::fs::write(&path, &input).unwrap();
            panicked.push(path);
        }
    }
    assert!(
        panicked.is_empty(),
        "{name}: {} inputs panicked: {panicked:?}",
        panicked.len()
    );
}

fn with_file<T>(name: &str, bytes: &[u8], f: impl FnOnce(&Path) -> T) -> T {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join(name);
    std::fs::write(&path, bytes).unwrap();
    f(&path)
}

fn tiny_tum() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    SyntheticRecording::box_orbit(SMALL_CAMERA, 3)
        .write_tum(dir.path())
        .unwrap();
    dir
}

#[test]
fn ply_parser_survives_mutated_meshes_and_surfel_maps() {
    let mesh = kpa::synth::BoxScene::default().mesh(2);
    let mut surfels = mesh.clone();
    surfels.kind = kpa::model::ReconstructionKind::Surfels;
    surfels.triangles.clear();
    surfels.radii_m = Some(vec![0.01; surfels.positions_m.len()]);
    let ascii = "ply\nformat ascii 1.0\nelement vertex 4\nproperty double x\nproperty double y\nproperty double z\n\
                 property uchar red\nproperty uchar green\nproperty uchar blue\nelement face 2\n\
                 property list uchar uint vertex_indices\nend_header\n0 0 0 1 2 3\n1 0 0 1 2 3\n1 1 0 1 2 3\n0 1 0 1 2 3\n3 0 1 2\n3 0 2 3\n";
    for (name, bytes) in [
        ("mesh.ply", kpa::io::ply::to_binary_ply(&mesh)),
        ("surfels.ply", kpa::io::ply::to_binary_ply(&surfels)),
        ("ascii.ply", ascii.as_bytes().to_vec()),
    ] {
        never_panics(name, &bytes, 3000, |input| {
            let _ = kpa::io::ply::parse_ply(Path::new(name), input);
        });
    }
}

#[test]
fn ply_parser_survives_the_mutated_real_reconstruction() {
    let Some(folder) = shared_data("apc-tabletop-realsense") else {
        return;
    };
    let bytes = std::fs::read(folder.join("reconstruction_tsdf.ply")).unwrap();
    never_panics("reconstruction_tsdf.ply", &bytes, 100, |input| {
        let _ = kpa::io::ply::parse_ply(Path::new("reconstruction_tsdf.ply"), input);
    });
}

#[test]
fn klg_reader_survives_mutated_logs() {
    let dir = tempfile::tempdir().unwrap();
    let recording = SyntheticRecording::box_orbit(SMALL_CAMERA, 2);
    for (depth, image) in [
        (KlgDepthEncoding::Zlib, KlgImageEncoding::Jpeg),
        (KlgDepthEncoding::Raw, KlgImageEncoding::Raw),
    ] {
        recording
            .write_klg_folder(dir.path(), "log", depth, image)
            .unwrap();
        let bytes = std::fs::read(dir.path().join("log.klg")).unwrap();
        never_panics("log.klg", &bytes, 1500, |input| {
            with_file("log.klg", input, |path| {
                if let Ok(log) = KlgLog::open(path, 160, 120) {
                    for frame in 0..=log.frames.len() {
                        let _ = log.read_depth(frame);
                        let _ = log.read_rgb(frame);
                    }
                }
                let _ = KlgLog::jpeg_resolution(path);
            });
        });
    }
}

#[test]
fn text_parsers_survive_mutated_lists_trajectories_matrices_and_config() {
    let dir = tiny_tum();
    let rgb = std::fs::read(dir.path().join("rgb.txt")).unwrap();
    let trajectory = std::fs::read(dir.path().join("groundtruth.txt")).unwrap();
    let calibration = std::fs::read(dir.path().join("calibration.txt")).unwrap();
    let real_pose;
    let real_k;
    if let Some(folder) = shared_data("apc-tabletop-realsense") {
        real_pose = std::fs::read(folder.join("frame-000055.pose.txt")).unwrap();
        real_k = std::fs::read(folder.join("intrinsics.K.txt")).unwrap();
    } else {
        real_pose = b"1 0 0 0.1\n0 1 0 0\n0 0 1 0\n0 0 0 1\n".to_vec();
        real_k = b"615 0 298\n0 615 247\n0 0 1\n".to_vec();
    }
    let config = b"layout = \"tum\"\ndepth_units_per_m = 5000.0\ntrajectory = \"groundtruth.txt\"\n[intrinsics]\nfx = 1.0\nfy = 1.0\ncx = 1.0\ncy = 1.0\n";
    let text = |b: &[u8]| String::from_utf8_lossy(b).into_owned();
    never_panics("rgb.txt", &rgb, 2000, |input| {
        let _ = kpa::io::tum_lists::parse_image_list(Path::new("rgb.txt"), &text(input));
    });
    never_panics("groundtruth.txt", &trajectory, 2000, |input| {
        let _ =
            kpa::io::trajectory::parse_tum_trajectory(Path::new("groundtruth.txt"), &text(input));
    });
    never_panics("calibration.txt", &calibration, 2000, |input| {
        let _ = kpa::io::calibration::parse_calibration(&text(input), 640, 480);
    });
    never_panics("pose.txt", &real_pose, 2000, |input| {
        with_file("pose.txt", input, |path| {
            let _ = kpa::io::pose_matrix::read_pose_matrix(path);
        });
    });
    never_panics("intrinsics.K.txt", &real_k, 2000, |input| {
        with_file("intrinsics.K.txt", input, |path| {
            let _ = kpa::io::pose_matrix::read_intrinsics_matrix(path, 640, 480);
        });
    });
    never_panics("sequence.toml", config, 2000, |input| {
        let _ = kpa::io::sequence_config::SequenceConfig::parse(
            Path::new("sequence.toml"),
            &text(input),
        );
    });
}

#[test]
fn image_and_obj_readers_survive_mutated_files() {
    let depth_png = if let Some(folder) = shared_data("apc-tabletop-realsense") {
        std::fs::read(folder.join("frame-000031.depth.png")).unwrap()
    } else {
        let dir = tiny_tum();
        let list = std::fs::read_to_string(dir.path().join("depth.txt")).unwrap();
        let name = list
            .lines()
            .find(|l| !l.starts_with('#'))
            .unwrap()
            .split(' ')
            .nth(1)
            .unwrap()
            .to_owned();
        std::fs::read(dir.path().join(name)).unwrap()
    };
    never_panics("depth.png", &depth_png, 400, |input| {
        with_file("depth.png", input, |path| {
            let _ = kpa::io::depth_png::read_depth_png(path, 1000.0);
            let _ = kpa::io::depth_png::read_rgb(path);
        });
    });
    let obj = b"# cube\nmtllib x.mtl\no cube\nv 0 0 0 1 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvn 0 0 1\nvt 0 0\n\
                f 1/1/1 2/1/1 3/1/1 4/1/1\ng two\nv 0 0 1\nf 1 2 5\nf -1 -2 -3\nl 1 2\n";
    never_panics("mesh.obj", obj, 2000, |input| {
        with_file("mesh.obj", input, |path| {
            let _ = kpa::io::reconstruction::read_reconstruction(path);
        });
    });
}

#[test]
fn opening_a_sequence_survives_mutated_list_trajectory_and_config_files() {
    let dir = tiny_tum();
    std::fs::write(
        dir.path().join("sequence.toml"),
        "rgb_depth_max_difference_s = 0.02\n",
    )
    .unwrap();
    for name in [
        "depth.txt",
        "rgb.txt",
        "groundtruth.txt",
        "calibration.txt",
        "sequence.toml",
        "mesh.ply",
    ] {
        let path = dir.path().join(name);
        let original = std::fs::read(&path).unwrap();
        let iterations = if name == "mesh.ply" { 60 } else { 120 };
        never_panics(name, &original, iterations, |input| {
            std::fs::write(&path, input).unwrap();
            if let Ok(sequence) = Sequence::open(dir.path(), &OpenOptions::default()) {
                let _ = sequence.load_reconstruction();
                let _ = sequence.verify_frames();
            }
        });
        std::fs::write(&path, original).unwrap();
    }
}

#[test]
fn the_harness_reports_a_parser_that_panics() {
    let outcome = catch_unwind(|| {
        never_panics("panicky", b"0123456789", 200, |input| {
            assert!(!input.contains(&b'\n'), "a newline");
        });
    });
    assert!(
        outcome.is_err(),
        "a parser that panics on a hostile newline must fail the property"
    );
}
