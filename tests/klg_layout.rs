//! ElasticFusion `.klg` logs: both depth encodings, every image encoding, damage.
#![expect(
    clippy::unwrap_used,
    reason = "a test fails loudly on an unexpected error"
)]

mod common;

use common::{SMALL_CAMERA, median, reprojection_depth_errors_m};
use kpa::io::klg::{KlgDepthEncoding, KlgImageEncoding, KlgLog};
use kpa::io::sequence::{OpenOptions, Sequence};
use kpa::io::sequence_config::Layout;
use kpa::model::{Location, Severity};
use kpa::synth::SyntheticRecording;

fn klg_folder(
    depth: KlgDepthEncoding,
    image: KlgImageEncoding,
) -> (tempfile::TempDir, SyntheticRecording) {
    let dir = tempfile::tempdir().unwrap();
    let recording = SyntheticRecording::box_orbit(SMALL_CAMERA, 4);
    recording
        .write_klg_folder(dir.path(), "log", depth, image)
        .unwrap();
    // The resolution is not in the log; say it, as a user of a non-640×480 camera must.
    std::fs::write(
        dir.path().join("sequence.toml"),
        "width_px = 160\nheight_px = 120\n",
    )
    .unwrap();
    (dir, recording)
}

#[test]
fn raw_and_zlib_depth_read_back_to_the_millimetre() {
    for encoding in [KlgDepthEncoding::Raw, KlgDepthEncoding::Zlib] {
        let (dir, recording) = klg_folder(encoding, KlgImageEncoding::Raw);
        let sequence = Sequence::open(dir.path(), &OpenOptions::default()).unwrap();
        assert_eq!(sequence.layout, Layout::Klg);
        assert!(sequence.problems.is_empty(), "{:?}", sequence.problems);
        assert_eq!(sequence.frames.len(), 4);
        assert!((sequence.depth_units_per_m.value - 1000.0).abs() < 1e-12);
        for (index, truth) in recording.frames.iter().enumerate() {
            let depth = sequence.load_depth(index).unwrap();
            for (measured, exact) in depth.depth_m.iter().zip(&truth.depth_m) {
                assert!(
                    (measured - exact).abs() <= 0.5e-3 + 1e-6,
                    "{encoding:?}: {measured} vs {exact}"
                );
            }
            // ElasticFusion stamps its trajectory with the depth timestamps: exact match.
            assert!(
                sequence.frames[index]
                    .world_from_camera
                    .unwrap()
                    .abs_diff_eq(truth.world_from_camera, 1e-8)
            );
        }
        let errors = reprojection_depth_errors_m(&sequence, 0, 1);
        assert!(
            median(&errors) < 1e-3,
            "{encoding:?}: median {}",
            median(&errors)
        );
    }
}

#[test]
fn raw_rgb_is_exact_and_jpeg_has_its_channels_swapped_back() {
    let (dir, recording) = klg_folder(KlgDepthEncoding::Zlib, KlgImageEncoding::Raw);
    let sequence = Sequence::open(dir.path(), &OpenOptions::default()).unwrap();
    assert_eq!(
        sequence.load_rgb(1).unwrap().unwrap().rgb,
        recording.frames[1].rgb
    );

    let (dir, recording) = klg_folder(KlgDepthEncoding::Zlib, KlgImageEncoding::Jpeg);
    let sequence = Sequence::open(dir.path(), &OpenOptions::default()).unwrap();
    let rgb = sequence.load_rgb(1).unwrap().unwrap().rgb;
    let truth = &recording.frames[1].rgb;
    // JPEG is lossy, but a swapped channel order would be off by ~100 on the coloured box.
    let mean_error: f64 = rgb
        .iter()
        .zip(truth)
        .map(|(a, b)| f64::from(a.abs_diff(*b)))
        .sum::<f64>()
        / rgb.len() as f64;
    assert!(mean_error < 6.0, "mean error {mean_error}");
    // The yellow face turns cyan if red and blue are swapped.
    let red_pixel = truth
        .chunks_exact(3)
        .position(|p| p == [200, 200, 40])
        .expect("the box's yellow face is in view");
    assert!(
        rgb[3 * red_pixel] > 150 && rgb[3 * red_pixel + 2] < 90,
        "{:?}",
        &rgb[3 * red_pixel..3 * red_pixel + 3]
    );
}

#[test]
fn the_jpeg_size_gives_the_resolution_when_none_is_configured() {
    let (dir, _) = klg_folder(KlgDepthEncoding::Zlib, KlgImageEncoding::Jpeg);
    std::fs::remove_file(dir.path().join("sequence.toml")).unwrap();
    let sequence = Sequence::open(dir.path(), &OpenOptions::default()).unwrap();
    assert_eq!(
        (
            sequence.intrinsics.value.width_px,
            sequence.intrinsics.value.height_px
        ),
        (160, 120)
    );
    assert!(sequence.load_depth(0).is_ok());
}

#[test]
fn frames_without_colour_load_depth_only() {
    let (dir, _) = klg_folder(KlgDepthEncoding::Raw, KlgImageEncoding::None);
    let sequence = Sequence::open(dir.path(), &OpenOptions::default()).unwrap();
    assert!(sequence.frames.iter().all(|f| f.rgb.is_none()));
    assert!(sequence.load_rgb(0).unwrap().is_none());
    assert!(sequence.load_depth(3).is_ok());
}

#[test]
fn a_truncated_log_keeps_the_frames_before_the_damage_and_names_frame_and_offset() {
    let (dir, _) = klg_folder(KlgDepthEncoding::Zlib, KlgImageEncoding::Jpeg);
    let path = dir.path().join("log.klg");
    let whole = KlgLog::open(&path, 160, 120).unwrap();
    let third = whole.frames[2];
    let bytes = std::fs::read(&path).unwrap();
    // Cut in the middle of frame 2's payload.
    let cut = third.header_offset as usize + 16 + third.depth_size as usize / 2;
    std::fs::write(&path, &bytes[..cut]).unwrap();

    let log = KlgLog::open(&path, 160, 120).unwrap();
    assert_eq!(log.frames.len(), 2);
    let damage = log.damage.as_ref().unwrap().to_string();
    assert!(
        damage.contains("frame 2")
            && damage.contains(&format!("byte offset {}", third.header_offset)),
        "{damage}"
    );

    let sequence = Sequence::open(dir.path(), &OpenOptions::default()).unwrap();
    assert_eq!(sequence.frames.len(), 2);
    assert!(sequence.load_depth(1).is_ok() && sequence.load_rgb(1).unwrap().is_some());
    let problem = sequence
        .problems
        .iter()
        .find(|p| p.severity == Severity::Error)
        .unwrap();
    assert_eq!(
        problem.location,
        Some(Location::ByteOffset(third.header_offset))
    );
    assert!(
        problem
            .message
            .contains("the 2 frames before it are usable"),
        "{}",
        problem.message
    );
    // The trajectory has 4 poses, only 2 frames remain: both get theirs.
    assert_eq!(sequence.trajectory.as_ref().unwrap().frames_with_pose, 2);
}

#[test]
fn corrupt_zlib_depth_is_an_error_for_that_frame_only() {
    let (dir, _) = klg_folder(KlgDepthEncoding::Zlib, KlgImageEncoding::Raw);
    let path = dir.path().join("log.klg");
    let log = KlgLog::open(&path, 160, 120).unwrap();
    let second = log.frames[1];
    drop(log);
    let mut bytes = std::fs::read(&path).unwrap();
    let start = second.header_offset as usize + 16;
    for b in &mut bytes[start + 2..start + 40] {
        *b ^= 0x5a;
    }
    std::fs::write(&path, &bytes).unwrap();
    let sequence = Sequence::open(dir.path(), &OpenOptions::default()).unwrap();
    let error = sequence.load_depth(1).unwrap_err().to_string();
    assert!(
        error.contains("frame 1") && error.contains("log.klg"),
        "{error}"
    );
    assert!(sequence.load_depth(0).is_ok() && sequence.load_depth(2).is_ok());
}

#[test]
fn a_file_that_is_not_a_log_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("x.klg"), [1u8, 2]).unwrap();
    let error = Sequence::open(dir.path(), &OpenOptions::default())
        .unwrap_err()
        .to_string();
    assert!(
        error.contains("x.klg") && error.contains("not a .klg log"),
        "{error}"
    );
    std::fs::write(dir.path().join("x.klg"), (-5i32).to_le_bytes()).unwrap();
    let error = Sequence::open(dir.path(), &OpenOptions::default())
        .unwrap_err()
        .to_string();
    assert!(error.contains("negative frame count"), "{error}");
}
