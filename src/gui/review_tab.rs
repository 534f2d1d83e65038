//! The review tab: kpa's labels against a reference file, per class and method, with a
//! histogram of distances and the worst frames.

use std::path::PathBuf;

use egui::{Color32, RichText};

use crate::gui::command::{Command, Commands};
use crate::gui::dialogs::PathKind;
use crate::gui::frame_view::NamedPixels;
use crate::gui::path_field::{expand_home, path_field};
use crate::gui::session::Session;
use crate::gui::widgets::WidgetState;
use crate::refine::RefineMethod;

/// The reference file's field.
const REFERENCE_LABEL: &str = "reference (COCO keypoints)";
/// What the reference file is.
const REFERENCE_KIND: PathKind = PathKind::File("COCO JSON", &["json"]);

/// The table of statistics: its header stays in place while the rows scroll under it.
fn review_table(ui: &mut egui::Ui, review: &crate::review::Review) {
    let headers = crate::review::TABLE_HEADERS.map(str::to_owned);
    let rows: Vec<[String; 8]> = crate::review::table_rows(review)
        .iter()
        .map(crate::review::TableRow::cells)
        .collect();
    // One width per column, the widest of its header and cells, for both parts.
    let font = egui::TextStyle::Body.resolve(ui.style());
    let gap = 2.0 * ui.spacing().item_spacing.x;
    let widths: Vec<f32> = (0..headers.len())
        .map(|column| {
            std::iter::once(&headers[column])
                .chain(rows.iter().map(|row| &row[column]))
                .map(|text| {
                    ui.painter()
                        .layout_no_wrap(text.clone(), font.clone(), Color32::WHITE)
                        .size()
                        .x
                })
                .fold(0.0, f32::max)
                + gap
        })
        .collect();
    let row_ui = |ui: &mut egui::Ui, cells: &[String], header: bool| {
        ui.horizontal(|ui| {
            for (cell, &width) in cells.iter().zip(&widths) {
                let size = egui::vec2(width, ui.spacing().interact_size.y);
                ui.allocate_ui_with_layout(
                    size,
                    egui::Layout::left_to_right(egui::Align::Center),
                    |ui| {
                        ui.set_min_width(width);
                        if header {
                            ui.strong(cell);
                        } else {
                            ui.label(cell);
                        }
                    },
                );
            }
        })
        .response
    };
    row_ui(ui, &headers, true);
    egui::ScrollArea::vertical()
        .max_height(ui.available_height() * 0.45)
        .id_salt("review-table")
        .show(ui, |ui| {
            for (i, row) in rows.iter().enumerate() {
                let stripe = ui.painter().add(egui::Shape::Noop);
                let response = row_ui(ui, row, false);
                if i % 2 == 1 {
                    ui.painter().set(
                        stripe,
                        egui::Shape::rect_filled(response.rect, 0.0, ui.visuals().faint_bg_color),
                    );
                }
            }
        });
}

/// Draws the review tab: the reference file, the tables, the histogram and the worst
/// frames (a click opens one in the frame view).
pub fn review_tab_ui(
    ui: &mut egui::Ui,
    session: &Session,
    widgets: &mut WidgetState,
    commands: &mut Commands,
) {
    path_field(
        ui,
        REFERENCE_LABEL,
        &mut widgets.review_reference_text,
        REFERENCE_KIND,
        360.0,
    );
    widgets.no_dialog_note(ui, REFERENCE_LABEL);
    ui.horizontal(|ui| {
        if ui.button("Browse...").clicked()
            && let Some(file) = widgets.browse(
                REFERENCE_LABEL,
                REFERENCE_KIND,
                "Manual labels to review against",
            )
        {
            widgets.review_reference_text = file.display().to_string();
        }
        let ready = session.review.is_none() && !widgets.review_reference_text.trim().is_empty();
        if ui
            .add_enabled(ready, egui::Button::new("Run review"))
            .clicked()
        {
            commands.push(Command::StartReview(PathBuf::from(expand_home(
                widgets.review_reference_text.trim(),
            ))));
        }
        if session.review.is_some() {
            ui.spinner();
        }
    });
    if let Some(error) = &session.review_error {
        ui.label(RichText::new(error).color(Color32::RED));
    }
    let Some(review) = session.review_result.clone() else {
        return;
    };
    ui.label(format!(
        "{} images matched, {} not{}",
        review.matched_images,
        review.unmatched_images,
        review
            .annotation_minutes
            .map(|m| format!(" · {m:.1} active minutes of annotation"))
            .unwrap_or_default()
    ));
    review_table(ui, &review);
    ui.columns(2, |columns| {
        let ui = &mut columns[0];
        ui.horizontal(|ui| {
            ui.label("histogram of");
            egui::ComboBox::new("review-class", "class")
                .selected_text(widgets.review_class.clone().unwrap_or_default())
                .show_ui(ui, |ui| {
                    for c in &review.classes {
                        ui.selectable_value(
                            &mut widgets.review_class,
                            Some(c.class.clone()),
                            &c.class,
                        );
                    }
                });
        });
        if let Some(class) = &widgets.review_class {
            let mut charts = Vec::new();
            for (method, color) in [
                (RefineMethod::None, Color32::from_rgb(150, 150, 150)),
                (RefineMethod::Icp, Color32::from_rgb(60, 200, 120)),
            ] {
                if let Some(distances) = review.distances.get(&(class.clone(), method)) {
                    charts.push(
                        egui_plot::BarChart::new(method.name(), histogram_bars(distances))
                            .color(color),
                    );
                }
            }
            egui_plot::Plot::new("review-histogram")
                .height(ui.available_height().max(120.0))
                .legend(egui_plot::Legend::default())
                .x_axis_label("distance to reference, px")
                .show(ui, |plot| {
                    for chart in charts {
                        plot.bar_chart(chart);
                    }
                });
        }
        let ui = &mut columns[1];
        ui.strong("worst frames (ICP)");
        for frame in &review.worst_frames {
            if ui
                .button(format!(
                    "frame {}: {:.1} px mean",
                    frame.frame, frame.mean_distance_px
                ))
                .clicked()
            {
                commands.push(Command::OpenReviewFrame {
                    frame: frame.frame,
                    reference: named_reference(frame),
                });
            }
        }
    });
}

/// The reference's labelled keypoints of a compared frame, with their names.
#[must_use]
pub fn named_reference(frame: &crate::review::FrameComparison) -> NamedPixels {
    frame
        .reference
        .iter()
        .enumerate()
        .filter_map(|(i, pixel)| {
            let name = frame
                .keypoint_names
                .get(i)
                .cloned()
                .unwrap_or_else(|| format!("keypoint {}", i + 1));
            Some((name, (*pixel)?))
        })
        .collect()
}

/// Bars of 1-pixel bins up to the 99th percentile.
fn histogram_bars(distances: &[f64]) -> Vec<egui_plot::Bar> {
    if distances.is_empty() {
        return Vec::new();
    }
    let mut sorted = distances.to_vec();
    sorted.sort_by(f64::total_cmp);
    let top = sorted[(sorted.len() * 99 / 100).min(sorted.len() - 1)].max(1.0);
    let bin = (top / 30.0).max(0.25);
    let bins = (top / bin).ceil() as usize + 1;
    let mut counts = vec![0usize; bins];
    for d in distances {
        counts[((d / bin) as usize).min(bins - 1)] += 1;
    }
    counts
        .iter()
        .enumerate()
        .map(|(i, &c)| egui_plot::Bar::new((i as f64 + 0.5) * bin, c as f64).width(bin * 0.9))
        .collect()
}
