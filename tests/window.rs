//! The real window: `kpa SEQ --screenshot` under Xvfb opens eframe on wgpu (lavapipe on
//! machines without a GPU), shows the sample and writes a PNG of the window. Skipped,
//! with a printed line, where Xvfb is not installed.
#![cfg(feature = "gui")]
#![expect(
    clippy::unwrap_used,
    reason = "a test fails loudly on an unexpected error"
)]

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

#[test]
fn the_real_window_opens_the_sample_and_takes_a_screenshot() {
    if Command::new("Xvfb")
        .arg("-help")
        .stderr(Stdio::null())
        .stdout(Stdio::null())
        .status()
        .is_err()
    {
        println!("SKIPPED: Xvfb is not installed");
        return;
    }
    let (display, mut xvfb) = start_xvfb();
    let dir = tempfile::tempdir().unwrap();
    let png = dir.path().join("window.png");
    let sample = Path::new(env!("CARGO_MANIFEST_DIR")).join("sample_sequences/crate-mesh");
    let output = Command::new(env!("CARGO_BIN_EXE_kpa"))
        .arg(&sample)
        .arg("--screenshot")
        .arg(&png)
        .args(["--tab", "frame"])
        .env("DISPLAY", &display)
        .env("KPA_CONFIG_DIR", dir.path())
        .env_remove("WAYLAND_DISPLAY")
        .output()
        .unwrap();
    let _ = xvfb.kill();
    let _ = xvfb.wait();
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let image = image::open(&png).unwrap();
    assert_eq!((image.width(), image.height()), (1400, 900));
    // Not a blank window: the frame view shows the recording.
    let rgb = image.to_rgb8();
    let distinct: std::collections::BTreeSet<[u8; 3]> = rgb.pixels().map(|p| p.0).collect();
    assert!(distinct.len() > 1000, "{} colours", distinct.len());
}

/// Starts Xvfb on a free display and waits until it accepts connections (its socket
/// appears), instead of a fixed sleep that a loaded machine outlasts.
fn start_xvfb() -> (String, std::process::Child) {
    for number in (0..100).map(|i| 90 + (std::process::id() + i) % 100) {
        let socket = Path::new("/tmp/.X11-unix").join(format!("X{number}"));
        if socket.exists() {
            continue;
        }
        let display = format!(":{number}");
        let mut xvfb = Command::new("Xvfb")
            .args([
                display.as_str(),
                "-screen",
                "0",
                "1600x1000x24",
                "-nolisten",
                "tcp",
            ])
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        for _ in 0..200 {
            if socket.exists() {
                return (display, xvfb);
            }
            if xvfb.try_wait().unwrap().is_some() {
                break;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        let _ = xvfb.kill();
        let _ = xvfb.wait();
    }
    panic!("Xvfb did not start on any display from :90 to :189");
}
