//! An ElasticFusion-like surfel map sampled from a mesh: discs placed at random over each
//! triangle at one per spacing², with radius 1.4 × spacing so that
//! neighbouring discs overlap into a closed surface, the face's normal and the
//! interpolated colour.

use glam::Vec3;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::model::reconstruction::NormalSource;
use crate::model::{Reconstruction, ReconstructionKind};

/// Samples surfels over `mesh`; `spacing_m(point, normal)` gives the spacing wanted on a
/// triangle, or `None` for surfaces no camera sees (ElasticFusion maps only what it saw).
#[must_use]
pub fn sample_surfels(
    mesh: &Reconstruction,
    spacing_m: impl Fn(Vec3, Vec3) -> Option<f32>,
    rng: &mut ChaCha8Rng,
) -> Reconstruction {
    let mut positions = Vec::new();
    let mut normals = Vec::new();
    let mut colors = Vec::new();
    let mut radii = Vec::new();
    let mesh_colors = mesh.colors_rgb.as_deref();
    for triangle in &mesh.triangles {
        let [a, b, c] = triangle.map(|i| mesh.positions_m[i as usize]);
        let cross = (b - a).cross(c - a);
        let area = 0.5 * cross.length();
        let normal = cross.normalize_or_zero();
        if area <= 0.0 || normal == Vec3::ZERO {
            continue;
        }
        let Some(spacing) = spacing_m((a + b + c) / 3.0, normal) else {
            continue;
        };
        let expected = area / (spacing * spacing);
        // Whole samples plus one more with the fractional probability: unbiased density.
        let count = expected.floor() as usize + usize::from(rng.random::<f32>() < expected.fract());
        for _ in 0..count {
            let (mut s, mut t): (f32, f32) = (rng.random(), rng.random());
            if s + t > 1.0 {
                (s, t) = (1.0 - s, 1.0 - t);
            }
            positions.push(a + s * (b - a) + t * (c - a));
            normals.push(normal);
            radii.push(1.4 * spacing);
            colors.push(mesh_colors.map_or([128; 3], |mc| {
                let [ca, cb, cc] = triangle.map(|i| mc[i as usize].map(f32::from));
                std::array::from_fn(|k| {
                    (ca[k] + s * (cb[k] - ca[k]) + t * (cc[k] - ca[k])).round() as u8
                })
            }));
        }
    }
    Reconstruction {
        kind: ReconstructionKind::Surfels,
        positions_m: positions,
        normals,
        normal_source: NormalSource::File,
        colors_rgb: Some(colors),
        radii_m: Some(radii),
        triangles: Vec::new(),
    }
}
