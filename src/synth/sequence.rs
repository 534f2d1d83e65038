//! `kpa synth`: a synthetic recording as a user's would be after ElasticFusion, in the TUM
//! RGB-D layout, with its ground truth:
//!
//! | file | what |
//! |---|---|
//! | `rgb.txt`, `depth.txt`, `rgb/`, `depth/` | colour PNGs, each taken `colour_lag_s` after its depth image and rendered at the camera's pose then; depth PNGs at 5000 units/m with the sensor model of [`crate::synth::sensor`] |
//! | `calibration.txt` | `fx fy cx cy` |
//! | `groundtruth.txt` | the true trajectory, at every depth and colour image's time |
//! | `recording.freiburg` | the estimated trajectory at the depth images' times, with drift ([`crate::synth::drift`]) |
//! | `mesh.ply` or `recording.ply` | the reconstruction: the scene's mesh, or an ElasticFusion surfel map of it (`--surfels`) |
//! | `annotation.json` | the object's true 3D keypoints, as a user would have clicked them |
//! | `synthetic/true_labels.coco.json` | COCO keypoints of every frame's colour image from the true trajectory at its time |
//! | `synthetic/manual_labels.coco.json` | simulated manual clicks on every 5th frame |
//! | `synthetic/scene.json` | seed, class, object pose, drift size, the hand's frames |
//!
//! Everything is a function of the seed: the same command writes the same bytes.

use std::path::{Path, PathBuf};

use glam::{DAffine3, DVec3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::geometry::render::{PixelWindow, RenderOutputs, RenderedView, Renderer};
use crate::geometry::visibility::{PreparedObject, VisibilityParams};
use crate::io::class_schema::ClassLibrary;
use crate::io::coco::{CocoAnnotation, CocoCategory, CocoDataset, CocoImage, coco_box, write_coco};
use crate::io::trajectory::{TimedPose, format_tum_trajectory};
use crate::io::{calibration, depth_png, ply, tum_lists};
use crate::model::labels::{KeypointLabel, ObjectLabel, Visibility};
use crate::model::{Intrinsics, RgbImage};
use crate::synth::box_scene::look_at;
use crate::synth::random::{normal, stream};
use crate::synth::scene::SyntheticScene;
use crate::synth::truth::{TrueGeometry, TrueKeypoint};
use crate::synth::{drift, sensor, surfels};

/// What to generate.
#[derive(Debug, Clone, PartialEq)]
pub struct SynthOptions {
    /// Object class (a built-in schema with a generator).
    pub class: String,
    /// Number of frames.
    pub frames: usize,
    /// Seed of every random choice.
    pub seed: u64,
    /// Write an ElasticFusion surfel map instead of a mesh.
    pub surfels: bool,
    /// Image width, pixels.
    pub width_px: u32,
    /// Image height, pixels.
    pub height_px: u32,
    /// A reconstruction n² times as dense (1: as built), as real ones are: every mesh
    /// triangle split into n², or a surfel map's spacing divided by n.
    pub subdivision: usize,
    /// The camera loop's mean horizontal distance from the object's centre, metres; the
    /// loop swings 42% nearer and farther, at the same heights whatever the distance
    /// (0.95: the loop at 0.6-1.5 m; nearer puts the object close and big in the image,
    /// as users film it).
    pub camera_distance_m: f64,
    /// Moves the whole world (scene, trajectories, annotation) by a seeded random rigid
    /// motion, as a SLAM system puts its world frame wherever its first camera was: the
    /// same object filmed in two scenes then shares no frame (`kpa transfer`'s tests).
    pub random_world_frame: bool,
    /// The colour image is taken this long after the depth image, seconds, and rendered
    /// where the camera is then (a Kinect v1 takes them up to 15 ms apart); its labels
    /// are the truth at that pose. Negative: before.
    pub colour_lag_s: f64,
}

impl Default for SynthOptions {
    fn default() -> Self {
        Self {
            class: "crate".to_owned(),
            frames: 300,
            seed: 1,
            surfels: false,
            width_px: 640,
            height_px: 480,
            subdivision: 1,
            camera_distance_m: DEFAULT_CAMERA_DISTANCE_M,
            random_world_frame: false,
            colour_lag_s: DEFAULT_COLOUR_LAG_S,
        }
    }
}

/// The camera loop's mean horizontal distance from the object by default, metres.
pub const DEFAULT_CAMERA_DISTANCE_M: f64 = 0.95;
/// The farthest camera loop: still above the floor the scene is built on.
const MAX_CAMERA_DISTANCE_M: f64 = 1.3;
/// How far the loop's nearest point must stay outside the object's footprint, metres.
const CAMERA_CLEARANCE_M: f64 = 0.1;
/// The loop's nearest horizontal distance as a fraction of its mean.
const NEAREST_OF_MEAN: f64 = 0.55 / DEFAULT_CAMERA_DISTANCE_M;

/// Generation failed.
#[derive(Debug, thiserror::Error)]
pub enum SynthError {
    /// The class has no generator.
    #[error("no synthetic generator for class {0:?}; choose one of {list}", list = crate::synth::classes::SYNTHETIC_CLASSES.join(", "))]
    UnknownClass(String),
    /// The options make no sequence.
    #[error("{0}")]
    Options(String),
    /// The output folder exists and is not empty.
    #[error("{}: exists and is not empty; choose another folder or pass --force", .0.display())]
    Exists(PathBuf),
    /// A file could not be written.
    #[error(transparent)]
    File(#[from] crate::io::FileError),
    /// An image could not be written.
    #[error(transparent)]
    Image(#[from] depth_png::ImageFileError),
    /// A label file could not be written.
    #[error(transparent)]
    Coco(#[from] crate::io::coco::CocoError),
    /// The annotation could not be written.
    #[error(transparent)]
    Annotation(#[from] crate::io::annotation::AnnotationError),
}

/// Facts about the generated sequence.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SceneFacts {
    /// Seed.
    pub seed: u64,
    /// Class.
    pub class: String,
    /// Frames.
    pub frames: usize,
    /// The object's pose, row-major 4×4.
    pub world_from_object: [[f64; 4]; 4],
    /// Where the table's frame (z up, the table top at z = 0, the object's base centred at
    /// the origin) lies in the world, row-major 4×4: the identity unless the world frame
    /// was moved (`random_world_frame`).
    pub world_from_table: [[f64; 4]; 4],
    /// Largest drift translation over the sequence, metres.
    pub drift_peak_translation_m: f64,
    /// Largest drift rotation, degrees.
    pub drift_peak_rotation_deg: f64,
    /// First and last frame the hand is in front of the camera.
    pub hand_frames: [usize; 2],
    /// Reconstruction kind written.
    pub reconstruction: String,
}

const START_TIME_S: f64 = 1_305_031_102.175_304;
const FRAME_PERIOD_S: f64 = 1.0 / 30.0;
/// The colour image's lag behind the depth image unless asked otherwise, seconds.
pub const DEFAULT_COLOUR_LAG_S: f64 = 0.004;
/// Every this many frames gets simulated manual labels.
pub const MANUAL_EVERY: usize = 5;
/// Click noise of a person, pixels: visible, occluded keypoints.
pub const MANUAL_SIGMA_PX: (f64, f64) = (1.5, 4.0);
/// Probability of a gross mistake (a click 25–60 px off).
pub const MANUAL_GROSS_RATE: f64 = 0.03;

fn intrinsics_for(width_px: u32, height_px: u32) -> Intrinsics {
    let f = 528.0 * f64::from(width_px) / 640.0;
    Intrinsics {
        fx_px: f,
        fy_px: f,
        cx_px: (f64::from(width_px) - 1.0) / 2.0,
        cy_px: (f64::from(height_px) - 1.0) / 2.0,
        width_px,
        height_px,
    }
}

/// True camera poses: one loop around the object at `distance_m` mean horizontal distance
/// (0.6–1.5 m for the default 0.95), rising and falling.
fn camera_loop(
    frames: usize,
    target: DVec3,
    distance_m: f64,
    rng: &mut ChaCha8Rng,
) -> Vec<DAffine3> {
    let scale = distance_m / DEFAULT_CAMERA_DISTANCE_M;
    debug_assert!((scale * (0.95 - 0.4) - NEAREST_OF_MEAN * distance_m).abs() < 1e-9);
    let (phase_r, phase_h, start): (f64, f64, f64) = (
        rng.random_range(0.0..6.3),
        rng.random_range(0.0..6.3),
        rng.random_range(0.0..6.3),
    );
    (0..frames)
        .map(|i| {
            let t = i as f64 / frames as f64;
            let angle = start + std::f64::consts::TAU * t;
            let radius = scale * (0.95 + 0.4 * (2.0 * std::f64::consts::TAU * t + phase_r).sin());
            let height = 0.42 + 0.17 * (std::f64::consts::TAU * t + phase_h).sin();
            let eye = target + DVec3::new(radius * angle.cos(), radius * angle.sin(), height);
            let jitter = 0.01 * DVec3::new(normal(rng), normal(rng), normal(rng));
            look_at(eye, target + jitter)
        })
        .collect()
}

/// The true camera poses: the loop around the object, built in the table's frame and
/// moved with the world when it was moved.
fn true_camera_poses(options: &SynthOptions, scene: &SyntheticScene) -> Vec<DAffine3> {
    let table_from_world = scene.world_from_table.inverse();
    let mut poses = camera_loop(
        options.frames,
        table_from_world.transform_point3(scene.object_centre_m),
        options.camera_distance_m,
        &mut stream(options.seed, 2),
    );
    if options.random_world_frame {
        for pose in &mut poses {
            *pose = scene.world_from_table * *pose;
        }
    }
    poses
}

/// Writes a synthetic sequence into `folder` (which must be absent or empty unless
/// `force`): all files are written to a temporary folder beside it, then renamed into
/// place.
pub fn write_synthetic_sequence(
    folder: &Path,
    options: &SynthOptions,
    force: bool,
) -> Result<SceneFacts, SynthError> {
    if options.frames < 2 {
        return Err(SynthError::Options(
            "a sequence needs at least 2 frames".to_owned(),
        ));
    }
    if options.width_px < 32 || options.height_px < 32 {
        return Err(SynthError::Options(
            "images must be at least 32×32".to_owned(),
        ));
    }
    let library = ClassLibrary::built_in();
    let schema = library
        .get(&options.class)
        .ok_or_else(|| SynthError::UnknownClass(options.class.clone()))?;
    let mut scene = SyntheticScene::new(&options.class, &mut stream(options.seed, 1))
        .ok_or_else(|| SynthError::UnknownClass(options.class.clone()))?;
    check_camera_distance(options.camera_distance_m, &scene)?;
    if options.random_world_frame {
        scene.move_world(random_world_from_table(&mut stream(options.seed, 7)));
    }
    if options.subdivision > 1 && !options.surfels {
        scene.reconstruction =
            crate::synth::mesh_builder::subdivide(&scene.reconstruction, options.subdivision);
    }
    if folder.exists()
        && std::fs::read_dir(folder).map_or(true, |mut d| d.next().is_some())
        && !force
    {
        return Err(SynthError::Exists(folder.to_owned()));
    }
    let file_error = |path: &Path| {
        let path = path.to_owned();
        move |source| crate::io::FileError { path, source }
    };
    let name = folder
        .file_name()
        .map_or_else(|| "sequence".into(), |n| n.to_string_lossy().into_owned());
    let staging = folder.with_file_name(format!(".{name}.tmp-{}", std::process::id()));
    if staging.exists() {
        std::fs::remove_dir_all(&staging).map_err(file_error(&staging))?;
    }
    for sub in ["rgb", "depth", "synthetic"] {
        std::fs::create_dir_all(staging.join(sub)).map_err(file_error(&staging))?;
    }
    let facts = match write_into(&staging, options, schema, &scene) {
        Ok(facts) => facts,
        Err(e) => {
            // Nothing half-written stays behind (a full disk, say).
            let _ = std::fs::remove_dir_all(&staging);
            return Err(e);
        }
    };
    // Replace by moving the old folder aside first: a kill leaves one of them whole.
    let aside = folder.with_file_name(format!(".{name}.old-{}", std::process::id()));
    if folder.exists() {
        std::fs::rename(folder, &aside).map_err(file_error(folder))?;
    }
    if let Err(e) = std::fs::rename(&staging, folder) {
        let _ = std::fs::rename(&aside, folder);
        return Err(file_error(folder)(e).into());
    }
    if aside.exists() {
        std::fs::remove_dir_all(&aside).map_err(file_error(&aside))?;
    }
    Ok(facts)
}

/// A rigid motion with a uniformly random rotation and a translation up to 1 m along each
/// axis: a world frame as arbitrary as a SLAM system's (`random_world_frame` draws it
/// from stream 7 of the seed).
#[must_use]
pub fn random_world_from_table(rng: &mut ChaCha8Rng) -> DAffine3 {
    let q = glam::DVec4::new(normal(rng), normal(rng), normal(rng), normal(rng));
    let rotation = q
        .try_normalize()
        .map_or(glam::DQuat::IDENTITY, glam::DQuat::from_vec4);
    let translation = DVec3::new(
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
    );
    DAffine3::from_rotation_translation(rotation, translation)
}

/// Refuses a camera loop that would pass through the object or beyond the floor.
fn check_camera_distance(distance_m: f64, scene: &SyntheticScene) -> Result<(), SynthError> {
    let centre = scene.object_centre_m.truncate().as_vec2();
    let footprint_m = scene
        .object
        .positions_m
        .iter()
        .map(|p| f64::from(p.truncate().distance(centre)))
        .fold(0.0, f64::max);
    let nearest_m = footprint_m + CAMERA_CLEARANCE_M;
    let least_m = nearest_m / NEAREST_OF_MEAN;
    if distance_m.is_finite() && (least_m..=MAX_CAMERA_DISTANCE_M).contains(&distance_m) {
        return Ok(());
    }
    Err(SynthError::Options(format!(
        "a camera distance of {distance_m} m: for a {} it must lie within {least_m:.2}-{MAX_CAMERA_DISTANCE_M} m \
         (the loop comes to {:.0}% of it, and must stay {CAMERA_CLEARANCE_M} m outside the object)",
        scene.class,
        NEAREST_OF_MEAN * 100.0
    )))
}

/// Writes the image lists, the calibration and both trajectories (true and estimated).
fn write_lists(
    folder: &Path,
    intrinsics: &Intrinsics,
    rgb_list: &[(f64, String)],
    depth_list: &[(f64, String)],
    true_timed: &[TimedPose],
    estimated_timed: &[TimedPose],
) -> Result<(), SynthError> {
    let write =
        |name: &str, text: String| crate::io::write_atomically(&folder.join(name), text.as_bytes());
    let as_str = |list: &[(f64, String)]| -> String {
        let items: Vec<(f64, &str)> = list.iter().map(|(t, n)| (*t, n.as_str())).collect();
        tum_lists::format_image_list("kpa synth", &items)
    };
    write("rgb.txt", as_str(rgb_list))?;
    write("depth.txt", as_str(depth_list))?;
    write(
        "calibration.txt",
        calibration::format_calibration(intrinsics),
    )?;
    write(
        "groundtruth.txt",
        format!(
            "# true trajectory (kpa synth)\n# timestamp tx ty tz qx qy qz qw\n{}",
            format_tum_trajectory(true_timed)
        ),
    )?;
    write("recording.freiburg", format_tum_trajectory(estimated_timed))?;
    Ok(())
}

/// Writes the reconstruction (the scene's mesh, or a surfel map sampled from it, denser on
/// the object); returns its kind in words.
fn write_reconstruction(
    folder: &Path,
    options: &SynthOptions,
    scene: &SyntheticScene,
    prepared: &PreparedObject,
) -> Result<&'static str, SynthError> {
    if options.surfels {
        let object_lo = (prepared.region_min_m - DVec3::splat(0.05)).as_vec3();
        let object_hi = (prepared.region_max_m + DVec3::splat(0.05)).as_vec3();
        // Cameras are always above the table: faces looking down are never seen.
        let densify = options.subdivision.max(1) as f32;
        let table_from_world = scene.world_from_table.inverse();
        let up_in_world = scene.world_from_table.matrix3.col(2).as_vec3();
        let spacing = |p: glam::Vec3, normal: glam::Vec3| {
            let height_m = table_from_world.transform_point3(p.as_dvec3()).z;
            if normal.dot(up_in_world) < -0.9 {
                None
            } else if height_m < -0.5 {
                Some(0.03 / densify)
            } else if p.cmpge(object_lo).all() && p.cmple(object_hi).all() {
                Some(0.004 / densify)
            } else {
                Some(0.006 / densify)
            }
        };
        let map =
            surfels::sample_surfels(&scene.reconstruction, spacing, &mut stream(options.seed, 6));
        ply::write_binary_ply(&folder.join("recording.ply"), &map)?;
        Ok("surfels")
    } else {
        ply::write_binary_ply(&folder.join("mesh.ply"), &scene.reconstruction)?;
        Ok("mesh")
    }
}

/// The true labels of every frame and the simulated manual clicks of every
/// [`MANUAL_EVERY`]-th, as COCO datasets of one category.
struct TrueAndManualLabels {
    truth: CocoDataset,
    manual: CocoDataset,
}

impl TrueAndManualLabels {
    fn new(category: CocoCategory) -> Self {
        Self {
            truth: CocoDataset {
                categories: vec![category.clone()],
                ..CocoDataset::default()
            },
            manual: CocoDataset {
                categories: vec![category],
                ..CocoDataset::default()
            },
        }
    }

    /// Records frame `frame`'s true label (and clicks on it, every [`MANUAL_EVERY`]-th).
    fn record(
        &mut self,
        frame: usize,
        rgb_name: &str,
        label: &ObjectLabel,
        intrinsics: &Intrinsics,
        rng: &mut ChaCha8Rng,
    ) {
        let image_id = frame as u64 + 1;
        let image = CocoImage {
            id: image_id,
            file_name: rgb_name.to_owned(),
            width: intrinsics.width_px,
            height: intrinsics.height_px,
        };
        if let Some(annotation) = CocoAnnotation::from_label(image_id, image_id, 1, label) {
            if frame.is_multiple_of(MANUAL_EVERY) {
                self.manual.images.push(image.clone());
                self.manual
                    .annotations
                    .push(simulated_clicks(&annotation, label, intrinsics, rng));
            }
            self.truth.annotations.push(annotation);
        }
        self.truth.images.push(image);
    }
}

fn write_into(
    folder: &Path,
    options: &SynthOptions,
    schema: &crate::model::class_schema::ClassSchema,
    scene: &SyntheticScene,
) -> Result<SceneFacts, SynthError> {
    let intrinsics = intrinsics_for(options.width_px, options.height_px);
    let frames = options.frames;
    let true_poses = true_camera_poses(options, scene);
    let drifts = drift::drift(frames, &mut stream(options.seed, 3));
    let estimated: Vec<DAffine3> = true_poses
        .iter()
        .zip(&drifts)
        .map(|(t, d)| *t * *d)
        .collect();
    let hand_frames = [
        frames * 55 / 100,
        (frames * 70 / 100).max(frames * 55 / 100),
    ];
    let mut sensor_rng = stream(options.seed, 4);
    let mut manual_rng = stream(options.seed, 5);

    let annotation = scene.annotation(&format!("{}-1", scene.class));
    let params = VisibilityParams::default();
    let prepared = PreparedObject::new(
        &annotation.objects[0],
        Some(schema),
        &scene.reconstruction,
        &params,
    );

    let geometry = TrueGeometry::new(&scene.reconstruction, &scene.hand);
    let true_keypoints: Vec<Option<TrueKeypoint>> = prepared
        .keypoints
        .iter()
        .map(|k| {
            k.as_ref()
                .map(|k| TrueKeypoint::on(&scene.object, k.position_m))
        })
        .collect();
    let mut renderer = Renderer::new();
    let mut hand_renderer = Renderer::new();
    let mut labels = TrueAndManualLabels::new(CocoCategory::from_schema(1, schema));
    let mut rgb_list = Vec::new();
    let mut depth_list = Vec::new();
    let mut true_timed = Vec::new();
    let mut estimated_timed = Vec::new();
    for (i, world_from_camera) in true_poses.iter().enumerate() {
        let timestamp_s = START_TIME_S + i as f64 * FRAME_PERIOD_S;
        let camera_from_world = world_from_camera.inverse();
        // The colour image is taken `colour_lag_s` after the depth image, on the way to
        // the next frame's pose, and rendered there.
        let world_from_colour_camera = colour_camera_pose(&true_poses, i, options.colour_lag_s);
        let hand_progress = (hand_frames[0]..=hand_frames[1])
            .contains(&i)
            .then(|| (i - hand_frames[0]) as f64 / (hand_frames[1] - hand_frames[0]).max(1) as f64);
        let SimulatedFrame {
            raw_depth: raw,
            rgb,
        } = simulate_frame(
            [&mut renderer, &mut hand_renderer],
            scene,
            &intrinsics,
            [&camera_from_world, &world_from_colour_camera.inverse()],
            hand_progress,
            &mut sensor_rng,
        );
        let (depth_name, rgb_name, rgb_time) = write_frame_images(
            folder,
            &intrinsics,
            timestamp_s,
            options.colour_lag_s,
            &raw,
            rgb,
        )?;

        // Truth, for the colour image: pixels by the pinhole formula with its true pose;
        // visibility by ray casts against the true geometry, hand included (none of kpa's
        // tests).
        let label = true_label(
            &prepared,
            &true_keypoints,
            &geometry,
            &intrinsics,
            &world_from_colour_camera,
            hand_progress.map(SyntheticScene::hand_at).as_ref(),
            scene,
        );
        labels.record(i, &rgb_name, &label, &intrinsics, &mut manual_rng);
        rgb_list.push((rgb_time, rgb_name));
        depth_list.push((timestamp_s, depth_name));
        // The truth holds every image's pose, the colour camera's too; the estimated
        // trajectory, as a SLAM system writes it, only the depth images'.
        true_timed.push(TimedPose {
            timestamp_s,
            world_from_camera: *world_from_camera,
        });
        if options.colour_lag_s.abs() > 1e-12 {
            true_timed.push(TimedPose {
                timestamp_s: rgb_time,
                world_from_camera: world_from_colour_camera,
            });
        }
        estimated_timed.push(TimedPose {
            timestamp_s,
            world_from_camera: estimated[i],
        });
    }

    true_timed.sort_by(|a, b| a.timestamp_s.total_cmp(&b.timestamp_s));
    write_lists(
        folder,
        &intrinsics,
        &rgb_list,
        &depth_list,
        &true_timed,
        &estimated_timed,
    )?;
    let reconstruction_kind = write_reconstruction(folder, options, scene, &prepared)?;
    crate::io::annotation::write_annotation(
        &folder.join(crate::io::annotation::ANNOTATION_FILE),
        &annotation,
    )?;
    write_coco(
        &folder.join("synthetic/true_labels.coco.json"),
        &labels.truth,
    )?;
    write_coco(
        &folder.join("synthetic/manual_labels.coco.json"),
        &labels.manual,
    )?;
    let peak = |f: fn(&DAffine3) -> f64| drifts.iter().map(f).fold(0.0, f64::max);
    let facts = SceneFacts {
        seed: options.seed,
        class: scene.class.clone(),
        frames,
        world_from_object: crate::model::pose::pose_to_rows(&scene.world_from_object),
        world_from_table: crate::model::pose::pose_to_rows(&scene.world_from_table),
        drift_peak_translation_m: peak(|d| d.translation.length()),
        drift_peak_rotation_deg: peak(|d| {
            glam::DQuat::from_mat3(&d.matrix3)
                .angle_between(glam::DQuat::IDENTITY)
                .to_degrees()
        }),
        hand_frames,
        reconstruction: reconstruction_kind.to_owned(),
    };
    let text = serde_json::to_string_pretty(&facts).unwrap_or_default();
    crate::io::write_atomically(
        &folder.join("synthetic/scene.json"),
        (text + "\n").as_bytes(),
    )?;
    Ok(facts)
}

/// Writes a frame's depth and colour PNGs (the colour image stamped `colour_lag_s` after
/// the depth); returns their names and the colour image's time.
fn write_frame_images(
    folder: &Path,
    intrinsics: &Intrinsics,
    timestamp_s: f64,
    colour_lag_s: f64,
    raw: &[u16],
    rgb: Vec<u8>,
) -> Result<(String, String, f64), SynthError> {
    let depth_name = format!("depth/{timestamp_s:.6}.png");
    let rgb_time = timestamp_s + colour_lag_s;
    let rgb_name = format!("rgb/{rgb_time:.6}.png");
    depth_png::write_depth_png(
        &folder.join(&depth_name),
        intrinsics.width_px,
        intrinsics.height_px,
        raw,
    )?;
    depth_png::write_rgb(
        &folder.join(&rgb_name),
        &RgbImage {
            width_px: intrinsics.width_px,
            height_px: intrinsics.height_px,
            rgb,
        },
    )?;
    Ok((depth_name, rgb_name, rgb_time))
}

/// What the sensor records of one frame.
struct SimulatedFrame {
    /// The depth image's raw values (5000 per metre, as TUM's).
    raw_depth: Vec<u16>,
    /// The colour image, RGB bytes row by row.
    rgb: Vec<u8>,
}

/// The true pose of frame `i`'s colour camera, `lag_s` after its depth image: between its
/// pose and the next frame's (the frame before's for a negative lag; translation
/// linearly, rotation along the shortest arc); the motion continued past either end.
fn colour_camera_pose(true_poses: &[DAffine3], i: usize, lag_s: f64) -> DAffine3 {
    let share = lag_s / FRAME_PERIOD_S;
    let last = true_poses.len() - 1;
    if lag_s.abs() < 1e-12 || last == 0 {
        return true_poses[i];
    }
    // The two poses whose motion the colour camera's time lies on (or beyond).
    let first = if share > 0.0 {
        i.min(last - 1)
    } else {
        i.max(1) - 1
    };
    let (from, to) = (true_poses[first], true_poses[first + 1]);
    let share = (i - first) as f64 + share;
    let rotation = |pose: &DAffine3| glam::DQuat::from_mat3(&pose.matrix3).normalize();
    let mut turn_to = rotation(&to);
    if rotation(&from).dot(turn_to) < 0.0 {
        turn_to = -turn_to;
    }
    // from · (from⁻¹ · to)^share, the rotation's angle scaled: valid past the end too.
    let (axis, angle) = (rotation(&from).inverse() * turn_to).to_axis_angle();
    let turned = rotation(&from) * glam::DQuat::from_axis_angle(axis, angle * share);
    let moved = from.translation.lerp(to.translation, share);
    DAffine3::from_rotation_translation(turned, moved)
}

/// Simulates the sensor: its depth seen from `camera_from_world` and its colour from
/// `colour_camera_from_world` (taken at another time; each rendered with the scene
/// renderer of `[scene, hand]`), with the hand in front of the camera `hand_progress` of
/// the way through its frames, when it is there, and the scene's light turned into the
/// colour camera's frame.
fn simulate_frame(
    [renderer, hand_renderer]: [&mut Renderer; 2],
    scene: &SyntheticScene,
    intrinsics: &Intrinsics,
    [camera_from_world, colour_camera_from_world]: [&DAffine3; 2],
    hand_progress: Option<f64>,
    sensor_rng: &mut ChaCha8Rng,
) -> SimulatedFrame {
    let (w, h) = (intrinsics.width_px as usize, intrinsics.height_px as usize);
    let full = PixelWindow::full(intrinsics);
    let outputs = RenderOutputs {
        normals: true,
        colors: true,
        ..RenderOutputs::default()
    };
    let view = renderer.render(
        &scene.reconstruction,
        intrinsics,
        camera_from_world,
        full,
        outputs,
    );
    let colour_view = renderer.render(
        &scene.reconstruction,
        intrinsics,
        colour_camera_from_world,
        full,
        outputs,
    );
    let hand = hand_progress.map(|progress| {
        hand_renderer.render(
            &scene.hand,
            intrinsics,
            &SyntheticScene::hand_at(progress),
            full,
            outputs,
        )
    });
    let with_hand = |view: &RenderedView| {
        let mut exact_depth = view.depth_m.clone();
        let mut normals = view
            .normals
            .clone()
            .unwrap_or_else(|| vec![glam::Vec3::ZERO; w * h]);
        let mut albedo = view.colors.clone().unwrap_or_else(|| vec![[128; 3]; w * h]);
        if let Some(hand) = &hand {
            composite(&mut exact_depth, &mut normals, &mut albedo, hand);
        }
        (exact_depth, normals, albedo)
    };
    let (exact_depth, normals, _) = with_hand(&view);
    let measured = sensor::measure(
        &exact_depth,
        &normals,
        w,
        intrinsics.fx_px,
        intrinsics.cx_px,
        intrinsics.cy_px,
        sensor_rng,
    );
    let (colour_depth, colour_normals, albedo) = with_hand(&colour_view);
    let hit: Vec<bool> = colour_depth.iter().map(|d| *d > 0.0).collect();
    let light_in_camera = colour_camera_from_world
        .transform_vector3(sensor::LIGHT_TOWARDS_WORLD.as_dvec3())
        .normalize_or_zero()
        .as_vec3();
    let rgb = sensor::shade_rgb(&albedo, &colour_normals, &hit, light_in_camera, sensor_rng);
    let raw: Vec<u16> = measured
        .iter()
        .map(|d| (f64::from(*d) * 5000.0).round().clamp(0.0, 65_534.0) as u16)
        .collect();
    SimulatedFrame {
        raw_depth: raw,
        rgb,
    }
}

/// Puts the hand in front of the scene where it is nearer.
fn composite(
    depth: &mut [f32],
    normals: &mut [glam::Vec3],
    albedo: &mut [[u8; 3]],
    hand: &RenderedView,
) {
    let hand_normals = hand.normals.as_deref();
    let hand_colors = hand.colors.as_deref();
    for i in 0..depth.len() {
        let d = hand.depth_m[i];
        if d > 0.0 && (depth[i] == 0.0 || d < depth[i]) {
            depth[i] = d;
            if let Some(n) = hand_normals {
                normals[i] = n[i];
            }
            if let Some(c) = hand_colors {
                albedo[i] = c[i];
            }
        }
    }
}

/// The true label of the object in one frame (see [`crate::synth::truth`]).
fn true_label(
    object: &PreparedObject,
    true_keypoints: &[Option<TrueKeypoint>],
    geometry: &TrueGeometry,
    intrinsics: &Intrinsics,
    world_from_camera: &DAffine3,
    camera_from_hand: Option<&DAffine3>,
    scene: &SyntheticScene,
) -> ObjectLabel {
    let camera_from_world = world_from_camera.inverse();
    let keypoints = true_keypoints
        .iter()
        .map(|k| {
            let k = k.as_ref()?;
            let (pixel, visibility) =
                geometry.visibility(k, world_from_camera, intrinsics, camera_from_hand);
            Some(KeypointLabel {
                pixel,
                depth_m: camera_from_world.transform_point3(k.position_m).z,
                visibility,
            })
        })
        .collect();
    // The true box: the object's own mesh, projected.
    let (mut lo, mut hi) = (
        glam::DVec2::splat(f64::INFINITY),
        glam::DVec2::splat(f64::NEG_INFINITY),
    );
    for p in &scene.object.positions_m {
        if let Some(pixel) = intrinsics.project(camera_from_world.transform_point3(p.as_dvec3())) {
            lo = lo.min(pixel);
            hi = hi.max(pixel);
        }
    }
    let (wmax, hmax) = (
        f64::from(intrinsics.width_px) - 0.5,
        f64::from(intrinsics.height_px) - 0.5,
    );
    let bbox = [
        lo.x.max(-0.5),
        lo.y.max(-0.5),
        hi.x.min(wmax),
        hi.y.min(hmax),
    ];
    ObjectLabel {
        instance: object.instance.clone(),
        class: object.class.clone(),
        keypoint_names: object.keypoint_names.clone(),
        keypoints,
        bbox_px: (bbox[0] < bbox[2] && bbox[1] < bbox[3]).then_some(bbox),
    }
}

/// A person's clicks on the true keypoints: Gaussian noise (larger for occluded ones) and
/// a few gross mistakes; keypoints outside the image are not labelled.
fn simulated_clicks(
    truth: &CocoAnnotation,
    label: &ObjectLabel,
    intrinsics: &Intrinsics,
    rng: &mut ChaCha8Rng,
) -> CocoAnnotation {
    let mut clicks = truth.clone();
    for (k, keypoint) in label.keypoints.iter().enumerate() {
        let Some(keypoint) = keypoint else { continue };
        if !keypoint.visibility.in_image() {
            continue;
        }
        let sigma = if keypoint.visibility == Visibility::Visible {
            MANUAL_SIGMA_PX.0
        } else {
            MANUAL_SIGMA_PX.1
        };
        let (mut dx, mut dy) = (sigma * normal(rng), sigma * normal(rng));
        if rng.random::<f64>() < MANUAL_GROSS_RATE {
            let (angle, distance): (f64, f64) = (
                rng.random_range(0.0..std::f64::consts::TAU),
                rng.random_range(25.0..60.0),
            );
            dx += distance * angle.cos();
            dy += distance * angle.sin();
        }
        let click = &mut clicks.keypoints[k];
        click.x_px = (click.x_px + dx).clamp(0.0, f64::from(intrinsics.width_px) - 1.0);
        click.y_px = (click.y_px + dy).clamp(0.0, f64::from(intrinsics.height_px) - 1.0);
    }
    clicks.bbox = coco_box(label.bbox_px.unwrap_or([0.0; 4]));
    clicks
}
