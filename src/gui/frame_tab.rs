//! The frame view tab: one recorded frame with its labels (keypoints coloured by
//! visibility reason, refinement arrows, the object box), the reconstruction rendered at
//! the frame's pose, the measured depth, and the drift analysis plot.

use egui::{Color32, RichText};

use crate::gui::command::{Command, Commands};
use crate::gui::frame_view::{ImageToScreen, OverlayCounts, paint_image, paint_overlay};
use crate::gui::session::Session;
use crate::gui::side_panel::method_combo;

/// Draws the tab. The session is mutable for the frame shown and its textures; every
/// action goes to `commands`.
pub fn frame_tab_ui(
    ui: &mut egui::Ui,
    session: &mut Session,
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
        if show_timings {
            ui.label(format!("({:.0} ms)", prepared.prepare_ms));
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

fn frame_controls(ui: &mut egui::Ui, session: &Session, commands: &mut Commands) {
    let last = session.frame_count().saturating_sub(1);
    ui.horizontal(|ui| {
        if ui
            .button("Previous")
            .on_hover_text("previous frame (Left arrow)")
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
        if ui
            .button("Next")
            .on_hover_text("next frame (Right arrow)")
            .clicked()
        {
            commands.push(Command::NextFrame);
        }
        let play = if session.playing { "Pause" } else { "Play" };
        if ui.button(play).on_hover_text("Space").clicked() {
            commands.push(Command::TogglePlay);
        }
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
            if ui
                .button(label)
                .on_hover_text("runs ICP on every frame: fitness and correction size per frame")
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
    let fitness: Vec<[f64; 2]> = samples
        .iter()
        .map(|s| [s.frame as f64, s.fitness])
        .collect();
    let max_mm = samples.iter().map(|s| s.correction_mm).fold(1.0, f64::max);
    let correction: Vec<[f64; 2]> = samples
        .iter()
        .map(|s| [s.frame as f64, s.correction_mm / max_mm])
        .collect();
    let flagged: Vec<[f64; 2]> = samples
        .iter()
        .filter(|s| s.flagged)
        .map(|s| [s.frame as f64, 0.0])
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
            plot.line(egui_plot::Line::new(
                "ICP fitness",
                egui_plot::PlotPoints::new(fitness),
            ));
            plot.line(egui_plot::Line::new(
                format!("correction (1 = {max_mm:.1} mm)"),
                egui_plot::PlotPoints::new(correction),
            ));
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
