//! FPFH descriptors (Rusu et al. 2009, as Open3D computes them; FORMATS.md) on depth
//! images, and the paper's keypoint-level feature matching.
//!
//! Neighbourhoods are found in image space: the pixels within the radius's reach, sampled
//! on a grid of about 7×7, kept within the radius in 3D. Measured normals come from the
//! nearest valid neighbours left, right, above and below (within 3 pixels), rendered
//! normals from the reconstruction's faces.
//!
//! Matching: a visible keypoint's descriptor on the rendered depth is compared with the
//! descriptors of measured points within `search_radius_m` of it (on a grid of
//! `candidate_stride_px`, plus the keypoint's own pixel); the refined position is
//! the candidate minimising `0.7·e + 0.3·f`, with `e` the Euclidean distance to the
//! keypoint divided by `search_radius_m` and `f` the descriptor distance (L2) divided by
//! the largest descriptor distance among the candidates, both in [0, 1].

use std::collections::HashMap;

use glam::{DVec2, DVec3};
use serde::{Deserialize, Serialize};

use crate::model::Intrinsics;

/// Bins per angular feature.
pub const BINS: usize = 11;
/// Descriptor length.
pub const FPFH_LENGTH: usize = 3 * BINS;
/// A descriptor.
pub type Fpfh = [f64; FPFH_LENGTH];

/// Feature matching parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FpfhParams {
    /// Descriptor radius, metres; `None`: a tenth of the object's diagonal (Open3D's
    /// 5 × voxel with voxel = diagonal / 50).
    pub feature_radius_m: Option<f64>,
    /// Candidates are measured points within this distance of the keypoint, metres.
    pub search_radius_m: f64,
    /// Weight of the Euclidean term.
    pub distance_weight: f64,
    /// Weight of the descriptor term.
    pub feature_weight: f64,
    /// Candidates are taken every n-th pixel.
    pub candidate_stride_px: u32,
    /// A move is taken only when its score is below this fraction of staying put's.
    pub move_ratio: f64,
    /// The reconstruction's side is rendered with one pixel per `rendered_pixel_step`²
    /// image pixels: its descriptors sample the surface on a grid several pixels apart.
    pub rendered_pixel_step: u32,
}

impl Default for FpfhParams {
    fn default() -> Self {
        Self {
            feature_radius_m: None,
            search_radius_m: 0.03,
            distance_weight: 0.7,
            feature_weight: 0.3,
            candidate_stride_px: 3,
            move_ratio: 0.8,
            rendered_pixel_step: 2,
        }
    }
}

/// Open3D's pair feature `(f0, f1, f2)` of two oriented points; zeros when they coincide
/// or the frame is degenerate.
#[must_use]
pub fn pair_feature(p1: DVec3, n1: DVec3, p2: DVec3, n2: DVec3) -> [f64; 3] {
    let mut d = p2 - p1;
    let length = d.length();
    if length == 0.0 {
        return [0.0; 3];
    }
    let (a1, a2) = (n1.dot(d) / length, n2.dot(d) / length);
    let (source, other, f2) = if a1.abs().acos() > a2.abs().acos() {
        d = -d;
        (n2, n1, -a2)
    } else {
        (n1, n2, a1)
    };
    let v = d.cross(source);
    let v_length = v.length();
    if v_length == 0.0 {
        return [0.0; 3];
    }
    let v = v / v_length;
    let w = source.cross(v);
    [w.dot(other).atan2(source.dot(other)), v.dot(other), f2]
}

fn bin(value: f64, low: f64, high: f64) -> usize {
    ((BINS as f64 * (value - low) / (high - low))
        .floor()
        .max(0.0) as usize)
        .min(BINS - 1)
}

/// SPFH of a point from its neighbours (the point itself excluded): each neighbour adds
/// 100 / neighbours to one bin of each of the three blocks.
#[must_use]
pub fn spfh(point: DVec3, normal: DVec3, neighbours: &[(DVec3, DVec3)]) -> Fpfh {
    let mut histogram = [0.0; FPFH_LENGTH];
    if neighbours.is_empty() {
        return histogram;
    }
    let increment = 100.0 / neighbours.len() as f64;
    for (p, n) in neighbours {
        let [f0, f1, f2] = pair_feature(point, normal, *p, *n);
        histogram[bin(f0, -std::f64::consts::PI, std::f64::consts::PI)] += increment;
        histogram[BINS + bin(f1, -1.0, 1.0)] += increment;
        histogram[2 * BINS + bin(f2, -1.0, 1.0)] += increment;
    }
    histogram
}

/// FPFH from a point's SPFH and its neighbours' (with their squared distances): the
/// neighbours' histograms weighted by 1/d², each block rescaled to sum 100, added to the
/// point's own.
#[must_use]
pub fn fpfh(own: &Fpfh, neighbours: &[(f64, Fpfh)]) -> Fpfh {
    let mut sum = [0.0; FPFH_LENGTH];
    let mut block = [0.0; 3];
    for (distance_squared, histogram) in neighbours {
        if *distance_squared == 0.0 {
            continue;
        }
        for (f, value) in histogram.iter().enumerate() {
            let weighted = value / distance_squared;
            sum[f] += weighted;
            block[f / BINS] += weighted;
        }
    }
    let mut out = *own;
    for f in 0..FPFH_LENGTH {
        if block[f / BINS] != 0.0 {
            out[f] += sum[f] * 100.0 / block[f / BINS];
        }
    }
    out
}

/// An oriented point cloud on an image grid: a point and normal per pixel, or nothing.
pub trait OrientedImage: Sync {
    /// The point and outward normal at pixel (u, v), camera frame.
    fn oriented_point(&self, u: i64, v: i64) -> Option<(DVec3, DVec3)>;
}

/// Descriptors of one image, computed on demand and cached by pixel.
pub struct DescriptorCache<'a> {
    image: &'a dyn OrientedImage,
    intrinsics: Intrinsics,
    radius_m: f64,
    spfh: HashMap<(i64, i64), Option<Fpfh>>,
}

impl<'a> DescriptorCache<'a> {
    /// A cache over `image` for descriptors of `radius_m`.
    #[must_use]
    pub fn new(image: &'a dyn OrientedImage, intrinsics: Intrinsics, radius_m: f64) -> Self {
        Self {
            image,
            intrinsics,
            radius_m,
            spfh: HashMap::new(),
        }
    }

    /// The grid step for a point at depth `z`: about 7×7 samples over the radius.
    fn step(&self, depth_m: f64) -> i64 {
        let reach = self.intrinsics.fx_px * self.radius_m / depth_m.max(0.05);
        ((2.0 * reach / 6.0).round() as i64).max(1)
    }

    /// Neighbours of a point on the global grid of `step`, within the radius.
    fn neighbours(&self, point: DVec3, step: i64) -> Vec<(i64, i64, DVec3, DVec3)> {
        let Some(pixel) = self.intrinsics.project(point) else {
            return Vec::new();
        };
        let reach = (self.intrinsics.fx_px * self.radius_m / point.z.max(0.05)).ceil() as i64;
        let (cu, cv) = (pixel.x.round() as i64, pixel.y.round() as i64);
        let snap = |x: i64| x.div_euclid(step) * step;
        let mut out = Vec::new();
        let mut v = snap(cv - reach);
        while v <= cv + reach {
            let mut u = snap(cu - reach);
            while u <= cu + reach {
                if let Some((p, n)) = self.image.oriented_point(u, v) {
                    let d = p.distance_squared(point);
                    if d > 0.0 && d <= self.radius_m * self.radius_m {
                        out.push((u, v, p, n));
                    }
                }
                u += step;
            }
            v += step;
        }
        out
    }

    fn spfh_at(&mut self, u: i64, v: i64, step: i64) -> Option<Fpfh> {
        if let Some(cached) = self.spfh.get(&(u, v)) {
            return *cached;
        }
        let value = self.image.oriented_point(u, v).map(|(p, n)| {
            let neighbours: Vec<(DVec3, DVec3)> = self
                .neighbours(p, step)
                .iter()
                .map(|x| (x.2, x.3))
                .collect();
            spfh(p, n, &neighbours)
        });
        self.spfh.insert((u, v), value);
        value
    }

    /// The FPFH of an oriented point (not necessarily on the grid).
    pub fn descriptor(&mut self, point: DVec3, normal: DVec3) -> Fpfh {
        let step = self.step(point.z);
        let neighbours = self.neighbours(point, step);
        let own = spfh(
            point,
            normal,
            &neighbours.iter().map(|x| (x.2, x.3)).collect::<Vec<_>>(),
        );
        let weighted: Vec<(f64, Fpfh)> = neighbours
            .iter()
            .filter_map(|&(u, v, p, _)| {
                Some((p.distance_squared(point), self.spfh_at(u, v, step)?))
            })
            .collect();
        fpfh(&own, &weighted)
    }
}

fn descriptor_distance(a: &Fpfh, b: &Fpfh) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y) * (x - y))
        .sum::<f64>()
        .sqrt()
}

/// The refined pixel of a visible keypoint: the measured candidate minimising the
/// weighted score, when it beats staying put by `move_ratio`.
#[must_use]
pub fn match_keypoint(
    keypoint_in_camera: DVec3,
    keypoint_normal_in_camera: DVec3,
    rendered: &mut DescriptorCache<'_>,
    measured: &mut DescriptorCache<'_>,
    params: &FpfhParams,
) -> FpfhMatch {
    let intrinsics = rendered.intrinsics;
    let Some(pixel) = intrinsics.project(keypoint_in_camera) else {
        return FpfhMatch::NoCandidate;
    };
    let reference = rendered.descriptor(keypoint_in_camera, keypoint_normal_in_camera);
    let reach =
        (intrinsics.fx_px * params.search_radius_m / keypoint_in_camera.z.max(0.05)).ceil() as i64;
    let stride = i64::from(params.candidate_stride_px.max(1));
    let (cu, cv) = (pixel.x.round() as i64, pixel.y.round() as i64);
    let mut candidates = Vec::new();
    // Staying put is always a candidate, so a move must earn its place.
    if let Some((p, n)) = measured.image.oriented_point(cu, cv) {
        let descriptor = measured.descriptor(p, n);
        let distance = p.distance(keypoint_in_camera);
        if distance <= params.search_radius_m {
            candidates.push((
                DVec2::new(cu as f64, cv as f64),
                p,
                distance,
                descriptor_distance(&reference, &descriptor),
            ));
        }
    }
    for v in (cv - reach..=cv + reach).step_by(stride as usize) {
        for u in (cu - reach..=cu + reach).step_by(stride as usize) {
            let Some((p, n)) = measured.image.oriented_point(u, v) else {
                continue;
            };
            let distance = p.distance(keypoint_in_camera);
            if distance <= params.search_radius_m {
                let descriptor = measured.descriptor(p, n);
                candidates.push((
                    DVec2::new(u as f64, v as f64),
                    p,
                    distance,
                    descriptor_distance(&reference, &descriptor),
                ));
            }
        }
    }
    let stay = candidates
        .first()
        .filter(|c| c.0 == DVec2::new(cu as f64, cv as f64))
        .map(|c| (c.2, c.3));
    let largest = candidates
        .iter()
        .map(|c| c.3)
        .fold(0.0, f64::max)
        .max(f64::MIN_POSITIVE);
    let score = |distance: f64, feature: f64| {
        params.distance_weight * distance / params.search_radius_m
            + params.feature_weight * feature / largest
    };
    let best = candidates
        .into_iter()
        .map(|(pixel, point, distance, feature)| (score(distance, feature), pixel, point))
        .min_by(|a, b| a.0.total_cmp(&b.0));
    match (best, stay) {
        (None, _) => FpfhMatch::NoCandidate,
        // A move must beat staying put by a clear margin (a ratio test, as for feature
        // matches), or the keypoint keeps its projection.
        (Some((best_score, ..)), Some((distance, feature)))
            if best_score > params.move_ratio * score(distance, feature) =>
        {
            FpfhMatch::Kept
        }
        (Some((_, pixel, point)), _) => FpfhMatch::Moved { pixel, point },
    }
}

/// The outcome of matching one keypoint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FpfhMatch {
    /// Moved to this measured point.
    Moved {
        /// Its pixel.
        pixel: DVec2,
        /// The point, camera frame.
        point: DVec3,
    },
    /// No candidate beat staying put clearly: the projection stands.
    Kept,
    /// No measured point within the search radius.
    NoCandidate,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn points_on_a_plane_fill_the_middle_bin_of_every_block() {
        let normal = DVec3::Z;
        let neighbours: Vec<(DVec3, DVec3)> = (1..20)
            .map(|i| {
                (
                    DVec3::new(
                        f64::from(i).cos() * 0.01 * f64::from(i),
                        f64::from(i).sin() * 0.01,
                        0.0,
                    ),
                    normal,
                )
            })
            .collect();
        let own = spfh(DVec3::ZERO, normal, &neighbours);
        for (f, value) in own.iter().enumerate() {
            let expected = if f % BINS == 5 { 100.0 } else { 0.0 };
            assert!((value - expected).abs() < 1e-9, "bin {f}: {value}");
        }
        let descriptor = fpfh(
            &own,
            &neighbours
                .iter()
                .map(|(p, _)| (p.length_squared(), own))
                .collect::<Vec<_>>(),
        );
        assert!(
            (descriptor[5] - 200.0).abs() < 1e-9
                && (descriptor[16] - 200.0).abs() < 1e-9
                && (descriptor[27] - 200.0).abs() < 1e-9
        );
    }

    #[test]
    fn pairs_on_a_sphere_have_the_analytic_features() {
        // On a sphere with outward normals, points θ apart: f0 = θ, f1 = 0, f2 = −sin(θ/2).
        let radius = 0.3;
        for theta in [0.1f64, 0.5, 1.0, 2.0, 3.0] {
            let (n1, n2) = (DVec3::Z, DVec3::new(theta.sin(), 0.0, theta.cos()));
            let [f0, f1, f2] = pair_feature(radius * n1, n1, radius * n2, n2);
            assert!((f0 - theta).abs() < 1e-9, "{theta}: f0 {f0}");
            assert!(f1.abs() < 1e-9, "{theta}: f1 {f1}");
            assert!((f2 + (theta / 2.0).sin()).abs() < 1e-9, "{theta}: f2 {f2}");
        }
        // And the SPFH bins them accordingly.
        let neighbours: Vec<(DVec3, DVec3)> = [0.3f64, 1.3, 2.5]
            .iter()
            .map(|&t| {
                let n = DVec3::new(t.sin(), 0.0, t.cos());
                (radius * n, n)
            })
            .collect();
        let h = spfh(radius * DVec3::Z, DVec3::Z, &neighbours);
        let third = 100.0 / 3.0;
        for t in [0.3f64, 1.3, 2.5] {
            assert!(h[bin(t, -std::f64::consts::PI, std::f64::consts::PI)] >= third - 1e-9);
            assert!(h[2 * BINS + bin(-(t / 2.0).sin(), -1.0, 1.0)] >= third - 1e-9);
        }
        assert!((h[BINS + 5] - 100.0).abs() < 1e-9);
    }

    #[test]
    fn the_swap_uses_the_normal_more_aligned_with_the_line() {
        // n2 is nearly along d, n1 perpendicular to it: roles swap and f2 = −a2.
        let n2 = DVec3::new(1.0, 0.5, 0.0).normalize_or_zero();
        let f = pair_feature(DVec3::ZERO, DVec3::Z, DVec3::X, n2);
        assert!((f[2] + n2.x).abs() < 1e-12, "{f:?}");
    }
}
