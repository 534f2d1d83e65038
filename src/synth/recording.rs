//! A synthetic recording in memory and its writers for the TUM RGB-D, `.klg` and
//! 7-Scenes layouts, so that every loader is tested on files with known truth.

use std::path::Path;

use glam::DAffine3;

use crate::io::klg::{KlgDepthEncoding, KlgFrameToWrite, KlgImageEncoding, write_klg};
use crate::io::trajectory::{TimedPose, format_tum_trajectory};
use crate::io::{calibration, depth_png, ply, pose_matrix, tum_lists};
use crate::model::{Intrinsics, Reconstruction, RgbImage};
use crate::synth::BoxScene;

/// One rendered frame.
#[derive(Debug, Clone, PartialEq)]
pub struct SyntheticFrame {
    /// Depth timestamp, seconds.
    pub timestamp_s: f64,
    /// The true camera pose.
    pub world_from_camera: DAffine3,
    /// Exact depth, metres (0 = none).
    pub depth_m: Vec<f32>,
    /// Colour, RGB.
    pub rgb: Vec<u8>,
}

/// A rendered recording with its reconstruction.
#[derive(Debug, Clone, PartialEq)]
pub struct SyntheticRecording {
    /// Camera.
    pub intrinsics: Intrinsics,
    /// Frames in time order.
    pub frames: Vec<SyntheticFrame>,
    /// The scene's mesh.
    pub reconstruction: Reconstruction,
}

/// Writing a synthetic recording failed.
#[derive(Debug, thiserror::Error)]
pub enum WriteError {
    /// A file could not be written.
    #[error(transparent)]
    File(#[from] crate::io::FileError),
    /// An image could not be written.
    #[error(transparent)]
    Image(#[from] depth_png::ImageFileError),
    /// The log could not be written.
    #[error(transparent)]
    Klg(#[from] crate::io::klg::KlgError),
}

/// TUM-like start time, seconds.
const START_TIME_S: f64 = 1_305_031_102.175_304;
/// Frame period, seconds (30 Hz).
const FRAME_PERIOD_S: f64 = 1.0 / 30.0;
/// RGB lags depth by this in the TUM lists, seconds, as real sensors do.
const RGB_LAG_S: f64 = 0.004;

fn as_refs(list: &[(f64, String)]) -> Vec<(f64, &str)> {
    list.iter().map(|(t, n)| (*t, n.as_str())).collect()
}

fn to_units(depth_m: &[f32], units_per_m: f64) -> Vec<u16> {
    depth_m
        .iter()
        .map(|&d| (f64::from(d) * units_per_m).round().clamp(0.0, 65_534.0) as u16)
        .collect()
}

impl SyntheticRecording {
    /// Renders the box scene from `count` cameras orbiting at 0.8 m.
    #[must_use]
    pub fn box_orbit(intrinsics: Intrinsics, count: usize) -> Self {
        let scene = BoxScene::default();
        let frames = scene
            .orbit(count, 0.8, 0.45, 1.2)
            .into_iter()
            .enumerate()
            .map(|(i, world_from_camera)| {
                let (depth_m, rgb) = scene.render(&intrinsics, &world_from_camera);
                SyntheticFrame {
                    timestamp_s: START_TIME_S + i as f64 * FRAME_PERIOD_S,
                    world_from_camera,
                    depth_m,
                    rgb,
                }
            })
            .collect();
        Self {
            intrinsics,
            frames,
            reconstruction: scene.mesh(10),
        }
    }

    fn timed_poses(&self) -> Vec<TimedPose> {
        self.frames
            .iter()
            .map(|f| TimedPose {
                timestamp_s: f.timestamp_s,
                world_from_camera: f.world_from_camera,
            })
            .collect()
    }

    fn rgb_image(&self, frame: &SyntheticFrame) -> RgbImage {
        RgbImage {
            width_px: self.intrinsics.width_px,
            height_px: self.intrinsics.height_px,
            rgb: frame.rgb.clone(),
        }
    }

    /// Writes the TUM RGB-D layout: `rgb/`, `depth/` (5000 units/m), `rgb.txt`,
    /// `depth.txt`, `groundtruth.txt`, `calibration.txt` and `mesh.ply`.
    pub fn write_tum(&self, folder: &Path) -> Result<(), WriteError> {
        let create = |p: &Path| {
            std::fs::create_dir_all(p).map_err(|source| crate::io::FileError {
                path: p.to_owned(),
                source,
            })
        };
        create(&folder.join("rgb"))?;
        create(&folder.join("depth"))?;
        let (w, h) = (self.intrinsics.width_px, self.intrinsics.height_px);
        let mut rgb_list = Vec::new();
        let mut depth_list = Vec::new();
        for frame in &self.frames {
            let depth_name = format!("depth/{:.6}.png", frame.timestamp_s);
            let rgb_time = frame.timestamp_s + RGB_LAG_S;
            let rgb_name = format!("rgb/{rgb_time:.6}.png");
            depth_png::write_depth_png(
                &folder.join(&depth_name),
                w,
                h,
                &to_units(&frame.depth_m, 5000.0),
            )?;
            depth_png::write_rgb(&folder.join(&rgb_name), &self.rgb_image(frame))?;
            depth_list.push((frame.timestamp_s, depth_name));
            rgb_list.push((rgb_time, rgb_name));
        }
        let write = |name: &str, text: String| {
            crate::io::write_atomically(&folder.join(name), text.as_bytes())
        };
        write(
            "rgb.txt",
            tum_lists::format_image_list("color images", &as_refs(&rgb_list)),
        )?;
        write(
            "depth.txt",
            tum_lists::format_image_list("depth maps", &as_refs(&depth_list)),
        )?;
        write(
            "groundtruth.txt",
            format!(
                "# timestamp tx ty tz qx qy qz qw\n{}",
                format_tum_trajectory(&self.timed_poses())
            ),
        )?;
        write(
            "calibration.txt",
            calibration::format_calibration(&self.intrinsics),
        )?;
        ply::write_binary_ply(&folder.join("mesh.ply"), &self.reconstruction)?;
        Ok(())
    }

    /// Writes an ElasticFusion-style folder: `<name>.klg` with the given encodings,
    /// `<name>.freiburg` stamped with the depth timestamps, `calibration.txt`, `<name>.ply`.
    pub fn write_klg_folder(
        &self,
        folder: &Path,
        name: &str,
        depth_encoding: KlgDepthEncoding,
        image_encoding: KlgImageEncoding,
    ) -> Result<(), WriteError> {
        let depth_mm: Vec<Vec<u16>> = self
            .frames
            .iter()
            .map(|f| to_units(&f.depth_m, 1000.0))
            .collect();
        let frames: Vec<KlgFrameToWrite<'_>> = self
            .frames
            .iter()
            .zip(&depth_mm)
            .map(|(f, d)| KlgFrameToWrite {
                timestamp_us: (f.timestamp_s * 1e6).round() as i64,
                depth_mm: d,
                rgb: &f.rgb,
            })
            .collect();
        let (w, h) = (self.intrinsics.width_px, self.intrinsics.height_px);
        write_klg(
            &folder.join(format!("{name}.klg")),
            w,
            h,
            &frames,
            depth_encoding,
            image_encoding,
        )?;
        let poses: Vec<TimedPose> = frames
            .iter()
            .zip(&self.frames)
            .map(|(k, f)| TimedPose {
                timestamp_s: k.timestamp_us as f64 / 1e6,
                world_from_camera: f.world_from_camera,
            })
            .collect();
        crate::io::write_atomically(
            &folder.join(format!("{name}.freiburg")),
            format_tum_trajectory(&poses).as_bytes(),
        )?;
        crate::io::write_atomically(
            &folder.join("calibration.txt"),
            calibration::format_calibration(&self.intrinsics).as_bytes(),
        )?;
        ply::write_binary_ply(&folder.join(format!("{name}.ply")), &self.reconstruction)?;
        Ok(())
    }

    /// Writes the 7-Scenes / 3DMatch layout: `frame-XXXXXX.{color.png,depth.png,pose.txt}`
    /// (depth in millimetres), `camera-intrinsics.txt` and `mesh.ply`.
    pub fn write_frames(&self, folder: &Path) -> Result<(), WriteError> {
        let (w, h) = (self.intrinsics.width_px, self.intrinsics.height_px);
        for (i, frame) in self.frames.iter().enumerate() {
            let stem = folder.join(format!("frame-{i:06}"));
            let with = |suffix: &str| stem.with_file_name(format!("frame-{i:06}{suffix}"));
            depth_png::write_depth_png(
                &with(".depth.png"),
                w,
                h,
                &to_units(&frame.depth_m, 1000.0),
            )?;
            depth_png::write_rgb(&with(".color.png"), &self.rgb_image(frame))?;
            crate::io::write_atomically(
                &with(".pose.txt"),
                pose_matrix::format_pose_matrix(&frame.world_from_camera).as_bytes(),
            )?;
        }
        let k = &self.intrinsics;
        crate::io::write_atomically(
            &folder.join("camera-intrinsics.txt"),
            format!(
                "{} 0 {}\n0 {} {}\n0 0 1\n",
                k.fx_px, k.cx_px, k.fy_px, k.cy_px
            )
            .as_bytes(),
        )?;
        ply::write_binary_ply(&folder.join("mesh.ply"), &self.reconstruction)?;
        Ok(())
    }
}
