//! The annotator window (eframe/egui on wgpu): a thin shell over the library. Place
//! keypoints on the reconstruction in the 3D view, check them in every frame, skip bad
//! sequences, export and review. Everything it shows comes from the same pipeline as the
//! headless run.

pub mod app;
pub mod class_sketch;
pub mod command;
pub mod dialogs;
pub mod document;
pub mod frame_tab;
pub mod frame_view;
pub mod gpu_scene;
pub mod hint;
pub mod jobs;
pub mod menu_bar;
pub mod open_prompt;
pub mod orbit;
pub mod path_field;
pub mod picking;
pub mod point_fix;
pub mod project_memory;
pub mod project_panel;
pub mod recent;
pub mod review_tab;
pub mod scene_tab;
pub mod scene_view;
pub mod screenshot;
pub mod session;
mod session_commands;
pub mod shading;
pub mod side_panel;
mod welcome;
pub mod widgets;

use std::path::Path;

/// Opens the window, with `sequence` open if given, and returns when it closes. With
/// `screenshot`, shows that tab, saves a PNG of the window once it is ready and closes.
/// `class_folders` (`--classes`) add class schemas to the built-in and the user's.
pub fn run(
    sequence: Option<&Path>,
    screenshot: Option<screenshot::ScreenshotPlan>,
    class_folders: &[std::path::PathBuf],
) -> anyhow::Result<()> {
    // A folder given that does not read is refused before the window opens.
    for folder in class_folders {
        crate::io::class_schema::ClassLibrary::default().add_folder(folder)?;
    }
    let class_folders = class_folders.to_vec();
    let options = eframe::NativeOptions {
        viewport: egui::ViewportBuilder::default()
            .with_title("kpa")
            .with_inner_size([1400.0, 900.0])
            .with_drag_and_drop(true),
        ..eframe::NativeOptions::default()
    };
    let sequence = sequence.map(Path::to_path_buf);
    eframe::run_native(
        "kpa",
        options,
        Box::new(move |cc| {
            let mut app = app::KpaApp::new(
                &cc.egui_ctx,
                None,
                crate::io::settings::config_dir().as_deref(),
            );
            // The classes first: the sequence's keypoint lists are made with them.
            app.add_class_folders(&class_folders)?;
            match &sequence {
                Some(sequence) => app.open(&cc.egui_ctx, sequence),
                // `kpa` alone goes on with the project it closed with.
                None => app.restore_project(&cc.egui_ctx),
            }
            app.screenshot = screenshot;
            Ok(Box::new(app))
        }),
    )
    .map_err(|e| anyhow::anyhow!("the window could not be opened: {e}"))
}
