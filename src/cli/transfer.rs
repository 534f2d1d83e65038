//! `kpa transfer`: carry an annotated object's keypoints to other recordings of it.

use std::path::{Path, PathBuf};

use anyhow::{Context as _, bail};
use serde::Serialize;

use crate::io::annotation::{ANNOTATION_FILE, read_annotation, write_annotation};
use crate::io::sequence::{OpenOptions, Sequence};
use crate::model::Reconstruction;
use crate::model::annotation::{AnnotatedObject, Annotation};
use crate::transfer::carry::{TransferParams, add_object, carried_object, find_object};

/// Arguments of `kpa transfer`.
#[derive(Debug, Clone, clap::Args)]
pub struct TransferArgs {
    /// The annotated sequence to carry the keypoints from.
    #[arg(long, value_name = "SEQ")]
    pub from: PathBuf,
    /// The object to carry (its instance name), when that annotation has several.
    #[arg(long, value_name = "NAME")]
    pub instance: Option<String>,
    /// Sequences of the same object to carry them to.
    #[arg(long, num_args = 1.., required = true, value_name = "SEQ")]
    pub to: Vec<PathBuf>,
    /// Replace an object of the same instance in a target's annotation.
    #[arg(long)]
    pub force: bool,
    /// Also write placements that are not trusted (their `transfer` field says so and
    /// why), to check them in the window.
    #[arg(long)]
    pub write_unsure: bool,
    /// Print the outcomes as JSON.
    #[arg(long)]
    pub json: bool,
}

/// What happened to one target sequence.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TransferOutcome {
    /// The target sequence.
    pub sequence: PathBuf,
    /// Whether the best placement is trusted.
    pub confident: bool,
    /// Why not, when not.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub doubt: Option<String>,
    /// The best placement's share of the object's surface on the target's.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fitness: Option<f64>,
    /// The best placement's RMS surface distance, metres.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub inlier_rmse_m: Option<f64>,
    /// Distinct placements found.
    pub placements: usize,
    /// The annotation written, if one was.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub written: Option<PathBuf>,
    /// Why the sequence could not be handled, if it could not.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// Seconds the registration took.
    pub seconds: f64,
}

impl TransferOutcome {
    /// One line for the terminal.
    #[must_use]
    pub fn line(&self) -> String {
        let name = self.sequence.display();
        if let Some(error) = &self.error {
            return format!("{name}: error: {error}");
        }
        let fit = match (self.fitness, self.inlier_rmse_m) {
            (Some(f), Some(r)) => format!(
                "{:.0}% of the surface on the scene's, {:.1} mm RMS, {} placement(s), {:.1} s",
                100.0 * f,
                1e3 * r,
                self.placements,
                self.seconds
            ),
            _ => format!("{:.1} s", self.seconds),
        };
        let written = self.written.as_ref().map_or_else(
            || "nothing written (--write-unsure writes it for a look)".to_owned(),
            |p| format!("wrote {}", p.display()),
        );
        match &self.doubt {
            None => format!("{name}: confident ({fit}); {written}"),
            Some(doubt) => format!("{name}: NOT confident: {doubt} ({fit}); {written}"),
        }
    }
}

/// The sequence's reconstruction, or an error naming the folder.
fn open_reconstruction(root: &Path) -> anyhow::Result<Reconstruction> {
    let sequence = Sequence::open(root, &OpenOptions::default())
        .with_context(|| format!("cannot open {}", root.display()))?;
    let Some(loaded) = sequence.load_reconstruction() else {
        bail!("{}: no reconstruction found", root.display());
    };
    Ok(loaded?.0)
}

/// The object to carry: the named one, or the only one.
fn chosen_object(
    annotation: &Annotation,
    path: &Path,
    instance: Option<&str>,
) -> anyhow::Result<AnnotatedObject> {
    let names: Vec<&str> = annotation
        .objects
        .iter()
        .map(|o| o.instance.as_str())
        .collect();
    let found = match instance {
        Some(name) => annotation.objects.iter().find(|o| o.instance == name),
        None if annotation.objects.len() == 1 => annotation.objects.first(),
        None if annotation.objects.is_empty() => {
            bail!("{}: no annotated object to carry", path.display())
        }
        None => bail!(
            "{}: {} objects ({}); choose one with --instance",
            path.display(),
            names.len(),
            names.join(", ")
        ),
    };
    found.cloned().with_context(|| {
        format!(
            "{}: no object {:?} (objects: {})",
            path.display(),
            instance.unwrap_or_default(),
            names.join(", ")
        )
    })
}

/// The object to carry from the sequence at `root` (the named instance, or its only
/// object) and that sequence's reconstruction.
pub fn load_source(
    root: &Path,
    instance: Option<&str>,
) -> anyhow::Result<(AnnotatedObject, Reconstruction)> {
    let path = root.join(ANNOTATION_FILE);
    let annotation = read_annotation(&path)?;
    let object = chosen_object(&annotation, &path, instance)?;
    Ok((object, open_reconstruction(root)?))
}

/// Runs the command: one outcome per target, in order.
pub fn run(args: &TransferArgs) -> anyhow::Result<Vec<TransferOutcome>> {
    let (object, from) = load_source(&args.from, args.instance.as_deref())?;
    let params = TransferParams::default();
    Ok(args
        .to
        .iter()
        .map(|target| {
            let started = std::time::Instant::now();
            let mut outcome = TransferOutcome {
                sequence: target.clone(),
                confident: false,
                doubt: None,
                fitness: None,
                inlier_rmse_m: None,
                placements: 0,
                written: None,
                error: None,
                seconds: 0.0,
            };
            if let Err(e) = carry_to(
                target,
                &from,
                &object,
                &args.from,
                args,
                &params,
                &mut outcome,
            ) {
                outcome.error = Some(format!("{e:#}"));
            }
            outcome.seconds = started.elapsed().as_secs_f64();
            outcome
        })
        .collect())
}

/// Registers `object` into `target`'s reconstruction and writes its annotation when the
/// placement is trusted (or `--write-unsure`).
fn carry_to(
    target: &Path,
    from: &Reconstruction,
    object: &AnnotatedObject,
    from_root: &Path,
    args: &TransferArgs,
    params: &TransferParams,
    outcome: &mut TransferOutcome,
) -> anyhow::Result<()> {
    let scene = open_reconstruction(target)?;
    let transfer = find_object(from, object, &scene, params)?;
    outcome.placements = transfer.placements.len();
    outcome.confident = transfer.doubt.is_none();
    outcome.doubt = transfer.doubt.as_ref().map(ToString::to_string);
    let Some(best) = transfer.best() else {
        return Ok(());
    };
    let Some(carried) = carried_object(object, &transfer, 0, &from_root.display().to_string())
    else {
        return Ok(());
    };
    outcome.fitness = Some(best.fitness);
    outcome.inlier_rmse_m = Some(best.inlier_rmse_m);
    if !outcome.confident && !args.write_unsure {
        return Ok(());
    }
    let path = target.join(ANNOTATION_FILE);
    // An annotation that cannot be read is someone's work: never replaced.
    let mut annotation = if path.exists() {
        read_annotation(&path)?
    } else {
        Annotation::default()
    };
    add_object(&mut annotation, carried, args.force)
        .map_err(|why| anyhow::anyhow!("{}: {why}", path.display()))?;
    write_annotation(&path, &annotation)?;
    outcome.written = Some(path);
    Ok(())
}

/// `kpa transfer`: carries the object and prints one line per target (JSON with
/// `--json`); fails when a target could not be read or written.
pub fn main(args: &TransferArgs) -> anyhow::Result<std::process::ExitCode> {
    let outcomes = run(args)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&outcomes)?);
    } else {
        for outcome in &outcomes {
            println!("{}", outcome.line());
        }
        let unsure = outcomes.iter().filter(|o| !o.confident).count();
        if unsure > 0 {
            println!(
                "{unsure} of {} need a look: open them in the window",
                outcomes.len()
            );
        }
    }
    Ok(if outcomes.iter().any(|o| o.error.is_some()) {
        std::process::ExitCode::FAILURE
    } else {
        std::process::ExitCode::SUCCESS
    })
}
