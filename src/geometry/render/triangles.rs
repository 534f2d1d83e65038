//! Rasterising one triangle: exact integer edge functions on window coordinates, with a
//! float fallback for triangles grazing the near plane.

use glam::Vec3;

use super::{NEAR_PLANE_M, NearestBuffer, Projection};

/// Draws one triangle, clipping it against the near plane first when needed.
pub(super) fn draw_triangle(
    projection: &Projection,
    buffers: &NearestBuffer<'_>,
    corners: [Vec3; 3],
    face: u32,
) {
    let inside = corners.iter().filter(|p| p.z >= NEAR_PLANE_M).count();
    match inside {
        0 => {}
        3 => draw_clipped_triangle(
            projection,
            buffers,
            corners,
            corners.map(|p| screen_of(projection, p)),
            face,
        ),
        _ => {
            // Sutherland–Hodgman against z = near: at most a quad, drawn as two triangles.
            let mut polygon: Vec<Vec3> = Vec::with_capacity(4);
            for i in 0..3 {
                let (p, q) = (corners[i], corners[(i + 1) % 3]);
                let (p_in, q_in) = (p.z >= NEAR_PLANE_M, q.z >= NEAR_PLANE_M);
                if p_in {
                    polygon.push(p);
                }
                if p_in != q_in {
                    let t = (NEAR_PLANE_M - p.z) / (q.z - p.z);
                    let mut crossing = p + t * (q - p);
                    crossing.z = NEAR_PLANE_M;
                    polygon.push(crossing);
                }
            }
            for k in 1..polygon.len().saturating_sub(1) {
                let corners = [polygon[0], polygon[k], polygon[k + 1]];
                draw_clipped_triangle(
                    projection,
                    buffers,
                    corners,
                    corners.map(|p| screen_of(projection, p)),
                    face,
                );
            }
        }
    }
}

pub(super) fn screen_of(projection: &Projection, p: Vec3) -> [f32; 2] {
    let (x, y) = projection.project(p);
    [x, y]
}

/// Sub-pixel steps per pixel of the rasteriser's fixed-point window coordinates.
pub(super) const SUBPIXEL_STEPS: f32 = 65536.0;

/// Rows of a triangle's box narrower than this many pixels are scanned pixel by pixel;
/// wider ones find where each edge crosses them by division.
pub(super) const NARROW_ROW_PX: i64 = 8;

/// Triangles with window coordinates beyond this many pixels from the origin are drawn
/// in floating point instead (products of fixed-point coordinate differences must fit
/// 63 bits).
pub(super) const FIXED_POINT_LIMIT_PX: f32 = 8192.0;

/// Draws a triangle entirely in front of the near plane, given its camera-frame corners
/// and their window coordinates: a pixel is covered when its centre lies inside or on the
/// triangle, decided exactly on window coordinates in 1/65536 pixel (so triangles
/// that share an edge leave no gap between them), and gets the depth of the triangle's
/// plane along its ray.
pub(super) fn draw_clipped_triangle(
    projection: &Projection,
    buffers: &NearestBuffer<'_>,
    [a, b, c]: [Vec3; 3],
    screen: [[f32; 2]; 3],
    face: u32,
) {
    let Some(setup) = TriangleSetup::new(projection, [a, b, c], screen) else {
        return;
    };
    if screen
        .iter()
        .flatten()
        .any(|v| v.is_nan() || v.abs() >= FIXED_POINT_LIMIT_PX)
    {
        draw_float_triangle(projection, buffers, &setup, screen, face);
        return;
    }
    let fixed = screen.map(|[x, y]| {
        [
            // Exact for |x| of 128 px or more (an f32's last bit there is 1/65536 px),
            // truncated below; the same for every triangle that uses the vertex.
            (x * SUBPIXEL_STEPS) as i64,
            (y * SUBPIXEL_STEPS) as i64,
        ]
    });
    let Some(edges) = EdgeFunctions::new(fixed) else {
        return; // No area at this resolution.
    };
    let width = projection.width as usize;
    let [x0, x1, y0, y1] = setup.box_px;
    for y in y0..=y1 {
        let Some((lo, hi)) = edges.row_span(y, x0, x1) else {
            continue;
        };
        let row = y as usize * width;
        for x in lo..=hi {
            setup.offer(buffers, row, x, y, face);
        }
    }
}

/// What both rasterisers need of a triangle in front of the near plane: the pixels of
/// the window its box covers, and 1/z over them.
pub(super) struct TriangleSetup {
    /// First and last pixel columns and rows, `[x0, x1, y0, y1]`.
    pub(super) box_px: [i64; 4],
    /// 1/z = `p·x + q·y + r` at pixel (x, y): `[p, q, r]`.
    pub(super) inverse_depth: [f32; 3],
}

impl TriangleSetup {
    /// `None` when the triangle's box misses the window or the triangle is seen edge-on.
    pub(super) fn new(
        projection: &Projection,
        [a, b, c]: [Vec3; 3],
        [[ax, ay], [bx, by], [cx, cy]]: [[f32; 2]; 3],
    ) -> Option<Self> {
        let min_x = ceil(ax.min(bx).min(cx)).max(0.0);
        let max_x = floor(ax.max(bx).max(cx)).min(projection.width as f32 - 1.0);
        let min_y = ceil(ay.min(by).min(cy)).max(0.0);
        let max_y = floor(ay.max(by).max(cy)).min(projection.height as f32 - 1.0);
        if !(min_x <= max_x && min_y <= max_y) {
            return None;
        }
        // The plane n·X = d in the camera frame gives 1/z affine in the pixel coordinates.
        let normal = (b - a).cross(c - a);
        let plane_offset = normal.dot(a);
        if plane_offset.abs() < 1e-20 {
            return None; // Seen edge-on from the camera centre.
        }
        let inverse_offset = 1.0 / plane_offset;
        let (nx, ny) = (normal.x / projection.fx, normal.y / projection.fy);
        Some(Self {
            box_px: [min_x as i64, max_x as i64, min_y as i64, max_y as i64],
            inverse_depth: [
                nx * inverse_offset,
                ny * inverse_offset,
                (normal.z - nx * projection.cx - ny * projection.cy) * inverse_offset,
            ],
        })
    }

    /// Offers pixel (x, y), the `row`-th pixel of the window being the row's first, at
    /// the triangle's depth there (when in front of the near plane).
    #[inline]
    pub(super) fn offer(&self, buffers: &NearestBuffer<'_>, row: usize, x: i64, y: i64, face: u32) {
        let [inv_z_du, inv_z_dv, inv_z_0] = self.inverse_depth;
        let inv_z = inv_z_du * x as f32 + inv_z_dv * y as f32 + inv_z_0;
        if inv_z <= 0.0 {
            return;
        }
        let depth = 1.0 / inv_z;
        if depth >= NEAR_PLANE_M {
            buffers.offer(row + x as usize, depth, face);
        }
    }
}

/// The three edge functions of a triangle in fixed-point window coordinates, oriented to
/// be non-negative inside: `E(P) = (q − p) × (P − p)` for each edge `p → q`, exact in
/// integers.
pub(super) struct EdgeFunctions {
    /// Per edge: its start `p` and `q − p`, signed so that the inside is non-negative.
    pub(super) edges: [([i64; 2], [i64; 2]); 3],
}

impl EdgeFunctions {
    /// `None` when the triangle has no area.
    pub(super) fn new([a, b, c]: [[i64; 2]; 3]) -> Option<Self> {
        let along = |p: [i64; 2], q: [i64; 2]| [q[0] - p[0], q[1] - p[1]];
        let ab = along(a, b);
        let ac = along(a, c);
        let area = ab[0] * ac[1] - ab[1] * ac[0];
        if area == 0 {
            return None;
        }
        let sign = area.signum();
        let edge = |p: [i64; 2], q: [i64; 2]| {
            let d = along(p, q);
            (p, [sign * d[0], sign * d[1]])
        };
        Some(Self {
            edges: [edge(b, c), edge(c, a), edge(a, b)],
        })
    }

    /// The pixels `lo..=hi` of row `y` between `x0` and `x1` whose centres lie inside or
    /// on all three edges (an interval: each edge keeps a half-line of the row); `None`
    /// when there are none.
    pub(super) fn row_span(&self, y: i64, x0: i64, x1: i64) -> Option<(i64, i64)> {
        let step = SUBPIXEL_STEPS as i64;
        let (big_y, big_x0) = (y * step, x0 * step);
        // E at (x0, y), and its change per pixel along the row.
        let at_x0 = self
            .edges
            .map(|(p, d)| (d[0] * (big_y - p[1]) - d[1] * (big_x0 - p[0]), -d[1] * step));
        if x1 - x0 < NARROW_ROW_PX {
            // A few pixels: step along the row rather than divide.
            let (mut lo, mut hi) = (i64::MAX, i64::MIN);
            let mut e = at_x0.map(|(e, _)| e);
            for x in x0..=x1 {
                if (e[0] | e[1] | e[2]) >= 0 {
                    lo = lo.min(x);
                    hi = x;
                }
                for (value, (_, per_pixel)) in e.iter_mut().zip(&at_x0) {
                    *value += per_pixel;
                }
            }
            return (lo <= hi).then_some((lo, hi));
        }
        let (mut lo, mut hi) = (x0, x1);
        for (at_x0, per_pixel) in at_x0 {
            match per_pixel.cmp(&0) {
                std::cmp::Ordering::Equal => {
                    if at_x0 < 0 {
                        return None;
                    }
                }
                std::cmp::Ordering::Greater => {
                    // The first pixel with E ≥ 0: x0 + ⌈−E / per_pixel⌉ when E < 0.
                    if at_x0 < 0 {
                        lo = lo.max(x0 + (-at_x0 + per_pixel - 1) / per_pixel);
                    }
                }
                std::cmp::Ordering::Less => {
                    // The last pixel with E ≥ 0: x0 + ⌊E / −per_pixel⌋.
                    if at_x0 < 0 {
                        return None;
                    }
                    hi = hi.min(x0 + at_x0 / -per_pixel);
                }
            }
        }
        (lo <= hi).then_some((lo, hi))
    }
}

/// [`draw_clipped_triangle`] in floating point, for triangles whose window coordinates
/// are beyond the fixed-point range: each pixel's centre is tested against the edges
/// in `f32`.
pub(super) fn draw_float_triangle(
    projection: &Projection,
    buffers: &NearestBuffer<'_>,
    setup: &TriangleSetup,
    [[ax, ay], [bx, by], [cx, cy]]: [[f32; 2]; 3],
    face: u32,
) {
    let area = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax);
    if area.abs() < 1e-12 {
        return;
    }
    // Orient so that inside points have non-negative edge functions whatever the winding.
    let sign = area.signum();
    // Edge functions E(x, y) = a·x + b·y + c, non-negative inside (after orienting).
    let edge_coefficients = |px: f32, py: f32, qx: f32, qy: f32| {
        let (a, b) = (-sign * (qy - py), sign * (qx - px));
        (a, b, -(a * px + b * py))
    };
    let edges = [
        edge_coefficients(bx, by, cx, cy),
        edge_coefficients(cx, cy, ax, ay),
        edge_coefficients(ax, ay, bx, by),
    ];
    let width = projection.width as usize;
    let [x0, x1, y0, y1] = setup.box_px;
    for y in y0..=y1 {
        let yf = y as f32;
        // The span of this row inside all three edges, widened by a pixel against
        // rounding; the exact test below decides the boundary pixels.
        let (mut lo, mut hi) = (x0, x1);
        for &(a, b, c) in &edges {
            let rest = b * yf + c;
            if a > 0.0 {
                // Truncation is within one of floor and ceil; every pixel of the span
                // is tested exactly below, so a span one wider is only slower.
                lo = lo.max((-rest / a) as i64 - 2);
            } else if a < 0.0 {
                hi = hi.min((-rest / a) as i64 + 2);
            } else if rest < 0.0 {
                hi = lo - 1;
            }
        }
        let row = y as usize * width;
        for x in lo.max(x0)..=hi.min(x1) {
            let xf = x as f32;
            if edges.iter().any(|&(a, b, c)| a * xf + b * yf + c < 0.0) {
                continue;
            }
            setup.offer(buffers, row, x, y, face);
        }
    }
}

/// `x.floor()` without a call into libm (x86-64's baseline has no rounding instruction,
/// and the rasteriser rounds a few times per triangle). Exact for finite `x`; values
/// beyond the i64 range saturate, which the callers clamp to the image anyway.
pub(super) fn floor(x: f32) -> f32 {
    let t = x as i64 as f32;
    if t > x { t - 1.0 } else { t }
}

/// `x.ceil()` as [`floor`] does it.
pub(super) fn ceil(x: f32) -> f32 {
    -floor(-x)
}
