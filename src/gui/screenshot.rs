//! Documentation screenshots: the window's pixels saved once a tab's view is ready.

use std::path::PathBuf;
use std::sync::Arc;

use crate::gui::command::Tab;
use crate::gui::session::Session;
use crate::gui::session_commands::{start_drift, start_review};
use crate::gui::widgets::WidgetState;

/// Take a screenshot of the window once the sequence is open and its views are ready,
/// save it and close (for documentation, under Xvfb).
#[derive(Debug, Clone)]
pub struct ScreenshotPlan {
    /// PNG to write.
    pub path: PathBuf,
    /// Tab to show.
    pub tab: Tab,
    /// Frames drawn with everything ready, before the shot.
    settled_frames: u32,
    requested: bool,
    done: Arc<std::sync::atomic::AtomicBool>,
}

impl ScreenshotPlan {
    /// A plan to shoot `tab` into `path`.
    #[must_use]
    pub fn new(path: PathBuf, tab: Tab) -> Self {
        Self {
            path,
            tab,
            settled_frames: 0,
            requested: false,
            done: Arc::default(),
        }
    }
}

/// Shows the plan's tab with its background work done, then saves the window's pixels
/// and closes.
pub(super) fn take_screenshot(
    ctx: &egui::Context,
    plan: &mut ScreenshotPlan,
    session: &mut Session,
    widgets: &WidgetState,
    tab: &mut Tab,
) {
    *tab = plan.tab;
    if plan.tab == Tab::Frame && session.drift_samples.is_none() {
        start_drift(session, ctx);
    }
    if plan.tab == Tab::Review && session.review_result.is_none() && session.review_error.is_none()
    {
        start_review(
            session,
            PathBuf::from(widgets.review_reference_text.trim()),
            ctx,
        );
    }
    let ready = session.picker.get().is_some()
        && match plan.tab {
            Tab::Scene => true,
            Tab::Frame => session.prepared.is_some() && session.drift_samples.is_some(),
            Tab::Review => session.review_result.is_some() || session.review_error.is_some(),
        };
    if ready {
        plan.settled_frames += 1;
    }
    ctx.request_repaint();
    if plan.settled_frames > 10 && !plan.requested {
        plan.requested = true;
        let path = plan.path.clone();
        let done = Arc::clone(&plan.done);
        let repaint = ctx.clone();
        ctx.request_screenshot(move |image| {
            let [w, h] = image.size;
            let rgba: Vec<u8> = image
                .pixels
                .iter()
                .flat_map(egui::Color32::to_array)
                .collect();
            match image::RgbaImage::from_raw(w as u32, h as u32, rgba).map(|img| img.save(&path)) {
                Some(Ok(())) => eprintln!("screenshot written to {}", path.display()),
                _ => eprintln!("{}: the screenshot could not be written", path.display()),
            }
            done.store(true, std::sync::atomic::Ordering::Relaxed);
            repaint.request_repaint();
        });
    }
    if plan.done.load(std::sync::atomic::Ordering::Relaxed) {
        ctx.send_viewport_cmd(egui::ViewportCommand::Close);
    }
}
