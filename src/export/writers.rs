//! The writers of a labelling run, fed frame by frame in order and finished at the end:
//! COCO keypoints, Ultralytics YOLO-pose, the hourglass trainer's layout, BOP poses, the
//! per-frame JSON Lines record and the keypoint shape models.

use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};

use glam::{DAffine3, DVec3};
use serde::Serialize;

use crate::export::coco::{
    CocoAnnotation, CocoCategory, CocoDataset, CocoImage, coco_box, write_coco,
};
use crate::export::layout::ClassLayout;
use crate::export::staging::link_file;
use crate::geometry::visibility::PreparedObject;
use crate::io::FileError;
use crate::model::Intrinsics;
use crate::model::labels::ObjectLabel;
use crate::model::object_frame::world_from_object;
use crate::model::pose::{pose_from_rows as from_rows, pose_to_rows as rows};
use crate::pipeline::ObjectResult;

/// Which formats to write.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[allow(clippy::struct_excessive_bools)] // One switch per format, named as on the command line.
pub struct Formats {
    /// `coco.json`.
    pub coco: bool,
    /// `yolo/`.
    pub yolo: bool,
    /// `hourglass/`.
    pub hourglass: bool,
    /// `bop/`.
    pub bop: bool,
    /// `frames.jsonl`.
    pub frames: bool,
    /// `shape_model/`.
    pub shape_model: bool,
}

impl Formats {
    /// Every format.
    pub const ALL: Self = Self {
        coco: true,
        yolo: true,
        hourglass: true,
        bop: true,
        frames: true,
        shape_model: true,
    };
    /// The names accepted by `--formats`.
    pub const NAMES: [&'static str; 6] =
        ["coco", "yolo", "hourglass", "bop", "frames", "shape-model"];

    /// Parses a comma-separated list (`all` for every format).
    pub fn parse(list: &str) -> Result<Self, String> {
        let mut formats = Self {
            coco: false,
            yolo: false,
            hourglass: false,
            bop: false,
            frames: false,
            shape_model: false,
        };
        for name in list.split(',').map(str::trim).filter(|n| !n.is_empty()) {
            match name {
                "all" => formats = Self::ALL,
                "coco" => formats.coco = true,
                "yolo" => formats.yolo = true,
                "hourglass" => formats.hourglass = true,
                "bop" => formats.bop = true,
                "frames" => formats.frames = true,
                "shape-model" => formats.shape_model = true,
                other => {
                    return Err(format!(
                        "unknown format {other:?}; choose from all, {}",
                        Self::NAMES.join(", ")
                    ));
                }
            }
        }
        Ok(formats)
    }
}

/// One labelled frame, as the writers receive it.
#[derive(Debug, Clone, Serialize)]
pub struct LabelledFrame {
    /// 0-based frame of the sequence.
    pub frame: usize,
    /// COCO image id (frame + 1).
    pub image_id: u64,
    /// RGB image path relative to the sequence folder.
    pub rgb: String,
    /// Depth timestamp, seconds.
    pub depth_timestamp_s: f64,
    /// The trajectory's pose, row-major 4×4.
    pub world_from_camera: [[f64; 4]; 4],
    /// Per object: projected and refined labels, refinement outcome.
    pub objects: Vec<ObjectResult>,
    /// The colour image, for frames without an image file (a `.klg` log): written to
    /// `images/` of the output.
    #[serde(skip)]
    pub extracted: Option<crate::model::RgbImage>,
}

fn rotation_rows(pose: &DAffine3) -> [f64; 9] {
    let m = pose.matrix3;
    [
        m.x_axis.x, m.y_axis.x, m.z_axis.x, m.x_axis.y, m.y_axis.y, m.z_axis.y, m.x_axis.z,
        m.y_axis.z, m.z_axis.z,
    ]
}

/// A flat, unique file name for a frame's image (`rgb/1.png` of frame 7 →
/// `000007_rgb_1.png`): a list may name one file for several frames.
fn flat_name(frame: usize, path: &str) -> String {
    format!(
        "{frame:06}_{}",
        path.replace(['/', '\\'], "_")
            .trim_start_matches(['.', '_'])
    )
}

fn create_dir(path: &Path) -> Result<(), FileError> {
    std::fs::create_dir_all(path).map_err(|source| FileError {
        path: path.to_owned(),
        source,
    })
}

fn write_text(path: &Path, text: &str) -> Result<(), FileError> {
    std::fs::write(path, text).map_err(|source| FileError {
        path: path.to_owned(),
        source,
    })
}

/// Writing labels failed.
#[derive(Debug, thiserror::Error)]
pub enum WriteError {
    /// A file.
    #[error(transparent)]
    File(#[from] FileError),
    /// COCO.
    #[error(transparent)]
    Coco(#[from] crate::export::coco::CocoError),
    /// HDF5.
    #[error("{}: cannot write HDF5: {message}", path.display())]
    Hdf5 {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
}

/// Where a frame's image is, for the links of the YOLO and hourglass folders.
enum ImageLink {
    /// A file of the sequence.
    Sequence(PathBuf),
    /// `images/<name>` of this output, written by the export: linked relatively, so the
    /// link survives the output's rename into place.
    Extracted(String),
}

impl ImageLink {
    fn link(&self, link: &Path) -> Result<(), FileError> {
        match self {
            Self::Sequence(target) => link_file(target, link),
            Self::Extracted(name) => {
                crate::export::staging::link_relative(&Path::new("../../images").join(name), link)
            }
        }
    }
}

/// One row of the hourglass trainer's annotation.
struct HourglassRow {
    name: String,
    part: Vec<[f64; 2]>,
    visible: Vec<u8>,
    center: [f64; 2],
    scale: f64,
    valid: bool,
}

/// Where an export writes.
#[derive(Debug, Clone, Copy)]
pub struct OutputPaths<'a> {
    /// The folder being written.
    pub staging: &'a Path,
    /// What it becomes (absolute), for files that name their own location.
    pub destination: &'a Path,
    /// The sequence folder, which image paths are relative to.
    pub sequence_root: &'a Path,
}

/// Every writer of one sequence's export.
pub struct Writers<'a> {
    staging: &'a Path,
    destination: PathBuf,
    sequence_root: PathBuf,
    formats: Formats,
    layout: &'a ClassLayout,
    intrinsics: Intrinsics,
    depth_units_per_m: f64,
    coco: CocoDataset,
    next_annotation_id: u64,
    frames_jsonl: Option<std::io::BufWriter<std::fs::File>>,
    hourglass: Vec<HourglassRow>,
    /// `scene_camera.json` and `scene_gt.json` entries, serialised as they come so that
    /// long sequences keep a string per frame, not a JSON tree.
    scene_camera: Vec<(usize, String)>,
    scene_gt: Vec<(usize, String)>,
    objects_world_from_object: Vec<(String, String, DAffine3)>,
}

impl<'a> Writers<'a> {
    /// Opens the writers in `paths.staging` (the folder becomes `paths.destination`).
    pub fn new(
        paths: OutputPaths<'a>,
        formats: Formats,
        layout: &'a ClassLayout,
        intrinsics: Intrinsics,
        depth_units_per_m: f64,
        objects: &[PreparedObject],
    ) -> Result<Self, WriteError> {
        let OutputPaths {
            staging,
            destination,
            sequence_root,
        } = paths;
        let frames_jsonl = if formats.frames {
            let path = staging.join("frames.jsonl");
            let file = std::fs::File::create(&path).map_err(|source| FileError { path, source })?;
            Some(std::io::BufWriter::new(file))
        } else {
            None
        };
        if formats.yolo {
            create_dir(&staging.join("yolo/images"))?;
            create_dir(&staging.join("yolo/labels"))?;
        }
        if formats.hourglass {
            create_dir(&staging.join("hourglass/annot"))?;
            create_dir(&staging.join("hourglass/images"))?;
        }
        if formats.bop {
            create_dir(&staging.join("bop"))?;
        }
        let coco = CocoDataset {
            categories: layout
                .classes
                .iter()
                .map(|c| CocoCategory::from_schema(c.id, &c.schema))
                .collect(),
            ..CocoDataset::default()
        };
        let objects_world_from_object = objects
            .iter()
            .map(|o| {
                let points: Vec<DVec3> =
                    o.keypoints.iter().flatten().map(|k| k.position_m).collect();
                (
                    o.instance.clone(),
                    o.class.clone(),
                    world_from_object(&points),
                )
            })
            .collect();
        Ok(Self {
            staging,
            destination: destination.to_owned(),
            sequence_root: sequence_root.to_owned(),
            formats,
            layout,
            intrinsics,
            depth_units_per_m,
            coco,
            next_annotation_id: 1,
            frames_jsonl,
            hourglass: Vec::new(),
            scene_camera: Vec::new(),
            scene_gt: Vec::new(),
            objects_world_from_object,
        })
    }

    /// Writes one frame.
    pub fn add(&mut self, frame: &LabelledFrame) -> Result<(), WriteError> {
        let k = self.intrinsics;
        if let Some(out) = &mut self.frames_jsonl {
            let line = serde_json::to_string(frame).unwrap_or_default();
            writeln!(out, "{line}").map_err(|source| FileError {
                path: self.staging.join("frames.jsonl"),
                source,
            })?;
        }
        let image = CocoImage {
            id: frame.image_id,
            file_name: frame.rgb.clone(),
            width: k.width_px,
            height: k.height_px,
        };
        let name = flat_name(frame.frame, &frame.rgb);
        let mut yolo_rows = String::new();
        let mut any = false;
        for object in &frame.objects {
            let label = &object.refined;
            let Some(class) = self.layout.get(&label.class) else {
                continue;
            };
            if let Some(annotation) =
                CocoAnnotation::from_label(self.next_annotation_id, frame.image_id, class.id, label)
            {
                self.next_annotation_id += 1;
                any = true;
                if self.formats.yolo {
                    yolo_rows.push_str(&yolo_row(
                        class.id as usize - 1,
                        &annotation,
                        self.layout.max_keypoints(),
                        &k,
                    ));
                }
                if self.formats.hourglass {
                    self.hourglass.push(hourglass_row(
                        &name,
                        class.channel_offset,
                        self.layout.channels,
                        label,
                        &annotation,
                        frame.frame,
                    ));
                }
                if self.formats.coco {
                    self.coco.annotations.push(annotation);
                }
            }
        }
        // The image the links point at: the sequence's file, or one written here.
        let source = if let Some(pixels) = &frame.extracted {
            let folder = self.staging.join("images");
            create_dir(&folder)?;
            let name = crate::export::run::extracted_image_name(frame.frame);
            crate::io::depth_png::write_rgb(&folder.join(&name), pixels).map_err(|e| {
                FileError {
                    path: folder.join(&name),
                    source: std::io::Error::other(e.to_string()),
                }
            })?;
            ImageLink::Extracted(name)
        } else {
            ImageLink::Sequence(self.sequence_root.join(&frame.rgb))
        };
        if any {
            if self.formats.coco {
                self.coco.images.push(image);
            }
            if self.formats.yolo {
                let stem = Path::new(&name)
                    .file_stem()
                    .map_or_else(|| name.clone(), |s| s.to_string_lossy().into_owned());
                write_text(
                    &self.staging.join("yolo/labels").join(format!("{stem}.txt")),
                    &yolo_rows,
                )?;
                source.link(&self.staging.join("yolo/images").join(&name))?;
            }
            if self.formats.hourglass {
                source.link(&self.staging.join("hourglass/images").join(&name))?;
            }
        }
        if self.formats.bop {
            self.add_bop(frame);
        }
        Ok(())
    }

    fn add_bop(&mut self, frame: &LabelledFrame) {
        let k = self.intrinsics;
        let trajectory_pose = from_rows(&frame.world_from_camera);
        // The corrected pose when refinement corrected the frame (the first object's).
        let world_from_camera = frame
            .objects
            .iter()
            .find_map(|o| o.corrected_world_from_camera.as_ref())
            .map_or(trajectory_pose, from_rows);
        let camera_from_world = world_from_camera.inverse();
        self.scene_camera.push((
            frame.frame,
            compact(&serde_json::json!({
                "cam_K": [k.fx_px, 0.0, k.cx_px, 0.0, k.fy_px, k.cy_px, 0.0, 0.0, 1.0],
                "depth_scale": 1000.0 / self.depth_units_per_m,
                "cam_R_w2c": rotation_rows(&camera_from_world),
                "cam_t_w2c": (camera_from_world.translation * 1000.0).to_array(),
            })),
        ));
        let gt: Vec<serde_json::Value> = frame
            .objects
            .iter()
            .filter_map(|o| {
                let (_, class, world_from_object) = self
                    .objects_world_from_object
                    .iter()
                    .find(|(i, _, _)| *i == o.refined.instance)?;
                let class = self.layout.get(class)?;
                let camera_from_object = o
                    .corrected_world_from_camera
                    .as_ref()
                    .map_or(camera_from_world, |c| from_rows(c).inverse())
                    * *world_from_object;
                Some(serde_json::json!({
                    "obj_id": class.id,
                    "cam_R_m2c": rotation_rows(&camera_from_object),
                    "cam_t_m2c": (camera_from_object.translation * 1000.0).to_array(),
                }))
            })
            .collect();
        self.scene_gt
            .push((frame.frame, compact(&serde_json::Value::Array(gt))));
    }

    /// Writes the files that need every frame.
    pub fn finish(mut self, shape_models: &[PreparedObject]) -> Result<(), WriteError> {
        if let Some(mut out) = self.frames_jsonl.take() {
            out.flush().map_err(|source| FileError {
                path: self.staging.join("frames.jsonl"),
                source,
            })?;
        }
        if self.formats.coco {
            write_coco(&self.staging.join("coco.json"), &self.coco)?;
        }
        if self.formats.yolo {
            write_text(&self.staging.join("yolo/dataset.yaml"), &self.yolo_yaml())?;
        }
        if self.formats.hourglass {
            self.write_hourglass()?;
        }
        if self.formats.bop {
            write_text(
                &self.staging.join("bop/scene_camera.json"),
                &json_object(&self.scene_camera),
            )?;
            write_text(
                &self.staging.join("bop/scene_gt.json"),
                &json_object(&self.scene_gt),
            )?;
            let objects: Vec<serde_json::Value> = self
                .objects_world_from_object
                .iter()
                .filter_map(|(instance, class, pose)| {
                    Some(serde_json::json!({"instance": instance, "class": class, "obj_id": self.layout.get(class)?.id, "world_from_object": rows(pose)}))
                })
                .collect();
            write_text(
                &self.staging.join("bop/objects.json"),
                &(serde_json::to_string_pretty(&objects).unwrap_or_default() + "\n"),
            )?;
        }
        if self.formats.shape_model {
            create_dir(&self.staging.join("shape_model"))?;
            for object in shape_models {
                crate::pose::shape_model::write_instance_model(
                    &self.staging.join("shape_model"),
                    object,
                )?;
            }
        }
        Ok(())
    }

    fn yolo_yaml(&self) -> String {
        let k = self.layout.max_keypoints();
        let flip: Vec<usize> = match self.layout.classes.as_slice() {
            [only] => only.schema.flip_indices(),
            _ => (0..k).collect(),
        };
        let mut yaml = String::from("# Ultralytics YOLO-pose dataset written by kpa export.\n");
        let _ = writeln!(yaml, "path: {}", self.destination.join("yolo").display());
        yaml.push_str("train: images\nval: images\n");
        let _ = writeln!(yaml, "kpt_shape: [{k}, 3]");
        let _ = writeln!(
            yaml,
            "flip_idx: [{}]",
            flip.iter()
                .map(ToString::to_string)
                .collect::<Vec<_>>()
                .join(", ")
        );
        yaml.push_str("names:\n");
        for class in &self.layout.classes {
            let _ = writeln!(yaml, "  {}: {}", class.id - 1, class.name);
        }
        yaml
    }

    fn write_hourglass(&self) -> Result<(), WriteError> {
        let annot = self.staging.join("hourglass/annot");
        for (split, valid) in [("train", false), ("valid", true)] {
            let rows: Vec<&HourglassRow> =
                self.hourglass.iter().filter(|r| r.valid == valid).collect();
            let channels = self.layout.channels;
            let part: Vec<f64> = rows
                .iter()
                .flat_map(|r| r.part.iter().flatten().copied())
                .collect();
            let visible: Vec<u8> = rows
                .iter()
                .flat_map(|r| r.visible.iter().copied())
                .collect();
            let center: Vec<f64> = rows.iter().flat_map(|r| r.center).collect();
            let scale: Vec<f64> = rows.iter().map(|r| r.scale).collect();
            let n = rows.len() as u64;
            let mut builder = hdf5_pure::FileBuilder::new();
            builder
                .create_dataset("part")
                .with_f64_data(&part)
                .with_shape(&[n, channels as u64, 2]);
            builder
                .create_dataset("visible")
                .with_u8_data(&visible)
                .with_shape(&[n, channels as u64]);
            builder
                .create_dataset("center")
                .with_f64_data(&center)
                .with_shape(&[n, 2]);
            builder
                .create_dataset("scale")
                .with_f64_data(&scale)
                .with_shape(&[n]);
            let path = annot.join(format!("{split}.h5"));
            let bytes = builder.finish().map_err(|e| WriteError::Hdf5 {
                path: path.clone(),
                message: e.to_string(),
            })?;
            std::fs::write(&path, bytes).map_err(|source| FileError {
                path: path.clone(),
                source,
            })?;
            let names = rows.iter().fold(String::new(), |mut text, r| {
                text.push_str(&r.name);
                text.push('\n');
                text
            });
            write_text(&annot.join(format!("{split}_images.txt")), &names)?;
        }
        write_text(
            &annot.join("classes.json"),
            &(serde_json::to_string_pretty(self.layout).unwrap_or_default() + "\n"),
        )?;
        Ok(())
    }
}

fn compact(value: &serde_json::Value) -> String {
    serde_json::to_string(value).unwrap_or_default()
}

/// A JSON object from entries already serialised, one per line, keyed by image id.
fn json_object(entries: &[(usize, String)]) -> String {
    let body: Vec<String> = entries
        .iter()
        .map(|(id, value)| format!("  \"{id}\": {value}"))
        .collect();
    format!("{{\n{}\n}}\n", body.join(",\n"))
}

/// One YOLO-pose row: class, box centre and size, then `x y v` per keypoint, all
/// normalised by the image size (pixel-index coordinates, as Ultralytics converts COCO);
/// classes with fewer keypoints than `keypoints` are padded with `0 0 0`.
fn yolo_row(class: usize, annotation: &CocoAnnotation, keypoints: usize, k: &Intrinsics) -> String {
    let (w, h) = (f64::from(k.width_px), f64::from(k.height_px));
    let [x, y, bw, bh] = annotation.bbox;
    let unit = |v: f64| v.clamp(0.0, 1.0);
    let mut row = format!(
        "{class} {:.6} {:.6} {:.6} {:.6}",
        unit((x + bw / 2.0) / w),
        unit((y + bh / 2.0) / h),
        unit(bw / w),
        unit(bh / h)
    );
    for j in 0..keypoints {
        match annotation.keypoints.get(3 * j..3 * j + 3) {
            Some(&[kx, ky, v]) if v > 0.0 => {
                let _ = write!(row, " {:.6} {:.6} {}", unit(kx / w), unit(ky / h), v as u8);
            }
            _ => row.push_str(" 0.000000 0.000000 0"),
        }
    }
    row.push('\n');
    row
}

/// One hourglass row: every keypoint in the image (visible or occluded; the method's
/// detector learns occluded keypoints too) at its pixel, (0, 0) otherwise; the class's
/// block of the shared channels; centre of the box, box side = 200 × scale = 1.25 × the
/// box's larger side. Every tenth frame (frame mod 10 = 9) goes to `valid`.
fn hourglass_row(
    name: &str,
    offset: usize,
    channels: usize,
    label: &ObjectLabel,
    annotation: &CocoAnnotation,
    frame: usize,
) -> HourglassRow {
    let mut part = vec![[0.0; 2]; channels];
    let mut visible = vec![0u8; channels];
    for (j, keypoint) in annotation.keypoints.chunks_exact(3).enumerate() {
        if keypoint[2] > 0.0 {
            // The trainer reads x > 0 as "present": keep a keypoint at column 0 present.
            part[offset + j] = [keypoint[0].max(1e-3), keypoint[1]];
            visible[offset + j] = u8::from(keypoint[2] >= 2.0);
        }
    }
    let [x, y, w, h] = coco_box(label.bbox_px.unwrap_or([0.0; 4]));
    HourglassRow {
        name: name.to_owned(),
        part,
        visible,
        center: [x + w / 2.0, y + h / 2.0],
        scale: 1.25 * w.max(h) / 200.0,
        valid: frame % 10 == 9,
    }
}
