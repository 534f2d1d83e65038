//! Hover hints placed on the side of their widget where they hide nothing the user is
//! looking at: above the toolbars (the status line and the views lie below them), right
//! of the button above the drift plot.

use egui::{RectAlign, Response};

/// Shows `text` above the hovered widget.
#[must_use]
pub fn hint_above(response: Response, text: &str) -> Response {
    hint(response, text, RectAlign::TOP_START)
}

/// Shows `text` right of the hovered widget.
#[must_use]
pub fn hint_right(response: Response, text: &str) -> Response {
    hint(response, text, RectAlign::RIGHT_START)
}

fn hint(response: Response, text: &str, align: RectAlign) -> Response {
    let mut tooltip = egui::Tooltip::for_enabled(&response);
    // The one side only: egui would otherwise flip a hint that does not fit to below.
    tooltip.popup = tooltip
        .popup
        .align(align)
        .align_alternatives(std::slice::from_ref(&align));
    tooltip.show(|ui| {
        ui.set_max_width(ui.spacing().tooltip_width);
        ui.label(text);
    });
    response
}
