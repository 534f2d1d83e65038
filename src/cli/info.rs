//! `kpa info`: what a sequence folder holds.

use std::fmt::Write as _;
use std::path::PathBuf;

use serde::Serialize;

use crate::io::sequence::{AssociationSummary, OpenOptions, Sequence, Sourced, TrajectorySummary};
use crate::io::sequence_config::Layout;
use crate::io::trajectory_clock::{ClockEstimate, ClockParams, estimate_trajectory_offset};
use crate::model::{Intrinsics, Problem, ReconstructionKind, Severity};

/// Arguments of `kpa info`.
#[derive(Debug, Clone, clap::Args)]
pub struct InfoArgs {
    /// The sequence and its options.
    #[command(flatten)]
    pub sequence: super::SequenceArgs,
    /// Print JSON instead of text.
    #[arg(long)]
    pub json: bool,
    /// Decode every frame (slow) instead of a sample, to find every corrupt image.
    #[arg(long)]
    pub verify: bool,
    /// A folder of class schemas beside the built-in ones and the user's; repeatable.
    #[arg(long = "classes", value_name = "DIR")]
    pub class_folders: Vec<PathBuf>,
}

/// What `kpa info` reports; also its JSON form.
#[derive(Debug, Clone, Serialize)]
pub struct InfoReport {
    /// The folder.
    pub sequence: PathBuf,
    /// Its layout.
    pub layout: Layout,
    /// Number of frames.
    pub frames: usize,
    /// Frames that later steps skip (missing or corrupt images).
    pub unusable_frames: usize,
    /// Width and height, pixels.
    pub resolution_px: [u32; 2],
    /// Raw depth units per metre and where that came from.
    pub depth_units_per_m: Sourced<f64>,
    /// Median depth of sampled frames.
    pub median_depth_m: Option<f64>,
    /// Camera intrinsics and their source.
    pub intrinsics: Sourced<Intrinsics>,
    /// RGB ↔ depth pairing (TUM layout).
    pub association: Option<AssociationSummary>,
    /// Trajectory coverage.
    pub trajectory: Option<TrajectorySummary>,
    /// What the depth images say about the trajectory's clock (timestamped trajectory
    /// files only).
    pub trajectory_clock: Option<ClockEstimate>,
    /// The reconstruction.
    pub reconstruction: Option<ReconstructionReport>,
    /// Everything found wrong or assumed.
    pub problems: Vec<Problem>,
}

/// The reconstruction part of the report.
#[derive(Debug, Clone, Serialize)]
pub struct ReconstructionReport {
    /// The file.
    pub path: PathBuf,
    /// Why this file.
    pub chosen_because: String,
    /// Mesh, surfels, point cloud (`None` when unreadable).
    pub kind: Option<ReconstructionKind>,
    /// Vertex or surfel count.
    pub vertices: usize,
    /// Triangle count.
    pub triangles: usize,
    /// Bounding box minimum, metres, world frame.
    pub bbox_min_m: Option<[f32; 3]>,
    /// Bounding box maximum.
    pub bbox_max_m: Option<[f32; 3]>,
    /// Whether normals were in the file or computed, and how.
    pub normals: Option<crate::model::reconstruction::NormalSource>,
    /// Whether it has colours.
    pub colored: bool,
}

/// Opens the sequence and builds the report.
pub fn report(args: &InfoArgs) -> Result<InfoReport, crate::io::sequence::SequenceError> {
    let options = OpenOptions {
        trajectory: args.sequence.trajectory.clone(),
        ..Default::default()
    };
    let mut sequence = Sequence::open(&args.sequence.sequence, &options)?;
    if args.verify {
        let problems = sequence.verify_frames();
        sequence.problems.extend(problems);
    }
    let chosen_reconstruction = sequence.reconstruction.clone();
    let reconstruction = chosen_reconstruction.as_ref().map(|chosen| {
        let mut report = ReconstructionReport {
            path: chosen.value.clone(),
            chosen_because: chosen.source.clone(),
            kind: None,
            vertices: 0,
            triangles: 0,
            bbox_min_m: None,
            bbox_max_m: None,
            normals: None,
            colored: false,
        };
        match sequence.load_reconstruction() {
            Some(Ok((mesh, problems))) => {
                sequence.problems.extend(problems);
                let bbox = mesh.bounding_box_m();
                report.kind = Some(mesh.kind);
                report.vertices = mesh.positions_m.len();
                report.triangles = mesh.triangles.len();
                report.bbox_min_m = bbox.map(|b| b.0.to_array());
                report.bbox_max_m = bbox.map(|b| b.1.to_array());
                report.normals = Some(mesh.normal_source);
                report.colored = mesh.colors_rgb.is_some();
            }
            Some(Err(e)) => sequence.problems.push(Problem::error(
                Some(chosen.value.clone()),
                None,
                e.to_string(),
            )),
            None => {}
        }
        report
    });
    // A --classes folder that does not read is reported like any other problem; the
    // annotation is then checked against the classes that did.
    let library = super::class_library(&args.class_folders).unwrap_or_else(|error| {
        sequence
            .problems
            .push(Problem::error(None, None, error.to_string()));
        super::class_library(&[])
            .unwrap_or_else(|_| crate::io::class_schema::ClassLibrary::built_in())
    });
    check_annotation(&mut sequence, &library);
    let trajectory_clock = check_trajectory_clock(&mut sequence);
    let k = sequence.intrinsics.value;
    Ok(InfoReport {
        sequence: sequence.root.clone(),
        layout: sequence.layout,
        frames: sequence.frames.len(),
        unusable_frames: sequence
            .frames
            .iter()
            .filter(|f| f.unusable.is_some())
            .count(),
        resolution_px: [k.width_px, k.height_px],
        depth_units_per_m: sequence.depth_units_per_m.clone(),
        median_depth_m: sequence.median_depth_m,
        intrinsics: sequence.intrinsics.clone(),
        association: sequence.association.clone(),
        trajectory: sequence.trajectory.clone(),
        trajectory_clock,
        reconstruction,
        problems: sequence.problems.clone(),
    })
}

/// Estimates the trajectory's clock offset ([`crate::io::trajectory_clock`]) and warns when
/// the depth images fit another offset clearly better than the one in use.
fn check_trajectory_clock(sequence: &mut Sequence) -> Option<ClockEstimate> {
    match estimate_trajectory_offset(sequence, &ClockParams::default()) {
        Ok(estimate) => {
            if let Some(advice) = estimate.as_ref().and_then(ClockEstimate::advice) {
                let path = sequence.trajectory.as_ref().and_then(|t| t.path.clone());
                sequence.problems.push(Problem::warning(path, None, advice));
            }
            estimate
        }
        Err(error) => {
            sequence.problems.push(Problem::warning(
                None,
                None,
                format!("the trajectory's clock was not checked: {error}"),
            ));
            None
        }
    }
}

/// Checks the sequence's `annotation.json` (when there is one): that it reads, and that
/// each object's keypoints match its class's list, as the export will ask.
fn check_annotation(sequence: &mut Sequence, library: &crate::io::class_schema::ClassLibrary) {
    let path = sequence.root.join(crate::io::annotation::ANNOTATION_FILE);
    if !path.exists() {
        sequence.problems.push(Problem::warning(
            Some(path),
            None,
            "no annotation yet: open the sequence in the window to place keypoints",
        ));
        return;
    }
    match crate::io::annotation::read_annotation(&path) {
        // The reader's errors name the file already.
        Err(e) => sequence
            .problems
            .push(Problem::error(None, None, e.to_string())),
        Ok(annotation) => {
            for (error, words) in library.keypoint_problems(&annotation) {
                sequence.problems.push(if error {
                    Problem::error(Some(path.clone()), None, words)
                } else {
                    Problem::warning(Some(path.clone()), None, words)
                });
            }
        }
    }
}

impl InfoReport {
    /// Whether any problem is an error (then `kpa info` exits with status 1).
    #[must_use]
    pub fn has_errors(&self) -> bool {
        self.problems.iter().any(|p| p.severity == Severity::Error)
    }
}

/// The report as text for a terminal.
#[must_use]
pub fn format_text(report: &InfoReport) -> String {
    let mut out = String::new();
    let layout = match report.layout {
        Layout::Tum => "TUM RGB-D lists",
        Layout::Klg => "ElasticFusion .klg log",
        Layout::Frames => "7-Scenes / 3DMatch frame files",
    };
    let _ = writeln!(
        out,
        "sequence        {} ({layout})",
        report.sequence.display()
    );
    let _ = write!(out, "frames          {}", report.frames);
    if report.unusable_frames > 0 {
        let _ = write!(out, " ({} unusable)", report.unusable_frames);
    }
    out.push('\n');
    if let Some(a) = &report.association {
        let _ = writeln!(
            out,
            "association     {} RGB, {} depth images -> {} pairs within {} s",
            a.rgb_images, a.depth_images, a.pairs, a.max_difference_s
        );
    }
    let _ = writeln!(
        out,
        "resolution      {}x{} px",
        report.resolution_px[0], report.resolution_px[1]
    );
    let _ = write!(
        out,
        "depth scale     {} units/m ({})",
        report.depth_units_per_m.value, report.depth_units_per_m.source
    );
    if let Some(median) = report.median_depth_m {
        let _ = write!(out, ", median depth {median:.3} m");
    }
    out.push('\n');
    let k = &report.intrinsics.value;
    let _ = writeln!(
        out,
        "intrinsics      fx {:.3} fy {:.3} cx {:.3} cy {:.3} px ({})",
        k.fx_px, k.fy_px, k.cx_px, k.cy_px, report.intrinsics.source
    );
    match &report.trajectory {
        Some(t) => {
            let _ = writeln!(
                out,
                "trajectory      {}: {} poses, {}/{} frames with a pose, largest gap {:.3} s",
                t.source, t.poses, t.frames_with_pose, t.frames, t.largest_gap_s
            );
        }
        None => out.push_str("trajectory      none\n"),
    }
    if let Some(c) = &report.trajectory_clock {
        let _ = writeln!(
            out,
            "clock           offset in use {:+.1} ms; the depth images fit {:+.1} ms best (depth disagreement between frames {:.1} mm there, {:.1} mm at the offset in use, {} frame pairs)",
            c.offset_in_use_s * 1e3,
            c.best_offset_s * 1e3,
            c.disagreement_at_best_m * 1e3,
            c.disagreement_in_use_m * 1e3,
            c.pairs
        );
    }
    match &report.reconstruction {
        Some(r) => {
            let _ = writeln!(
                out,
                "reconstruction  {} ({})",
                r.path.display(),
                r.chosen_because
            );
            if let Some(kind) = r.kind {
                let kind = match kind {
                    ReconstructionKind::Mesh => {
                        format!("mesh, {} vertices, {} triangles", r.vertices, r.triangles)
                    }
                    ReconstructionKind::Surfels => format!("surfel map, {} surfels", r.vertices),
                    ReconstructionKind::PointCloud => format!("point cloud, {} points", r.vertices),
                };
                let _ = writeln!(out, "                {kind}");
                if let (Some([x0, y0, z0]), Some([x1, y1, z1])) = (r.bbox_min_m, r.bbox_max_m) {
                    let _ = writeln!(
                        out,
                        "                bounding box [{x0:.3}, {y0:.3}, {z0:.3}] .. [{x1:.3}, {y1:.3}, {z1:.3}] m"
                    );
                }
                let normals = match r.normals {
                    Some(crate::model::reconstruction::NormalSource::File) => "from the file",
                    Some(crate::model::reconstruction::NormalSource::ComputedFromFaces) => {
                        "computed from faces"
                    }
                    Some(crate::model::reconstruction::NormalSource::ComputedFromNeighbours) => {
                        "computed from neighbouring points"
                    }
                    None => "none",
                };
                let colours = if r.colored {
                    "with colours"
                } else {
                    "no colours"
                };
                let _ = writeln!(out, "                normals {normals}, {colours}");
            }
        }
        None => out.push_str("reconstruction  none\n"),
    }
    let errors = report
        .problems
        .iter()
        .filter(|p| p.severity == Severity::Error)
        .count();
    let warnings = report.problems.len() - errors;
    let _ = writeln!(out, "problems        {errors} errors, {warnings} warnings");
    for problem in &report.problems {
        let _ = writeln!(out, "  {problem}");
    }
    out
}

/// `kpa info`: prints the report (as JSON with `--json`); fails when it lists an error.
pub fn main(args: &InfoArgs) -> anyhow::Result<std::process::ExitCode> {
    let report = report(args)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", format_text(&report));
    }
    Ok(if report.has_errors() {
        std::process::ExitCode::FAILURE
    } else {
        std::process::ExitCode::SUCCESS
    })
}
