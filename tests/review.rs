//! `kpa review` against a reference with known click noise: the reported statistics equal
//! an independent computation, and match the noise they were made with.

use std::process::Command;

use kpa::io::coco::{read_coco, write_coco};
use kpa::synth::random::{normal, stream};

#[test]
#[expect(
    clippy::too_many_lines,
    reason = "One review, every statistic recomputed in turn."
)]
fn review_statistics_match_an_independent_computation_on_known_noise() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("labels");
    let export = Command::new(env!("CARGO_BIN_EXE_kpa"))
        .args([
            "--export",
            "sample_sequences/crate-mesh",
            "--out",
            out.to_str().unwrap(),
            "--refine",
            "none",
            "--formats",
            "coco",
            "--quiet",
        ])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap();
    assert!(
        export.status.success(),
        "{}",
        String::from_utf8_lossy(&export.stderr)
    );
    // The reference: kpa's own projected labels with clicks of σ = 2 px.
    let labels = read_coco(&out.join("crate-mesh/coco.json")).unwrap();
    let mut reference = labels.clone();
    let mut rng = stream(12, 1);
    let sigma = 2.0;
    let mut distances = Vec::new();
    for annotation in &mut reference.annotations {
        for k in &mut annotation.keypoints {
            if k.visibility.labelled() {
                let (dx, dy) = (sigma * normal(&mut rng), sigma * normal(&mut rng));
                k.x_px += dx;
                k.y_px += dy;
                distances.push(dx.hypot(dy));
            }
        }
    }
    let reference_path = dir.path().join("reference.coco.json");
    write_coco(&reference_path, &reference).unwrap();

    let review_dir = dir.path().join("review");
    let output = Command::new(env!("CARGO_BIN_EXE_kpa"))
        .args([
            "review",
            "sample_sequences/crate-mesh",
            "--reference",
            reference_path.to_str().unwrap(),
            "--out",
            review_dir.to_str().unwrap(),
            "--json",
        ])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap();
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let review: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    assert_eq!(review["matched_images"], 50);
    let all = review["classes"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["class"] == "all")
        .unwrap();
    let none = all["methods"]
        .as_array()
        .unwrap()
        .iter()
        .find(|m| m["method"] == "none")
        .unwrap();

    // Independent statistics of the same distances.
    let n = distances.len();
    let mean = distances.iter().sum::<f64>() / n as f64;
    let sd = (distances.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt();
    let mut sorted = distances.clone();
    sorted.sort_by(f64::total_cmp);
    let median = if n % 2 == 1 {
        sorted[n / 2]
    } else {
        0.5 * (sorted[n / 2 - 1] + sorted[n / 2])
    };
    let stats = &none["all"];
    assert_eq!(stats["count"].as_u64().unwrap() as usize, n);
    assert!(
        (stats["mean_px"].as_f64().unwrap() - mean).abs() < 1e-9,
        "{stats} vs mean {mean}"
    );
    assert!(
        (stats["median_px"].as_f64().unwrap() - median).abs() < 1e-9,
        "{stats} vs median {median}"
    );
    assert!((stats["standard_error_px"].as_f64().unwrap() - sd / (n as f64).sqrt()).abs() < 1e-9);
    // And with the noise they came from: Rayleigh mean σ·√(π/2), within three standard errors.
    let expected = sigma * (std::f64::consts::PI / 2.0).sqrt();
    assert!(
        (mean - expected).abs() < 3.0 * sd / (n as f64).sqrt(),
        "mean {mean}, expected {expected}"
    );
    // Flags agree with kpa's own.
    assert!((none["visibility_agreement"].as_f64().unwrap() - 1.0).abs() < 1e-12);
    for file in [
        "review.md",
        "review.csv",
        "review.json",
        "histogram_crate.png",
        "histogram_all.png",
        "report.html",
    ] {
        assert!(review_dir.join(file).is_file(), "{file}");
    }
    let tiles = std::fs::read_dir(&review_dir)
        .unwrap()
        .filter(|e| {
            e.as_ref()
                .unwrap()
                .file_name()
                .to_string_lossy()
                .starts_with("tile_")
        })
        .count();
    assert_eq!(tiles, 6);
    let tile = image::open(review_dir.join(format!(
        "tile_{:06}.png",
        review["worst_frames"][0]["frame"].as_u64().unwrap()
    )))
    .unwrap();
    assert_eq!(
        (tile.width(), tile.height()),
        (640, 240),
        "frame and rendering side by side"
    );
    // Self-contained: every image is embedded, nothing is fetched.
    let html = std::fs::read_to_string(review_dir.join("report.html")).unwrap();
    assert_eq!(html.matches("src=\"data:image/png;base64,").count(), 2 + 6);
    assert!(!html.contains("src=\"http") && !html.contains("src=\"tile_"));
    let worst: Vec<f64> = review["worst_frames"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f["mean_distance_px"].as_f64().unwrap())
        .collect();
    assert!(
        worst.windows(2).all(|w| w[0] >= w[1]),
        "worst first: {worst:?}"
    );
    let csv = std::fs::read_to_string(review_dir.join("review.csv")).unwrap();
    assert!(csv.starts_with("class,method,subset,n,mean_px"));
    assert_eq!(csv.lines().count(), 1 + 2 * 4 * 3);
}
