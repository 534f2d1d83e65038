//! Drawing on RGB images for the review's figures: lines, circles, crosses, bars.

use crate::model::RgbImage;

/// Colours of the review's figures, by role.
pub mod colors {
    /// The reference labels.
    pub const REFERENCE: [u8; 3] = [40, 220, 60];
    /// Plain projection.
    pub const PROJECTED: [u8; 3] = [235, 60, 50];
    /// The refined (ICP) labels.
    pub const REFINED: [u8; 3] = [60, 120, 255];
    /// One colour per refinement method, in [`crate::refine::RefineMethod::ALL`] order.
    pub const METHODS: [[u8; 3]; 4] = [
        [235, 60, 50],
        [240, 170, 40],
        [170, 80, 220],
        [60, 120, 255],
    ];
}

/// A blank image.
#[must_use]
pub fn blank(width_px: u32, height_px: u32, color: [u8; 3]) -> RgbImage {
    RgbImage {
        width_px,
        height_px,
        rgb: color.repeat((width_px * height_px) as usize),
    }
}

/// Sets one pixel when it is inside the image.
pub fn plot(image: &mut RgbImage, x: i64, y: i64, color: [u8; 3]) {
    if x >= 0 && y >= 0 && x < i64::from(image.width_px) && y < i64::from(image.height_px) {
        let i = 3 * (y as usize * image.width_px as usize + x as usize);
        image.rgb[i..i + 3].copy_from_slice(&color);
    }
}

/// A straight line between two pixel positions.
pub fn line(image: &mut RgbImage, from: [f64; 2], to: [f64; 2], color: [u8; 3]) {
    let steps = (to[0] - from[0])
        .abs()
        .max((to[1] - from[1]).abs())
        .ceil()
        .max(1.0) as i64;
    for k in 0..=steps {
        let t = k as f64 / steps as f64;
        plot(
            image,
            (from[0] + t * (to[0] - from[0])).round() as i64,
            (from[1] + t * (to[1] - from[1])).round() as i64,
            color,
        );
    }
}

/// A circle outline of `radius` pixels.
pub fn circle(image: &mut RgbImage, centre: [f64; 2], radius: f64, color: [u8; 3]) {
    let steps = (8.0 * radius).ceil().max(8.0) as i64;
    for k in 0..steps {
        let angle = std::f64::consts::TAU * k as f64 / steps as f64;
        plot(
            image,
            (centre[0] + radius * angle.cos()).round() as i64,
            (centre[1] + radius * angle.sin()).round() as i64,
            color,
        );
    }
}

/// A diagonal cross of half-size `size` pixels.
pub fn cross(image: &mut RgbImage, centre: [f64; 2], size: f64, color: [u8; 3]) {
    line(
        image,
        [centre[0] - size, centre[1] - size],
        [centre[0] + size, centre[1] + size],
        color,
    );
    line(
        image,
        [centre[0] - size, centre[1] + size],
        [centre[0] + size, centre[1] - size],
        color,
    );
}

/// A filled rectangle (pixel edges, clipped).
pub fn fill(image: &mut RgbImage, x0: i64, y0: i64, x1: i64, y1: i64, color: [u8; 3]) {
    for y in y0.min(y1)..y0.max(y1) {
        for x in x0.min(x1)..x0.max(x1) {
            plot(image, x, y, color);
        }
    }
}

/// Two images side by side (the shorter padded black).
#[must_use]
pub fn side_by_side(left: &RgbImage, right: &RgbImage) -> RgbImage {
    let height = left.height_px.max(right.height_px);
    let mut out = blank(left.width_px + right.width_px, height, [0; 3]);
    for (offset, image) in [(0, left), (left.width_px, right)] {
        for y in 0..image.height_px {
            let source = 3 * (y * image.width_px) as usize;
            let target = 3 * (y * out.width_px + offset) as usize;
            let n = 3 * image.width_px as usize;
            out.rgb[target..target + n].copy_from_slice(&image.rgb[source..source + n]);
        }
    }
    out
}

/// Standard base64 (RFC 4648) of `bytes`, for images embedded in HTML.
#[must_use]
pub fn base64(bytes: &[u8]) -> String {
    const ALPHABET: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for chunk in bytes.chunks(3) {
        let b = [
            chunk[0],
            *chunk.get(1).unwrap_or(&0),
            *chunk.get(2).unwrap_or(&0),
        ];
        let n = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
        for k in 0..4 {
            if k <= chunk.len() {
                out.push(ALPHABET[((n >> (18 - 6 * k)) & 63) as usize] as char);
            } else {
                out.push('=');
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base64_matches_the_rfc_examples() {
        for (text, encoded) in [
            ("", ""),
            ("f", "Zg=="),
            ("fo", "Zm8="),
            ("foo", "Zm9v"),
            ("foob", "Zm9vYg=="),
            ("fooba", "Zm9vYmE="),
            ("foobar", "Zm9vYmFy"),
        ] {
            assert_eq!(base64(text.as_bytes()), encoded);
        }
    }
}
