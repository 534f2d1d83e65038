//! Removing the small disconnected pieces fusion leaves (sensor speckle, flying pixels at
//! depth edges): triangles are grouped into pieces that share vertices, and pieces with
//! less surface than a minimum are dropped.

use glam::Vec3;

use crate::reconstruct::marching_cubes::ColoredMesh;

fn find(parent: &mut [u32], mut i: u32) -> u32 {
    while parent[i as usize] != i {
        let up = parent[parent[i as usize] as usize];
        parent[i as usize] = up;
        i = up;
    }
    i
}

fn area_m2(p: &[Vec3], t: &[u32; 3]) -> f64 {
    let (a, b, c) = (p[t[0] as usize], p[t[1] as usize], p[t[2] as usize]);
    f64::from((b - a).cross(c - a).length()) * 0.5
}

/// `mesh` without its pieces of less than `min_area_m2`, with unused vertices dropped, and
/// how many pieces went.
#[must_use]
pub fn remove_small_fragments(mesh: &ColoredMesh, min_area_m2: f64) -> (ColoredMesh, usize) {
    let mut parent: Vec<u32> = (0..mesh.positions_m.len() as u32).collect();
    for t in &mesh.triangles {
        let a = find(&mut parent, t[0]);
        for &v in &t[1..] {
            let b = find(&mut parent, v);
            if a != b {
                parent[b as usize] = a;
            }
        }
    }
    let mut area = vec![0.0_f64; mesh.positions_m.len()];
    let roots: Vec<u32> = mesh
        .triangles
        .iter()
        .map(|t| find(&mut parent, t[0]))
        .collect();
    for (t, &root) in mesh.triangles.iter().zip(&roots) {
        area[root as usize] += area_m2(&mesh.positions_m, t);
    }
    let removed = (0..mesh.positions_m.len())
        .filter(|&i| parent[i] == i as u32 && area[i] > 0.0 && area[i] < min_area_m2)
        .count();
    let mut kept = ColoredMesh::default();
    let mut new_id = vec![u32::MAX; mesh.positions_m.len()];
    for (t, &root) in mesh.triangles.iter().zip(&roots) {
        if area[root as usize] < min_area_m2 {
            continue;
        }
        let mapped = t.map(|v| {
            if new_id[v as usize] == u32::MAX {
                new_id[v as usize] = kept.positions_m.len() as u32;
                kept.positions_m.push(mesh.positions_m[v as usize]);
                kept.colors_rgb.push(mesh.colors_rgb[v as usize]);
            }
            new_id[v as usize]
        });
        kept.triangles.push(mapped);
    }
    (kept, removed)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square(at: Vec3, side: f32) -> ColoredMesh {
        ColoredMesh {
            positions_m: vec![
                at,
                at + Vec3::new(side, 0.0, 0.0),
                at + Vec3::new(side, side, 0.0),
                at + Vec3::new(0.0, side, 0.0),
            ],
            colors_rgb: vec![[1, 2, 3]; 4],
            triangles: vec![[0, 1, 2], [0, 2, 3]],
        }
    }

    #[test]
    fn a_speck_goes_and_a_sheet_stays() {
        let mut mesh = square(Vec3::ZERO, 0.1);
        let speck = square(Vec3::new(1.0, 0.0, 0.0), 0.01);
        let offset = mesh.positions_m.len() as u32;
        mesh.positions_m.extend(&speck.positions_m);
        mesh.colors_rgb.extend(&speck.colors_rgb);
        mesh.triangles
            .extend(speck.triangles.iter().map(|t| t.map(|v| v + offset)));
        let (kept, removed) = remove_small_fragments(&mesh, 5e-4);
        assert_eq!(removed, 1);
        assert_eq!(kept.triangles.len(), 2);
        assert_eq!(kept.positions_m.len(), 4);
        assert!(kept.positions_m.iter().all(|p| p.x < 0.5));
    }
}
