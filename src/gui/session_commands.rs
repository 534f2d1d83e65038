//! Commands applied to the open sequence: edits, placements, the frame shown, and the
//! background jobs started and collected.

use std::fmt::Write as _;
use std::path::PathBuf;
use std::sync::Arc;

use crate::export::run::ExportOptions;
use crate::gui::app::MISSED_CLICK;
use crate::gui::command::{Command, Tab};
use crate::gui::jobs::{DriftJob, ExportJob, ReviewJob, TransferJob};
use crate::gui::orbit::OrbitCamera;
use crate::gui::point_fix::PointFix;
use crate::gui::session::Session;
use crate::gui::widgets::WidgetState;
use crate::io::class_schema::ClassLibrary;

#[expect(
    clippy::too_many_lines,
    reason = "One arm per command reads best as one match."
)]
pub(super) fn apply_to_session(
    session: &mut Session,
    library: &ClassLibrary,
    ctx: &egui::Context,
    command: Command,
) -> Option<Tab> {
    let last_frame = session.frame_count().saturating_sub(1);
    match command {
        Command::Undo => {
            session.document.undo();
            session.fix_selection();
        }
        Command::Redo => {
            session.document.redo();
            session.fix_selection();
        }
        Command::SetFrame(frame) => session.frame = frame.min(last_frame),
        Command::NextFrame => session.frame = (session.frame + 1).min(last_frame),
        Command::PreviousFrame => session.frame = session.frame.saturating_sub(1),
        Command::StepFrames(step) => {
            let moved = i64::try_from(session.frame)
                .unwrap_or(i64::MAX)
                .saturating_add(step);
            session.frame = usize::try_from(moved.max(0)).unwrap_or(0).min(last_frame);
        }
        Command::TogglePlay => session.playing = !session.playing,
        Command::SetFrameMethod(method) => session.method = method,
        Command::ResetView => session.scene_view.reset(),
        Command::ViewFromFrameCamera => session.view_from_frame_camera(),
        Command::ShowSkeleton(show) => session.show_skeleton = show,
        Command::ClickMissed => {
            session.click_note = Some(MISSED_CLICK.to_owned());
        }
        Command::SelectObject(object) => session.active_object = Some(object),
        Command::SelectKeypoint { object, keypoint } => {
            session.selected = Some((object, keypoint));
        }
        Command::ArmKeypoint(name) => session.armed = Some(name),
        Command::PlaceKeypoint {
            position_m,
            normal,
            snap,
        } => {
            let position_m = if snap {
                session.snap(position_m)
            } else {
                session.click_note = None;
                position_m
            };
            session.place_keypoint(library, position_m, normal);
        }
        Command::DragKeypoint {
            object,
            keypoint,
            position_m,
            normal,
        } => {
            // Which normal describes the keypoint is decided once, when the drag ends.
            session.dragged = Some((object, keypoint, position_m, normal));
            session.move_dragged(position_m, Some(normal.to_array()));
        }
        Command::EndDrag => {
            if let Some((_, _, position_m, normal)) = session.dragged {
                let normal = session.keypoint_normal(position_m, normal);
                session.move_dragged(position_m, normal);
            }
            session.dragged = None;
            session.document.end_gesture();
        }
        Command::RenameKeypoint {
            object,
            keypoint,
            name,
        } => {
            let annotation = session.document.annotation();
            let target = annotation
                .objects
                .get(object)
                .filter(|o| keypoint < o.keypoints.len())?;
            let taken = target
                .keypoints
                .iter()
                .enumerate()
                .any(|(i, k)| i != keypoint && k.name == name);
            let problem = if name.is_empty() {
                Some("a keypoint needs a name: not renamed".to_owned())
            } else if taken {
                Some(format!(
                    "another keypoint of {} is named {name} already: not renamed",
                    target.instance
                ))
            } else {
                if target.keypoints[keypoint].name != name {
                    session
                        .document
                        .edit(|a| a.objects[object].keypoints[keypoint].name = name);
                }
                None
            };
            session.rename_problem = problem.map(|p| ((object, keypoint), p));
        }
        Command::DeleteSelected => session.delete_selected(),
        Command::RemoveObject(object) => {
            if object < session.document.annotation().objects.len() {
                session.document.edit(|a| {
                    a.objects.remove(object);
                });
                session.fix_selection();
            }
        }
        Command::AddObject {
            class,
            keypoint_names,
        } => {
            session.add_object(&class, keypoint_names);
        }
        Command::SetSkipped { skip, reason } => session.document.edit(|a| {
            a.skip = skip;
            a.skip_reason = reason;
        }),
        Command::SetSkipReason(reason) => session.document.edit(|a| a.skip_reason = reason),
        Command::StartExport {
            method,
            force,
            out,
            anyway,
        } => {
            session.export_warning = None;
            if !anyway && let Some(missing) = missing_keypoints(session, library) {
                session.export_warning = Some(missing);
            } else if session.export.is_none() {
                session.document.save();
                let options = ExportOptions {
                    refine: method,
                    force,
                    out,
                    classes: library.clone(),
                    ..ExportOptions::default()
                };
                session.export_message = None;
                session.export = Some(ExportJob::start(session.root.clone(), options, ctx.clone()));
            }
        }
        Command::DismissExportWarning => session.export_warning = None,
        Command::CancelExport => {
            if let Some(job) = &session.export {
                job.cancel();
            }
        }
        Command::StartDrift => start_drift(session, ctx),
        Command::StartReview(reference) => start_review(session, reference, ctx),
        Command::StartTransfer(source) => {
            if session.transfer.is_none() {
                session.transfer_message = None;
                session.transfer = Some(TransferJob::start(
                    source,
                    Arc::clone(&session.scene.reconstruction),
                    ctx.clone(),
                ));
            }
        }
        Command::UsePlacement(index) => use_placement(session, index),
        Command::StartPointFix => start_point_fix(session),
        Command::AddFixPoint(position_m) => {
            if let Some(fix) = &mut session.point_fix {
                fix.add(true, position_m);
            }
        }
        Command::UndoFixPoint => {
            if let Some(fix) = &mut session.point_fix {
                fix.undo();
            }
        }
        Command::AlignByPoints => align_by_points(session),
        Command::CancelPointFix => session.point_fix = None,
        Command::ShowTransferSurface(show) => session.show_transfer_surface = show,
        Command::OpenReviewFrame { frame, reference } => {
            session.reference_overlay = Some((frame, reference));
            session.frame = frame.min(last_frame);
            return Some(Tab::Frame);
        }
        Command::Open(_)
        | Command::OpenProjectSequence(_)
        | Command::NextUnfinished { .. }
        | Command::ExportAll { .. }
        | Command::DismissExportAll
        | Command::CancelProjectExport
        | Command::CloseProject
        | Command::PickAndOpen
        | Command::ShowOpenPrompt
        | Command::CloseOpenPrompt
        | Command::SaveClass(_)
        | Command::DismissOpenError
        | Command::Reconstruct(_)
        | Command::CancelReconstruct
        | Command::Quit
        | Command::ShowTab(_) => {}
    }
    None
}

/// The objects of a sequence to be labelled that lack keypoints of their class, in words
/// ("crate_1 lacks corner_3, corner_4"), if any.
pub(super) fn missing_keypoints(session: &Session, library: &ClassLibrary) -> Option<String> {
    let annotation = session.document.annotation();
    if annotation.skip {
        return None;
    }
    let lacking: Vec<String> = annotation
        .objects
        .iter()
        .filter_map(|o| {
            let list = crate::model::keypoint_list::KeypointList::of(o, library.get(&o.class));
            (!list.unplaced.is_empty())
                .then(|| format!("{} lacks {}", o.instance, list.unplaced.join(", ")))
        })
        .collect();
    (!lacking.is_empty()).then(|| lacking.join("; "))
}

/// Puts the transfer's object into the annotation at placement `index` (one undo step),
/// replacing an object of that instance only when a transfer put it there.
pub(super) fn use_placement(session: &mut Session, index: usize) {
    let Some(offer) = session.transfer_offer.clone() else {
        return;
    };
    let Some(placement) = offer.transfer.placements.get(index) else {
        return;
    };
    let Some(carried) = crate::transfer::carry::carried_object(
        &offer.object,
        &offer.transfer,
        index,
        &offer.source.display().to_string(),
    ) else {
        return;
    };
    let objects = &session.document.annotation().objects;
    if let Some(existing) = objects.iter().find(|o| o.instance == carried.instance)
        && !existing.extra.contains_key("transfer")
    {
        session.transfer_message = Some(format!(
            "this recording has its own object {:?}: remove it first to bring the other one in",
            carried.instance
        ));
        return;
    }
    let instance = carried.instance.clone();
    session.document.edit(|a| {
        let _ = crate::transfer::carry::add_object(a, carried, true);
    });
    session.active_object = session
        .document
        .annotation()
        .objects
        .iter()
        .position(|o| o.instance == instance);
    session.fix_selection();
    session.transfer_used = Some(index);
    session.transfer_message = Some(format!(
        "{instance}: placement {} of {} in use ({:.0}% of its surface on this one); Undo takes it back",
        index + 1,
        offer.transfer.placements.len(),
        100.0 * placement.fitness
    ));
}

/// Opens the placement by hand: both views framed on the object, this one where the
/// placement in use (else the best) puts it.
pub(super) fn start_point_fix(session: &mut Session) {
    let Some(offer) = session.transfer_offer.clone() else {
        return;
    };
    let here_from_there = offer
        .transfer
        .placements
        .get(session.transfer_used.unwrap_or(0))
        .map_or(glam::DAffine3::IDENTITY, |p| p.scene_from_object);
    if let Some((lo, hi)) = offer
        .source_region
        .bounding_box_m()
        .map(|(lo, hi)| (lo.as_dvec3(), hi.as_dvec3()))
    {
        let corners = (0..8).map(|i| {
            here_from_there.transform_point3(glam::DVec3::new(
                if i & 1 == 0 { lo.x } else { hi.x },
                if i & 2 == 0 { lo.y } else { hi.y },
                if i & 4 == 0 { lo.z } else { hi.z },
            ))
        });
        let (a, b) = corners.fold(
            (glam::DVec3::INFINITY, glam::DVec3::NEG_INFINITY),
            |(a, b), c| (a.min(c), b.max(c)),
        );
        let view = &mut session.scene_view;
        view.camera = OrbitCamera::framing(a, b, view.camera.up);
    }
    session.point_fix = Some(PointFix::new(
        &offer,
        &session.scene_view.camera,
        &here_from_there,
    ));
}

/// Places the transferred object by the clicked pairs (then ICP) as one more placement,
/// and uses it; says why not where the points give none.
pub(super) fn align_by_points(session: &mut Session) {
    let (Some(fix), Some(offer)) = (&mut session.point_fix, session.transfer_offer.clone()) else {
        return;
    };
    let found = crate::transfer::by_points::place_by_points(
        &fix.source,
        &offer.object,
        &session.scene.reconstruction,
        &fix.there_m,
        &fix.here_m,
        &crate::transfer::carry::TransferParams::default(),
    );
    let found = match found {
        Ok(found) => found,
        Err(error) => {
            fix.message = Some(error.to_string());
            return;
        }
    };
    let pairs = fix.pairs();
    let mut extended = (*offer).clone();
    extended.transfer.placements.push(found.placement);
    let index = extended.transfer.placements.len() - 1;
    session.transfer_offer = Some(Arc::new(extended));
    session.point_fix = None;
    use_placement(session, index);
    if session.transfer_used == Some(index)
        && let Some(message) = &mut session.transfer_message
    {
        let _ = write!(
            message,
            " (from your {pairs} point pairs, which agree within {:.0} mm RMS; ICP then moved \
             the keypoints {:.0} mm)",
            1e3 * found.pairs_rms_m,
            1e3 * found.icp_moved_m
        );
    }
}

/// Starts the drift analysis, unless it runs.
pub(super) fn start_drift(session: &mut Session, ctx: &egui::Context) {
    if session.drift.is_none() {
        session.drift = Some(DriftJob::start(
            Arc::clone(&session.sequence),
            session.scene.clone(),
            session.document.revision(),
            ctx.clone(),
        ));
    }
}

/// Starts the review against `reference`, unless one runs.
pub(super) fn start_review(session: &mut Session, reference: PathBuf, ctx: &egui::Context) {
    if session.review.is_none() {
        session.review = Some(ReviewJob::start(
            session.root.clone(),
            reference,
            ctx.clone(),
        ));
    }
}

/// Takes the results of finished jobs.
pub(super) fn poll_jobs(session: &mut Session, widgets: &mut WidgetState) {
    if let Some(result) = session.export.as_ref().and_then(ExportJob::finished) {
        session.export = None;
        if matches!(&result, Ok(summary) if summary.output.is_some()) {
            // Replacing is asked for once: the next export must not overwrite in silence.
            widgets.export_force = false;
        }
        session.export_message = Some(match result {
            Ok(summary) => match (&summary.output, &summary.skipped_because) {
                (_, Some(why)) => format!("not exported: {why}"),
                (Some(out), None) => format!(
                    "labelled {} of {} frames ({} flagged) into {}",
                    summary.labelled,
                    summary.frames,
                    summary.flagged,
                    out.display()
                ),
                (None, None) => "nothing written".to_owned(),
            },
            Err(error) => error,
        });
    }
    if let Some(result) = session.transfer.as_ref().and_then(TransferJob::finished) {
        session.transfer = None;
        match result {
            Ok(offer) => {
                let trusted = offer.transfer.doubt.is_none();
                let doubt = offer.transfer.doubt.as_ref().map(ToString::to_string);
                let found = !offer.transfer.placements.is_empty();
                session.transfer_offer = Some(offer);
                session.transfer_used = None;
                session.point_fix = None;
                if trusted {
                    use_placement(session, 0);
                } else {
                    session.transfer_message = Some(format!(
                        "not trusted: {}{}",
                        doubt.unwrap_or_default(),
                        if found {
                            "; use a placement below and check it, or place it by three points"
                        } else {
                            "; place it by three points"
                        }
                    ));
                }
            }
            Err(error) => session.transfer_message = Some(error),
        }
    }
    if let Some(samples) = session.drift.as_ref().and_then(DriftJob::samples) {
        session.drift = None;
        session.drift_samples = Some(samples);
    }
    if let Some(result) = session.review.as_ref().and_then(ReviewJob::finished) {
        session.review = None;
        match result {
            Ok(review) => {
                widgets.review_class = review.classes.first().map(|c| c.class.clone());
                session.review_result = Some(review);
                session.review_error = None;
            }
            Err(error) => session.review_error = Some(error),
        }
    }
}
