//! The writers of a labelling run, fed frame by frame in order and finished at the end:
//! COCO keypoints, Ultralytics YOLO-pose, the hourglass trainer's layout, BOP poses, the
//! per-frame JSON Lines record and the keypoint shape models.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use glam::{DAffine3, DVec3};
use serde::Serialize;

use crate::export::coco::{CocoAnnotation, CocoCategory, CocoImage, coco_box};
use crate::export::hdf5::{Dataset, Element, Hdf5Error, write_hdf5};
use crate::export::layout::ClassLayout;
use crate::export::staging::link_file;
use crate::export::streamed::{JsonElements, JsonObjectFile, StreamedFile};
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
    /// HDF5.
    #[error(transparent)]
    Hdf5(#[from] Hdf5Error),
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

/// Where the hourglass annotation of one split goes while frames arrive: the image list
/// in place, each array's bytes in a file of the staging folder's `.parts/`, turned into
/// `{split}.h5` at the end.
struct HourglassSplit {
    name: &'static str,
    images: StreamedFile,
    part: StreamedFile,
    visible: StreamedFile,
    center: StreamedFile,
    scale: StreamedFile,
    rows: u64,
}

impl HourglassSplit {
    fn create(annot: &Path, parts: &Path, name: &'static str) -> Result<Self, FileError> {
        let part_file = |array: &str| StreamedFile::create(&parts.join(format!("{name}.{array}")));
        Ok(Self {
            name,
            images: StreamedFile::create(&annot.join(format!("{name}_images.txt")))?,
            part: part_file("part")?,
            visible: part_file("visible")?,
            center: part_file("center")?,
            scale: part_file("scale")?,
            rows: 0,
        })
    }

    fn push(&mut self, row: &HourglassRow) -> Result<(), FileError> {
        self.images.write(row.name.as_bytes())?;
        self.images.write(b"\n")?;
        for point in &row.part {
            self.part.write_f64(point)?;
        }
        self.visible.write(&row.visible)?;
        self.center.write_f64(&row.center)?;
        self.scale.write_f64(&[row.scale])?;
        self.rows += 1;
        Ok(())
    }

    /// Writes `{split}.h5` beside the image list and removes the array files.
    fn finish(self, annot: &Path, channels: usize) -> Result<(), WriteError> {
        let (n, k) = (self.rows, channels as u64);
        self.images.finish()?;
        let datasets = [
            ("part", Element::F64, vec![n, k, 2], self.part.finish()?),
            ("visible", Element::U8, vec![n, k], self.visible.finish()?),
            ("center", Element::F64, vec![n, 2], self.center.finish()?),
            ("scale", Element::F64, vec![n], self.scale.finish()?),
        ]
        .map(|(name, element, shape, data)| Dataset {
            name: name.to_owned(),
            element,
            shape,
            data,
        });
        write_hdf5(&annot.join(format!("{}.h5", self.name)), &datasets)?;
        for dataset in &datasets {
            std::fs::remove_file(&dataset.data).map_err(|source| FileError {
                path: dataset.data.clone(),
                source,
            })?;
        }
        Ok(())
    }
}

/// COCO's images and annotations as they arrive, spliced into `coco.json` at the end.
struct CocoStream {
    images: JsonElements,
    annotations: JsonElements,
    categories: Vec<CocoCategory>,
}

impl CocoStream {
    /// Writes `path`: the same bytes as serialising the whole dataset at once.
    fn finish(self, path: &Path) -> Result<(), FileError> {
        let images = self.images.finish()?;
        let annotations = self.annotations.finish()?;
        let categories = serde_json::to_vec(&self.categories).map_err(|e| FileError {
            path: path.to_owned(),
            source: std::io::Error::other(e),
        })?;
        let mut out = StreamedFile::create(path)?;
        out.write(b"{\"images\":[")?;
        out.append_file(&images)?;
        out.write(b"],\"annotations\":[")?;
        out.append_file(&annotations)?;
        out.write(b"],\"categories\":")?;
        out.write(&categories)?;
        out.write(b"}")?;
        out.finish()?;
        for part in [images, annotations] {
            std::fs::remove_file(&part).map_err(|source| FileError { path: part, source })?;
        }
        Ok(())
    }
}

/// The staging folder's subfolder for records that are assembled into their files at
/// the end; removed then.
const PARTS: &str = ".parts";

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

/// Every writer of one sequence's export. Every record goes to a file as its frame
/// arrives, so memory does not grow with the sequence; the single-file formats are
/// assembled from those files at the end.
pub struct Writers<'a> {
    staging: &'a Path,
    destination: PathBuf,
    sequence_root: PathBuf,
    formats: Formats,
    layout: &'a ClassLayout,
    intrinsics: Intrinsics,
    depth_units_per_m: f64,
    coco: Option<CocoStream>,
    next_annotation_id: u64,
    frames_jsonl: Option<StreamedFile>,
    /// Train and valid.
    hourglass: Option<[HourglassSplit; 2]>,
    scene_camera: Option<JsonObjectFile>,
    scene_gt: Option<JsonObjectFile>,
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
            Some(StreamedFile::create(&staging.join("frames.jsonl"))?)
        } else {
            None
        };
        let parts = staging.join(PARTS);
        if formats.coco || formats.hourglass {
            create_dir(&parts)?;
        }
        if formats.yolo {
            create_dir(&staging.join("yolo/images"))?;
            create_dir(&staging.join("yolo/labels"))?;
        }
        let hourglass = if formats.hourglass {
            let annot = staging.join("hourglass/annot");
            create_dir(&annot)?;
            create_dir(&staging.join("hourglass/images"))?;
            Some([
                HourglassSplit::create(&annot, &parts, "train")?,
                HourglassSplit::create(&annot, &parts, "valid")?,
            ])
        } else {
            None
        };
        let (scene_camera, scene_gt) = if formats.bop {
            create_dir(&staging.join("bop"))?;
            (
                Some(JsonObjectFile::create(
                    &staging.join("bop/scene_camera.json"),
                )?),
                Some(JsonObjectFile::create(&staging.join("bop/scene_gt.json"))?),
            )
        } else {
            (None, None)
        };
        let coco = if formats.coco {
            Some(CocoStream {
                images: JsonElements::create(&parts.join("coco.images"))?,
                annotations: JsonElements::create(&parts.join("coco.annotations"))?,
                categories: layout
                    .classes
                    .iter()
                    .map(|c| CocoCategory::from_schema(c.id, &c.schema))
                    .collect(),
            })
        } else {
            None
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
            hourglass,
            scene_camera,
            scene_gt,
            objects_world_from_object,
        })
    }

    /// Writes one frame.
    pub fn add(&mut self, frame: &LabelledFrame) -> Result<(), WriteError> {
        let k = self.intrinsics;
        if let Some(out) = &mut self.frames_jsonl {
            let mut line = serde_json::to_vec(frame).unwrap_or_default();
            line.push(b'\n');
            out.write(&line)?;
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
                if let Some(splits) = &mut self.hourglass {
                    let row = hourglass_row(
                        &name,
                        class.channel_offset,
                        self.layout.channels,
                        label,
                        &annotation,
                        frame.frame,
                    );
                    splits[usize::from(row.valid)].push(&row)?;
                }
                if let Some(coco) = &mut self.coco {
                    coco.annotations.push(&annotation)?;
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
            if let Some(coco) = &mut self.coco {
                coco.images.push(&image)?;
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
            self.add_bop(frame)?;
        }
        Ok(())
    }

    fn add_bop(&mut self, frame: &LabelledFrame) -> Result<(), FileError> {
        let k = self.intrinsics;
        let trajectory_pose = from_rows(&frame.world_from_camera);
        // The corrected pose when refinement corrected the frame (the first object's).
        let world_from_camera = frame
            .objects
            .iter()
            .find_map(|o| o.corrected_world_from_camera.as_ref())
            .map_or(trajectory_pose, from_rows);
        let camera_from_world = world_from_camera.inverse();
        if let Some(scene_camera) = &mut self.scene_camera {
            scene_camera.push(
                &frame.frame.to_string(),
                &compact(&serde_json::json!({
                    "cam_K": [k.fx_px, 0.0, k.cx_px, 0.0, k.fy_px, k.cy_px, 0.0, 0.0, 1.0],
                    "depth_scale": 1000.0 / self.depth_units_per_m,
                    "cam_R_w2c": rotation_rows(&camera_from_world),
                    "cam_t_w2c": (camera_from_world.translation * 1000.0).to_array(),
                })),
            )?;
        }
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
        if let Some(scene_gt) = &mut self.scene_gt {
            scene_gt.push(
                &frame.frame.to_string(),
                &compact(&serde_json::Value::Array(gt)),
            )?;
        }
        Ok(())
    }

    /// Writes the files that need every frame.
    pub fn finish(mut self, shape_models: &[PreparedObject]) -> Result<(), WriteError> {
        if let Some(out) = self.frames_jsonl.take() {
            out.finish()?;
        }
        if let Some(coco) = self.coco.take() {
            coco.finish(&self.staging.join("coco.json"))?;
        }
        if self.formats.yolo {
            write_text(&self.staging.join("yolo/dataset.yaml"), &self.yolo_yaml())?;
        }
        if let Some(splits) = self.hourglass.take() {
            let annot = self.staging.join("hourglass/annot");
            for split in splits {
                split.finish(&annot, self.layout.channels)?;
            }
            write_text(
                &annot.join("classes.json"),
                &(serde_json::to_string_pretty(self.layout).unwrap_or_default() + "\n"),
            )?;
        }
        if let (Some(scene_camera), Some(scene_gt)) =
            (self.scene_camera.take(), self.scene_gt.take())
        {
            scene_camera.finish()?;
            scene_gt.finish()?;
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
        let parts = self.staging.join(PARTS);
        if parts.exists() {
            std::fs::remove_dir(&parts).map_err(|source| FileError {
                path: parts.clone(),
                source,
            })?;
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
}

fn compact(value: &serde_json::Value) -> String {
    serde_json::to_string(value).unwrap_or_default()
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
