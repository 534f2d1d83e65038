//! How a class is oriented, drawn beside its keypoint list: its keypoints where an instance
//! has them, joined by the schema's skeleton, seen from the front, right and above, with
//! the next keypoint to place highlighted and the front marked. Built-in classes take their
//! keypoints from `kpa synth`'s model of the class (object frame: x right, y front, z up);
//! another class from an instance already placed in the annotation (the scene's up as up).

use std::collections::HashMap;
use std::sync::OnceLock;

use egui::{Color32, Sense, Stroke, Vec2};
use glam::DVec3;

use crate::model::annotation::Annotation;
use crate::model::class_schema::ClassSchema;

/// Keypoints of an instance needed to sketch a class from it.
const MIN_SKETCH_KEYPOINTS: usize = 3;

/// Size of the drawing, points.
const SKETCH_SIZE: Vec2 = Vec2::new(220.0, 140.0);

/// A class's keypoints in a frame with x right, y front, z up (metres), by name.
#[derive(Debug, Clone, PartialEq)]
pub struct Sketch {
    /// Keypoint names and positions.
    pub keypoints: Vec<(String, DVec3)>,
    /// Whether the front (+y) is known (a built-in class's model), not guessed.
    pub front_known: bool,
}

/// The built-in classes' sketches, from `kpa synth`'s models (built once).
fn built_in_sketches() -> &'static HashMap<String, Sketch> {
    static SKETCHES: OnceLock<HashMap<String, Sketch>> = OnceLock::new();
    SKETCHES.get_or_init(|| {
        crate::synth::classes::SYNTHETIC_CLASSES
            .iter()
            .filter_map(|class| crate::synth::classes::synthetic_object(class))
            .map(|object| {
                let keypoints = object
                    .keypoints
                    .iter()
                    .map(|(name, p)| (name.clone(), p.as_dvec3()))
                    .collect();
                (
                    object.class,
                    Sketch {
                        keypoints,
                        front_known: true,
                    },
                )
            })
            .collect()
    })
}

/// The sketch of `class` (whose schema is `schema`): the built-in model where it has every
/// keypoint of the schema (a user's schema of the same name may list others), else the
/// instance of the class in `annotation` with the most keypoints (at least three), turned
/// so that `up` is up.
#[must_use]
pub fn sketch_of(
    class: &str,
    schema: Option<&ClassSchema>,
    annotation: &Annotation,
    up: DVec3,
) -> Option<Sketch> {
    if let Some(sketch) = built_in_sketches().get(class)
        && schema.is_none_or(|s| {
            s.keypoints
                .iter()
                .all(|k| sketch.keypoints.iter().any(|(n, _)| n == k))
        })
    {
        return Some(sketch.clone());
    }
    let instance = annotation
        .objects
        .iter()
        .filter(|o| o.class == class && o.keypoints.len() >= MIN_SKETCH_KEYPOINTS)
        .max_by_key(|o| o.keypoints.len())?;
    let points: Vec<DVec3> = instance
        .keypoints
        .iter()
        .map(|k| DVec3::from_array(k.position_m))
        .collect();
    let centre = points.iter().copied().sum::<DVec3>() / points.len() as f64;
    let z = up.try_normalize().unwrap_or(DVec3::Z);
    // x along the instance's longest horizontal extent.
    let x = points
        .iter()
        .map(|p| {
            let d = *p - centre;
            d - z * d.dot(z)
        })
        .max_by(|a, b| a.length_squared().total_cmp(&b.length_squared()))
        .and_then(DVec3::try_normalize)
        .unwrap_or_else(|| z.any_orthonormal_vector());
    let y = z.cross(x);
    let keypoints = instance
        .keypoints
        .iter()
        .zip(&points)
        .map(|(k, p)| {
            let d = *p - centre;
            (k.name.clone(), DVec3::new(d.dot(x), d.dot(y), d.dot(z)))
        })
        .collect();
    Some(Sketch {
        keypoints,
        front_known: false,
    })
}

/// Where a point of the sketch's frame lands in the drawing (unit scale): seen from the
/// front right, 25° above.
fn view(p: DVec3) -> (f64, f64) {
    let (azimuth, elevation) = (0.5f64, 0.45f64);
    // The viewer stands at +y (the front), turned by `azimuth` towards +x.
    let right = DVec3::new(azimuth.cos(), -azimuth.sin(), 0.0);
    let towards_viewer = DVec3::new(azimuth.sin(), azimuth.cos(), 0.0);
    let up = DVec3::Z * elevation.cos() - towards_viewer * elevation.sin();
    (p.dot(right), -p.dot(up))
}

/// Draws `sketch` with the skeleton of `schema`, the keypoints in `placed` filled, `next`
/// highlighted and named. The drawing's accessible label names the class and the next
/// keypoint.
pub fn sketch_ui(
    ui: &mut egui::Ui,
    class: &str,
    sketch: &Sketch,
    schema: Option<&ClassSchema>,
    placed: &[&str],
    next: Option<&str>,
) {
    let (rect, response) = ui.allocate_exact_size(SKETCH_SIZE, Sense::hover());
    let words = match next {
        Some(next) => format!("sketch of {class}: next is “{next}”"),
        None => format!("sketch of {class}"),
    };
    response.widget_info(|| egui::WidgetInfo::labeled(egui::Role::Image, true, &words));
    let painter = ui.painter_at(rect);
    painter.rect_filled(rect, 4.0, Color32::from_rgb(28, 30, 34));
    let projected: Vec<(f64, f64)> = sketch.keypoints.iter().map(|(_, p)| view(*p)).collect();
    let (mut lo, mut hi) = ((f64::MAX, f64::MAX), (f64::MIN, f64::MIN));
    for (x, y) in &projected {
        lo = (lo.0.min(*x), lo.1.min(*y));
        hi = (hi.0.max(*x), hi.1.max(*y));
    }
    let margin = 22.0;
    let scale = ((f64::from(rect.width()) - 2.0 * margin) / (hi.0 - lo.0).max(1e-6))
        .min((f64::from(rect.height()) - 2.0 * margin) / (hi.1 - lo.1).max(1e-6));
    let centre = ((lo.0 + hi.0) * 0.5, (lo.1 + hi.1) * 0.5);
    let to_screen = |(x, y): (f64, f64)| {
        rect.center()
            + Vec2::new(
                ((x - centre.0) * scale) as f32,
                ((y - centre.1) * scale) as f32,
            )
    };
    let position = |name: &str| {
        sketch
            .keypoints
            .iter()
            .position(|(n, _)| n == name)
            .map(|i| to_screen(projected[i]))
    };
    if let Some(schema) = schema {
        for [a, b] in &schema.skeleton {
            if let (Some(a), Some(b)) = (position(a), position(b)) {
                painter.line_segment([a, b], Stroke::new(1.5, Color32::from_gray(130)));
            }
        }
    }
    if sketch.front_known {
        // An arrow along +y from the base's centre: the class's front.
        let base = to_screen(view(DVec3::ZERO));
        let tip = to_screen(view(DVec3::Y * (hi.1 - lo.1).max(hi.0 - lo.0) * 0.35));
        painter.arrow(
            base,
            tip - base,
            Stroke::new(1.5, Color32::from_rgb(90, 170, 255)),
        );
        painter.text(
            tip,
            egui::Align2::LEFT_TOP,
            "front",
            egui::FontId::proportional(11.0),
            Color32::from_rgb(90, 170, 255),
        );
    }
    for (i, (name, _)) in sketch.keypoints.iter().enumerate() {
        let p = to_screen(projected[i]);
        if next == Some(name.as_str()) {
            painter.circle_filled(p, 5.0, Color32::from_rgb(255, 210, 60));
            painter.circle_stroke(p, 8.0, Stroke::new(2.0, Color32::WHITE));
            let right_half = p.x > rect.center().x;
            painter.text(
                p + Vec2::new(if right_half { -10.0 } else { 10.0 }, -10.0),
                if right_half {
                    egui::Align2::RIGHT_BOTTOM
                } else {
                    egui::Align2::LEFT_BOTTOM
                },
                name,
                egui::FontId::proportional(12.0),
                Color32::WHITE,
            );
        } else if placed.contains(&name.as_str()) {
            painter.circle_filled(p, 3.5, Color32::from_rgb(120, 220, 120));
        } else {
            painter.circle_stroke(p, 3.5, Stroke::new(1.2, Color32::from_gray(170)));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::annotation::{AnnotatedKeypoint, AnnotatedObject};

    #[test]
    fn built_in_classes_are_sketched_from_their_model_others_from_an_instance() {
        let library = crate::io::class_schema::ClassLibrary::built_in();
        let crate_sketch = sketch_of(
            "crate",
            library.get("crate"),
            &Annotation::default(),
            DVec3::Z,
        )
        .unwrap();
        assert!(crate_sketch.front_known);
        let at = |name: &str| {
            crate_sketch
                .keypoints
                .iter()
                .find(|(n, _)| n == name)
                .unwrap()
                .1
        };
        // The schema's words hold in the sketch's frame: front is +y, right +x, top +z.
        assert!(at("top_front_left").y > at("top_back_left").y);
        assert!(at("top_front_right").x > at("top_front_left").x);
        assert!(at("top_front_left").z > at("bottom_front_left").z);
        // Seen from the front right and above: front is lower on screen than back, top
        // higher than bottom.
        assert!(view(at("top_front_left")).1 > view(at("top_back_left")).1);
        assert!(view(at("top_front_left")).1 < view(at("bottom_front_left")).1);

        let keypoint = |name: &str, p: [f64; 3]| AnnotatedKeypoint {
            name: name.to_owned(),
            position_m: p,
            normal: None,
            extra: serde_json::Map::new(),
        };
        let mut annotation = Annotation::default();
        assert!(sketch_of("mug", None, &annotation, DVec3::NEG_Y).is_none());
        // A user's "crate" with other keypoints is not drawn with the built-in model.
        let other_crate = ClassSchema {
            name: "crate".to_owned(),
            description: String::new(),
            keypoints: vec!["lid".to_owned()],
            skeleton: Vec::new(),
            flip_pairs: Vec::new(),
        };
        assert!(sketch_of("crate", Some(&other_crate), &annotation, DVec3::Z).is_none());
        annotation.objects.push(AnnotatedObject {
            class: "mug".to_owned(),
            instance: "mug-1".to_owned(),
            keypoints: vec![
                keypoint("rim", [0.0, -0.1, 1.0]),
                keypoint("base", [0.0, 0.0, 1.0]),
                keypoint("handle", [0.05, -0.05, 1.0]),
            ],
            extra: serde_json::Map::new(),
        });
        // A y-down world: the rim (smaller y) is up in the sketch.
        let mug = sketch_of("mug", None, &annotation, DVec3::NEG_Y).unwrap();
        assert!(!mug.front_known);
        let z = |name: &str| mug.keypoints.iter().find(|(n, _)| n == name).unwrap().1.z;
        assert!(z("rim") > z("base"));
    }
}
