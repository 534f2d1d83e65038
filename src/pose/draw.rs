//! Pictures for a person to check poses: an image with, per object, the detected
//! keypoints (green dots, wrong ones judged by the fit as red crosses), the posed model's
//! keypoints (cyan rings, joined to their detections by yellow lines) and the model
//! frame's axes (x red, y green, z blue, half the model's size long).

use image::{Rgb, RgbImage};
use nalgebra::Vector2;

/// What to draw for one object.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectOverlay {
    /// Detected keypoints that took part in the fit.
    pub inliers: Vec<Vector2<f64>>,
    /// Detected keypoints the fit judged wrong.
    pub outliers: Vec<Vector2<f64>>,
    /// Each detected keypoint of the fit paired with the posed model's keypoint.
    pub pairs: Vec<(Vector2<f64>, Vector2<f64>)>,
    /// The posed model's keypoints.
    pub posed: Vec<Vector2<f64>>,
    /// The model frame's origin and the ends of its x, y and z axes, when in front of the
    /// camera.
    pub axes: Option<[Vector2<f64>; 4]>,
}

const GREEN: Rgb<u8> = Rgb([40, 220, 60]);
const RED: Rgb<u8> = Rgb([235, 40, 40]);
const BLUE: Rgb<u8> = Rgb([50, 110, 255]);
const CYAN: Rgb<u8> = Rgb([0, 230, 230]);
const YELLOW: Rgb<u8> = Rgb([250, 220, 0]);

/// Draws the overlays onto `image`; the marks scale with the image (3 px at 640×480).
pub fn draw_overlays(image: &mut RgbImage, overlays: &[ObjectOverlay]) {
    let size = f64::from(image.width().max(image.height()));
    let radius = (size / 213.0).max(2.0);
    for overlay in overlays {
        for (detected, posed) in &overlay.pairs {
            line(image, *detected, *posed, YELLOW, 1.0);
        }
        if let Some([origin, x, y, z]) = overlay.axes {
            for (end, colour) in [(x, RED), (y, GREEN), (z, BLUE)] {
                line(image, origin, end, colour, radius * 0.7);
            }
        }
        for p in &overlay.posed {
            ring(image, *p, radius * 1.6, CYAN);
        }
        for p in &overlay.inliers {
            disc(image, *p, radius, GREEN);
        }
        for p in &overlay.outliers {
            let d = Vector2::new(radius * 1.5, radius * 1.5);
            let e = Vector2::new(radius * 1.5, -radius * 1.5);
            line(image, p - d, p + d, RED, radius * 0.5);
            line(image, p - e, p + e, RED, radius * 0.5);
        }
    }
}

fn put(image: &mut RgbImage, x: f64, y: f64, colour: Rgb<u8>) {
    if x >= 0.0 && y >= 0.0 && x < f64::from(image.width()) && y < f64::from(image.height()) {
        image.put_pixel(x as u32, y as u32, colour);
    }
}

/// A filled disc of `radius` pixels.
fn disc(image: &mut RgbImage, centre: Vector2<f64>, radius: f64, colour: Rgb<u8>) {
    if !(centre.x.is_finite() && centre.y.is_finite()) {
        return;
    }
    let r = radius.ceil() as i64;
    for dy in -r..=r {
        for dx in -r..=r {
            let (fx, fy) = (dx as f64, dy as f64);
            if fx * fx + fy * fy <= radius * radius {
                put(image, centre.x + fx, centre.y + fy, colour);
            }
        }
    }
}

/// A ring of `radius` pixels, about a pixel wide.
fn ring(image: &mut RgbImage, centre: Vector2<f64>, radius: f64, colour: Rgb<u8>) {
    if !(centre.x.is_finite() && centre.y.is_finite()) {
        return;
    }
    let r = (radius + 1.0).ceil() as i64;
    for dy in -r..=r {
        for dx in -r..=r {
            let d = (dx as f64).hypot(dy as f64);
            if (d - radius).abs() <= 0.75 {
                put(image, centre.x + dx as f64, centre.y + dy as f64, colour);
            }
        }
    }
}

/// A line `width` pixels wide (discs stepped along it), clipped to a sane length.
fn line(image: &mut RgbImage, from: Vector2<f64>, to: Vector2<f64>, colour: Rgb<u8>, width: f64) {
    if !(from.iter().chain(to.iter()).all(|v| v.is_finite())) {
        return;
    }
    let length = (to - from).norm();
    let limit = 4.0 * f64::from(image.width() + image.height());
    if length > limit {
        return;
    }
    let steps = (length.ceil() as usize).max(1);
    for i in 0..=steps {
        let p = from + (to - from) * (i as f64 / steps as f64);
        if width <= 1.0 {
            put(image, p.x, p.y, colour);
        } else {
            disc(image, p, width / 2.0, colour);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn marks_land_where_they_are_asked_and_off_image_marks_are_clipped() {
        let mut image = RgbImage::new(64, 48);
        draw_overlays(
            &mut image,
            &[ObjectOverlay {
                inliers: vec![Vector2::new(10.0, 10.0)],
                outliers: vec![Vector2::new(40.0, 30.0), Vector2::new(-100.0, 1e9)],
                pairs: vec![(Vector2::new(10.0, 10.0), Vector2::new(20.0, 10.0))],
                posed: vec![Vector2::new(20.0, 10.0)],
                axes: Some([
                    Vector2::new(5.0, 40.0),
                    Vector2::new(25.0, 40.0),
                    Vector2::new(5.0, 20.0),
                    Vector2::new(f64::NAN, 0.0),
                ]),
            }],
        );
        assert_eq!(*image.get_pixel(10, 10), GREEN);
        assert_eq!(*image.get_pixel(40, 30), RED);
        assert_eq!(*image.get_pixel(15, 10), YELLOW);
        assert_eq!(*image.get_pixel(15, 40), RED);
        assert_eq!(*image.get_pixel(5, 30), GREEN);
        assert_eq!(*image.get_pixel(60, 2), Rgb([0, 0, 0]));
    }
}
