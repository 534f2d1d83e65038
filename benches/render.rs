//! Rendering benchmark: 640×480 depth of 100k, 300k and 1M triangle meshes and a 300k
//! surfel map, beside the time to decode one 640×480 depth PNG (the per-frame floor of
//! any labelling pipeline), measured in the same run. `cargo bench --bench render`.

use std::time::{Duration, Instant};

use glam::{DVec3, Vec3};
use kpa::geometry::render::{PixelWindow, RenderOutputs, RenderedView, Renderer};
use kpa::model::reconstruction::NormalSource;
use kpa::model::{Intrinsics, Reconstruction, ReconstructionKind};
use kpa::synth::box_scene::look_at;

const CAMERA: Intrinsics = Intrinsics {
    fx_px: 528.0,
    fy_px: 528.0,
    cx_px: 320.0,
    cy_px: 240.0,
    width_px: 640,
    height_px: 480,
};

/// A wavy 2 m × 2 m terrain of about `triangles` triangles, all of it in view.
fn terrain(triangles: usize) -> Reconstruction {
    let n = ((triangles / 2) as f64).sqrt().round() as u32;
    let mut positions = Vec::with_capacity(((n + 1) * (n + 1)) as usize);
    for j in 0..=n {
        for i in 0..=n {
            let (x, y) = (
                -1.0 + 2.0 * i as f32 / n as f32,
                -1.0 + 2.0 * j as f32 / n as f32,
            );
            positions.push(Vec3::new(x, y, 0.05 * (7.0 * x).sin() * (5.0 * y).cos()));
        }
    }
    let mut faces = Vec::with_capacity((2 * n * n) as usize);
    for j in 0..n {
        for i in 0..n {
            let a = j * (n + 1) + i;
            faces.push([a, a + 1, a + n + 2]);
            faces.push([a, a + n + 2, a + n + 1]);
        }
    }
    let normals = kpa::geometry::normals::vertex_normals_from_faces(&positions, &faces);
    Reconstruction {
        kind: ReconstructionKind::Mesh,
        positions_m: positions,
        normals,
        normal_source: NormalSource::ComputedFromFaces,
        colors_rgb: None,
        radii_m: None,
        triangles: faces,
    }
}

/// Median and minimum of `runs` timed calls after 3 warm-up calls.
fn time(runs: usize, mut f: impl FnMut()) -> (Duration, Duration) {
    for _ in 0..3 {
        f();
    }
    let mut samples: Vec<Duration> = (0..runs)
        .map(|_| {
            let start = Instant::now();
            f();
            start.elapsed()
        })
        .collect();
    samples.sort();
    (samples[runs / 2], samples[0])
}

/// Times depth-only renders of `reconstruction` over the whole image and prints its row,
/// `what` naming it.
fn depth_row(reconstruction: &Reconstruction, what: &str, camera_from_world: &glam::DAffine3) {
    // A long-lived renderer and view, as the per-frame pipeline keeps them.
    let mut renderer = Renderer::new();
    let mut view = renderer.render(
        reconstruction,
        &CAMERA,
        camera_from_world,
        PixelWindow::full(&CAMERA),
        RenderOutputs::default(),
    );
    let (median, min) = time(30, || {
        renderer.render_into(
            reconstruction,
            &CAMERA,
            camera_from_world,
            RenderOutputs::default(),
            &mut view,
        );
    });
    let covered = view.depth_m.iter().filter(|d| **d > 0.0).count();
    println!(
        "| render depth, {what} ({:.0}% of pixels covered) | {:.2} | {:.2} |",
        100.0 * covered as f64 / CAMERA.width_px as f64 / CAMERA.height_px as f64,
        ms(median),
        ms(min)
    );
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

fn main() {
    println!(
        "threads: {}; CPU: {}",
        rayon::current_num_threads(),
        std::fs::read_to_string("/proc/cpuinfo")
            .ok()
            .and_then(
                |c| c.lines().find(|l| l.starts_with("model name")).map(|l| l
                    .split(':')
                    .nth(1)
                    .unwrap_or("")
                    .trim()
                    .to_owned())
            )
            .unwrap_or_else(|| "unknown".to_owned())
    );
    println!("| work (640×480) | median ms | min ms |");
    println!("|---|---:|---:|");
    let camera_from_world = look_at(DVec3::new(0.0, -1.4, 1.3), DVec3::ZERO).inverse();
    for triangles in [100_000, 300_000, 1_000_000] {
        let mesh = terrain(triangles);
        depth_row(
            &mesh,
            &format!("{}k triangles", mesh.triangles.len() / 1000),
            &camera_from_world,
        );
    }
    // A surfel map of the same terrain: about 300k discs, 3.6 mm apart with 5 mm radii
    // (about 1.4 px here, each pixel on about six discs, as in a close ElasticFusion map).
    let surfels = kpa::synth::surfels::sample_surfels(
        &terrain(100_000),
        |_, _| Some(0.0036),
        &mut kpa::synth::random::stream(1, 0),
    );
    depth_row(
        &surfels,
        &format!("{}k surfels", surfels.positions_m.len() / 1000),
        &camera_from_world,
    );
    let mesh = terrain(300_000);
    let outputs = RenderOutputs {
        normals: true,
        colors: false,
        ..RenderOutputs::default()
    };
    let mut renderer = Renderer::new();
    let mut shaded: RenderedView = renderer.render(
        &mesh,
        &CAMERA,
        &camera_from_world,
        PixelWindow::full(&CAMERA),
        outputs,
    );
    let (median, min) = time(30, || {
        renderer.render_into(&mesh, &CAMERA, &camera_from_world, outputs, &mut shaded);
    });
    println!(
        "| render depth + normals, 300k triangles | {:.2} | {:.2} |",
        ms(median),
        ms(min)
    );

    // The decode floor: a 640×480 depth PNG from `kpa synth` (sensor noise model, holes).
    let dir = tempfile_dir();
    let options = kpa::synth::sequence::SynthOptions {
        frames: 2,
        ..Default::default()
    };
    kpa::synth::sequence::write_synthetic_sequence(&dir.join("s"), &options, false)
        .expect("write a synthetic sequence");
    let list = std::fs::read_to_string(dir.join("s/depth.txt")).expect("depth.txt");
    let name = list
        .lines()
        .find(|l| !l.starts_with('#'))
        .and_then(|l| l.split(' ').nth(1))
        .expect("a depth image");
    let path = dir.join("s").join(name);
    let (median, min) = time(30, || {
        let _ = kpa::io::depth_png::read_depth_png(&path, 5000.0).expect("decode");
    });
    println!(
        "| decode one depth PNG (kpa synth, sensor noise) | {:.2} | {:.2} |",
        ms(median),
        ms(min)
    );
    let real = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/data/apc-tabletop-realsense/frame-000055.depth.png");
    if real.is_file() {
        let (median, min) = time(30, || {
            let _ = kpa::io::depth_png::read_depth_png(&real, 1000.0).expect("decode");
        });
        println!(
            "| decode one depth PNG (real RealSense frame) | {:.2} | {:.2} |",
            ms(median),
            ms(min)
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

fn tempfile_dir() -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("kpa-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("create a temporary folder");
    dir
}
