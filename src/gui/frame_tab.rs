//! The frame view tab: one recorded frame with its labels (keypoints coloured by
//! visibility reason, refinement arrows, the object box), the reconstruction rendered at
//! the frame's pose, the measured depth, and the drift analysis plot.

use egui::{Color32, RichText};

use crate::gui::command::{Command, Commands};
use crate::gui::frame_view::{ImageToScreen, OverlayCounts, paint_image, paint_overlay};
use crate::gui::hint::{hint_above, hint_right};
use crate::gui::jobs::DriftSample;
use crate::gui::session::Session;
use crate::gui::side_panel::method_combo;
use crate::io::class_schema::ClassLibrary;

/// Draws the tab. The session is mutable for the frame shown and its textures; every
/// action goes to `commands`.
pub fn frame_tab_ui(
    ui: &mut egui::Ui,
    session: &mut Session,
    library: &ClassLibrary,
    show_timings: bool,
    commands: &mut Commands,
) {
    frame_controls(ui, session, commands);
    session.request_frame();
    if let Some(prepared) = session.frame_worker.take() {
        let ctx = ui.ctx();
        set_texture(
            ctx,
            &mut session.textures.rgb,
            "kpa-rgb",
            prepared.rgb.clone(),
        );
        set_texture(
            ctx,
            &mut session.textures.rendered,
            "kpa-rendered",
            prepared.rendered.clone(),
        );
        set_texture(
            ctx,
            &mut session.textures.depth,
            "kpa-depth",
            prepared.depth.clone(),
        );
        session.prepared = Some(prepared);
    }
    let Some(prepared) = &session.prepared else {
        ui.spinner();
        return;
    };
    let counts = OverlayCounts::of(&prepared.objects);
    ui.horizontal(|ui| {
        ui.label(format!("frame {}: {}", prepared.frame, counts.describe()));
        // The recording's own name for the frame (7-Scenes and TUM frames are files).
        if let Some(name) = frame_file_name(&session.sequence, prepared.frame) {
            ui.weak(name);
        }
        if show_timings {
            ui.label(format!(
                "(prepared in {:.0} ms{})",
                prepared.prepare_ms,
                session
                    .frame_interval_ms
                    .map(|ms| format!(", frame {ms:.0} ms"))
                    .unwrap_or_default()
            ));
        }
    });
    for object in &prepared.objects {
        if !object.flags.is_empty() {
            ui.label(
                RichText::new(format!(
                    "{}: {}",
                    object.refined.instance,
                    object
                        .flags
                        .iter()
                        .map(ToString::to_string)
                        .collect::<Vec<_>>()
                        .join("; ")
                ))
                .color(Color32::from_rgb(255, 170, 60)),
            );
        }
    }
    if let Some(problem) = &prepared.problem {
        ui.label(RichText::new(problem).color(Color32::from_rgb(255, 170, 60)));
    }
    let plot_height = 150.0;
    let available = ui.available_rect_before_wrap();
    let images = egui::Rect::from_min_max(
        available.min,
        egui::pos2(available.max.x, available.max.y - plot_height),
    );
    let (left, right) = images.split_left_right_at_fraction(0.62);
    let (right_top, right_bottom) = right.split_top_bottom_at_fraction(0.5);
    let painter = ui.painter_at(images);
    if let Some(texture) = &session.textures.rgb {
        let shown = paint_image(&painter, texture, left.shrink(4.0));
        let reference = session
            .reference_overlay
            .as_ref()
            .filter(|(f, _)| *f == prepared.frame)
            .map(|(_, r)| r.as_slice())
            .unwrap_or_default();
        paint_overlay(
            &painter,
            ImageToScreen {
                shown,
                size_px: texture.size_vec2(),
            },
            &prepared.objects,
            reference,
            session.show_skeleton.then_some(library),
        );
    }
    for (texture, rect, caption) in [
        (
            &session.textures.rendered,
            right_top,
            "reconstruction at this pose",
        ),
        (&session.textures.depth, right_bottom, "measured depth"),
    ] {
        if let Some(texture) = texture {
            let shown = paint_image(&painter, texture, rect.shrink(4.0));
            painter.text(
                shown.left_top() + egui::vec2(4.0, 4.0),
                egui::Align2::LEFT_TOP,
                caption,
                egui::FontId::proportional(12.0),
                Color32::WHITE,
            );
        }
    }
    ui.allocate_rect(images, egui::Sense::hover());
    drift_plot(ui, session, commands);
}

fn set_texture(
    ctx: &egui::Context,
    slot: &mut Option<egui::TextureHandle>,
    name: &str,
    image: Option<egui::ColorImage>,
) {
    match (image, slot.as_mut()) {
        (Some(image), Some(texture)) => texture.set(image, egui::TextureOptions::LINEAR),
        (Some(image), None) => {
            *slot = Some(ctx.load_texture(name, image, egui::TextureOptions::LINEAR));
        }
        (None, _) => *slot = None,
    }
}

/// The file name of frame `frame`'s colour image (else its depth image), if it is a file.
fn frame_file_name(sequence: &crate::io::sequence::Sequence, frame: usize) -> Option<String> {
    let frame = sequence.frames.get(frame)?;
    [frame.rgb.as_ref(), Some(&frame.depth)]
        .into_iter()
        .flatten()
        .find_map(|source| match source {
            crate::io::sequence::ImageSource::File(path) => {
                Some(path.file_name()?.to_string_lossy().into_owned())
            }
            crate::io::sequence::ImageSource::Klg(_) => None,
        })
}

fn frame_controls(ui: &mut egui::Ui, session: &Session, commands: &mut Commands) {
    let last = session.frame_count().saturating_sub(1);
    ui.horizontal(|ui| {
        if hint_above(
            ui.button("Previous"),
            "previous frame (Left arrow; Shift+Left or Page Up: 10 back)",
        )
        .clicked()
        {
            commands.push(Command::PreviousFrame);
        }
        let mut frame = session.frame;
        if ui
            .add(egui::Slider::new(&mut frame, 0..=last).text("frame"))
            .changed()
        {
            commands.push(Command::SetFrame(frame));
        }
        if hint_above(
            ui.button("Next"),
            "next frame (Right arrow; Shift+Right or Page Down: 10 on)",
        )
        .clicked()
        {
            commands.push(Command::NextFrame);
        }
        let play = if session.playing { "Pause" } else { "Play" };
        if hint_above(ui.button(play), "Space").clicked() {
            commands.push(Command::TogglePlay);
        }
        crate::gui::scene_tab::skeleton_toggle(ui, session, commands);
        let mut method = session.method;
        method_combo(ui, "frame-method", &mut method);
        if method != session.method {
            commands.push(Command::SetFrameMethod(method));
        }
    });
}

fn drift_plot(ui: &mut egui::Ui, session: &Session, commands: &mut Commands) {
    ui.horizontal(|ui| {
        if let Some(job) = &session.drift {
            ui.add(
                egui::ProgressBar::new(job.fraction())
                    .desired_width(200.0)
                    .text("analysing drift"),
            );
        } else {
            let label = if session.drift_samples.is_some() {
                "Analyse drift again"
            } else {
                "Analyse drift"
            };
            if hint_right(
                ui.button(label),
                "runs ICP on every frame: fitness and correction size per frame",
            )
            .clicked()
            {
                commands.push(Command::StartDrift);
            }
        }
        if session.drift_samples.as_ref().is_some() {
            ui.label("click the plot to open a frame");
        }
    });
    let Some(samples) = &session.drift_samples else {
        return;
    };
    let fitness = runs(samples, |s| s.fitness);
    let max_mm = samples
        .iter()
        .filter_map(|s| s.correction_mm)
        .fold(1.0, f64::max);
    let correction = runs(samples, |s| s.correction_mm.map(|mm| mm / max_mm));
    // Flagged frames kept their pose: a mark above the curves, not a value of 0.
    let flagged: Vec<[f64; 2]> = samples
        .iter()
        .filter(|s| s.flagged)
        .map(|s| [s.frame as f64, FLAGGED_MARK_Y])
        .collect();
    let current = session.frame as f64;
    let response = egui_plot::Plot::new("drift")
        .height(ui.available_height().max(80.0))
        .include_y(0.0)
        .include_y(1.05)
        .legend(egui_plot::Legend::default())
        .allow_drag(false)
        .allow_zoom(false)
        .allow_scroll(false)
        .show(ui, |plot| {
            // One line per run of frames with a value (items of one name share the
            // legend entry): a gap where a frame has none.
            for run in fitness {
                plot.line(egui_plot::Line::new(
                    "ICP fitness",
                    egui_plot::PlotPoints::new(run),
                ));
            }
            for run in correction {
                plot.line(egui_plot::Line::new(
                    format!("correction (1 = {max_mm:.1} mm)"),
                    egui_plot::PlotPoints::new(run),
                ));
            }
            plot.points(
                egui_plot::Points::new("flagged", egui_plot::PlotPoints::new(flagged))
                    .radius(3.0)
                    .color(Color32::from_rgb(255, 120, 40)),
            );
            plot.vline(egui_plot::VLine::new("frame", current));
            plot.pointer_coordinate()
        });
    if response.response.clicked()
        && let Some(point) = response.inner
    {
        commands.push(Command::SetFrame(point.x.round().max(0.0) as usize));
    }
}

/// Height of the marks of flagged frames in the drift plot (above the curves' 0..1).
const FLAGGED_MARK_Y: f64 = 1.03;

/// The runs of consecutive samples that have a value, as plot points (frame, value): a
/// frame without one (no ICP answer, or a flagged correction) ends a run.
fn runs(
    samples: &[DriftSample],
    value: impl Fn(&DriftSample) -> Option<f64>,
) -> Vec<Vec<[f64; 2]>> {
    let mut runs: Vec<Vec<[f64; 2]>> = Vec::new();
    let mut previous_frame: Option<usize> = None;
    for sample in samples {
        match value(sample) {
            Some(v) => {
                let continues = previous_frame.is_some_and(|f| f + 1 == sample.frame);
                if !continues {
                    runs.push(Vec::new());
                }
                if let Some(run) = runs.last_mut() {
                    run.push([sample.frame as f64, v]);
                }
                previous_frame = Some(sample.frame);
            }
            None => previous_frame = None,
        }
    }
    runs
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(frame: usize, correction_mm: Option<f64>) -> DriftSample {
        DriftSample {
            frame,
            fitness: correction_mm.map(|_| 0.8),
            correction_mm,
            flagged: correction_mm.is_none(),
        }
    }

    #[test]
    fn frames_without_a_value_break_the_curve_instead_of_reading_as_zero() {
        let samples = [
            sample(0, Some(2.0)),
            sample(1, Some(3.0)),
            sample(2, None),
            sample(3, Some(4.0)),
            sample(5, Some(1.0)),
        ];
        let runs = runs(&samples, |s| s.correction_mm);
        assert_eq!(
            runs,
            vec![
                vec![[0.0, 2.0], [1.0, 3.0]],
                vec![[3.0, 4.0]],
                vec![[5.0, 1.0]],
            ]
        );
        assert!(runs.iter().flatten().all(|p| p[1] > 0.0));
    }
}
