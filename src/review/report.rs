//! The review's files: tables (Markdown, CSV, JSON), a histogram of the distances per
//! class (one bar colour per method), tiles of the worst frames (the RGB frame and the
//! reconstruction rendered at its pose, with the reference in green, the projection in
//! red and ICP's labels in blue, lines joining each to the reference), and one
//! self-contained HTML report that embeds them all.

use std::fmt::Write as _;
use std::path::Path;

use crate::geometry::render::{PixelWindow, RenderOutputs, render};
use crate::io::sequence::OpenOptions;
use crate::model::RgbImage;
use crate::pipeline::{PipelineParams, open_for_labelling};
use crate::refine::RefineMethod;
use crate::review::draw::{self, colors};
use crate::review::{Review, to_csv, to_markdown};

/// Writing the report failed.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct ReportError(String);

fn png_bytes(image: &RgbImage) -> Result<Vec<u8>, ReportError> {
    let buffer = image::RgbImage::from_raw(image.width_px, image.height_px, image.rgb.clone())
        .ok_or_else(|| ReportError("image buffer does not match its size".to_owned()))?;
    let mut bytes = Vec::new();
    buffer
        .write_to(
            &mut std::io::Cursor::new(&mut bytes),
            image::ImageFormat::Png,
        )
        .map_err(|e| ReportError(e.to_string()))?;
    Ok(bytes)
}

/// A histogram of the distances of each method for one class: 24 bins from 0 to 1.5 ×
/// the largest 95th percentile, bars of the four methods side by side.
#[must_use]
pub fn histogram(review: &Review, class: &str) -> RgbImage {
    let (width, height) = (480u32, 240u32);
    let mut image = draw::blank(width, height, [255; 3]);
    let series: Vec<&Vec<f64>> = RefineMethod::ALL
        .iter()
        .filter_map(|m| review.distances.get(&(class.to_owned(), *m)))
        .collect();
    let range = review
        .classes
        .iter()
        .find(|c| c.class == class)
        .map_or(5.0, |c| {
            c.methods.iter().map(|m| m.all.p95_px).fold(0.0, f64::max) * 1.5
        })
        .max(1.0);
    let bins = 24usize;
    let counts: Vec<Vec<usize>> = series
        .iter()
        .map(|distances| {
            let mut counts = vec![0usize; bins];
            for d in *distances {
                counts[((d / range * bins as f64) as usize).min(bins - 1)] += 1;
            }
            counts
        })
        .collect();
    let highest = counts.iter().flatten().copied().max().unwrap_or(1).max(1);
    let (left, bottom, top) = (20i64, i64::from(height) - 20, 10i64);
    let bin_width = (i64::from(width) - 2 * left) / bins as i64;
    for (m, counts) in counts.iter().enumerate() {
        for (b, count) in counts.iter().enumerate() {
            let x0 = left + b as i64 * bin_width + m as i64 * (bin_width / 4);
            let bar_height = ((bottom - top) as f64 * *count as f64 / highest as f64) as i64;
            draw::fill(
                &mut image,
                x0,
                bottom - bar_height,
                x0 + (bin_width / 4).max(1),
                bottom,
                colors::METHODS[m],
            );
        }
    }
    draw::line(
        &mut image,
        [left as f64, bottom as f64],
        [(width as i64 - left) as f64, bottom as f64],
        [0; 3],
    );
    draw::line(
        &mut image,
        [left as f64, top as f64],
        [left as f64, bottom as f64],
        [0; 3],
    );
    image
}

fn overlay(image: &mut RgbImage, frame: &crate::review::FrameComparison) {
    for j in 0..frame.reference.len() {
        let reference = frame.reference[j];
        for (points, color) in [
            (&frame.projected, colors::PROJECTED),
            (&frame.refined, colors::REFINED),
        ] {
            if let Some(p) = points.get(j).copied().flatten() {
                draw::circle(image, p, 3.0, color);
                if let Some(r) = reference {
                    draw::line(image, p, r, color);
                }
            }
        }
        if let Some(r) = reference {
            draw::cross(image, r, 3.0, colors::REFERENCE);
        }
    }
}

/// Writes every file of the review into `out`.
pub fn write_report(review: &Review, out: &Path) -> Result<(), ReportError> {
    let error = |e: &dyn std::fmt::Display| ReportError(e.to_string());
    std::fs::create_dir_all(out).map_err(|e| ReportError(format!("{}: {e}", out.display())))?;
    let write = |name: &str, bytes: &[u8]| {
        crate::io::write_atomically(&out.join(name), bytes).map_err(|e| error(&e))
    };
    let markdown = to_markdown(review);
    write("review.md", markdown.as_bytes())?;
    write("review.csv", to_csv(review).as_bytes())?;
    write(
        "review.json",
        (serde_json::to_string_pretty(review).unwrap_or_default() + "\n").as_bytes(),
    )?;

    let mut html = String::from(
        "<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>kpa review</title>\n<style>body{font-family:sans-serif;margin:2em}table{border-collapse:collapse}td,th{border:1px solid #ccc;padding:2px 6px;text-align:right}img{margin:4px;border:1px solid #999}</style></head><body>\n",
    );
    let _ = writeln!(
        html,
        "<h1>kpa review</h1><p>{} against {}: {} images matched, {} not.</p>",
        review.sequence.display(),
        review.reference.display(),
        review.matched_images,
        review.unmatched_images
    );
    html.push_str("<table><tr><th>class</th><th>method</th><th>subset</th><th>n</th><th>mean ± s.e. px</th><th>median px</th><th>p95 px</th><th>visibility agreement</th></tr>\n");
    for row in crate::review::table_rows(review) {
        let _ = writeln!(html, "<tr><td>{}</td></tr>", row.cells().join("</td><td>"));
    }
    html.push_str("</table>\n");
    if let (Some(minutes), Some(rate)) = (
        review.annotation_minutes,
        review.frames_per_annotation_minute,
    ) {
        let _ = writeln!(
            html,
            "<p>Effort: {minutes:.1} active minutes of annotation, {rate:.0} labelled frames per minute of human work.</p>"
        );
    }
    html.push_str("<h2>Distances to the reference</h2><p>Histogram bars per method: red none, orange jump-edge, purple FPFH, blue ICP; from 0 to 1.5 × the largest 95th percentile.</p>\n");
    for class in &review.classes {
        let png = png_bytes(&histogram(review, &class.class))?;
        write(&format!("histogram_{}.png", class.class), &png)?;
        let _ = writeln!(
            html,
            "<h3>{}</h3><img alt=\"histogram {}\" src=\"data:image/png;base64,{}\">",
            class.class,
            class.class,
            draw::base64(&png)
        );
    }
    if !review.worst_frames.is_empty() {
        let opened = open_for_labelling(
            &review.sequence,
            None,
            &OpenOptions::default(),
            PipelineParams::default(),
        )
        .map_err(|e| error(&e))?;
        let k = opened.sequence.intrinsics.value;
        html.push_str("<h2>Worst frames</h2><p>Left the frame, right the reconstruction rendered at its pose. Green crosses: reference; red: projection; blue: ICP; lines join each to the reference.</p>\n");
        for frame in &review.worst_frames {
            let Ok(Some(mut rgb)) = opened.sequence.load_rgb(frame.frame) else {
                continue;
            };
            let Some(world_from_camera) = opened.sequence.frames[frame.frame].world_from_camera
            else {
                continue;
            };
            let view = render(
                &opened.scene.reconstruction,
                &k,
                &world_from_camera.inverse(),
                PixelWindow::full(&k),
                RenderOutputs {
                    normals: true,
                    colors: false,
                    ..RenderOutputs::default()
                },
            );
            let normals = view.normals.unwrap_or_default();
            let mut rendered = draw::blank(k.width_px, k.height_px, [20; 3]);
            for (i, n) in normals.iter().enumerate() {
                if view.depth_m[i] > 0.0 {
                    let shade = (60.0 + 190.0 * f64::from(-n.z).clamp(0.0, 1.0)) as u8;
                    rendered.rgb[3 * i..3 * i + 3].copy_from_slice(&[shade; 3]);
                }
            }
            overlay(&mut rgb, frame);
            overlay(&mut rendered, frame);
            let png = png_bytes(&draw::side_by_side(&rgb, &rendered))?;
            write(&format!("tile_{:06}.png", frame.frame), &png)?;
            let _ = writeln!(
                html,
                "<h3>frame {} ({}): mean ICP distance {:.2} px</h3><img alt=\"frame {}\" src=\"data:image/png;base64,{}\">",
                frame.frame,
                frame.rgb,
                frame.mean_distance_px,
                frame.frame,
                draw::base64(&png)
            );
        }
    }
    html.push_str("</body></html>\n");
    write("report.html", html.as_bytes())
}
