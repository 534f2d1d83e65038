//! Global registration of an object's surface into a whole scene: FPFH correspondences,
//! RANSAC over triples of them with an edge-length check (as Open3D's
//! `registration_ransac_based_on_feature_matching`), then point-to-plane ICP from each of
//! the best distinct hypotheses, ranked by how much of the object's surface they lay on
//! the scene's.

use glam::{DAffine3, DMat3, DQuat, DVec3};
use rand::Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::pose::linalg::weighted_procrustes;
use crate::transfer::cloud::{OrientedCloud, PointGrid};
use crate::transfer::features::{SalientFeatures, distance_squared_below, salient_descriptors};

/// Registration parameters; distances in voxels of the sampling grid.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RegisterParams {
    /// The voxel is this fraction of the object's diagonal...
    pub voxel_of_diagonal: f64,
    /// ...but at least this, metres...
    pub min_voxel_m: f64,
    /// ...and at most this, metres.
    pub max_voxel_m: f64,
    /// Descriptor radius, voxels (Open3D's examples: 5).
    pub feature_radius_voxels: f64,
    /// Points whose descriptor is this close to a plane's are not matched
    /// ([`crate::transfer::features::salience`]).
    pub min_salience: f64,
    /// At most this many of the object's points are matched (spread over them).
    pub max_object_features: usize,
    /// At most this many of the scene's points are matched (spread over them).
    pub max_scene_features: usize,
    /// RANSAC draws of three correspondences.
    pub ransac_iterations: usize,
    /// A correspondence agrees with a hypothesis within this, voxels.
    pub inlier_voxels: f64,
    /// Edges of a drawn triple must have lengths within this ratio in both clouds.
    pub edge_ratio: f64,
    /// ICP is run from at most this many distinct hypotheses.
    pub hypotheses: usize,
    /// ICP iterations per hypothesis.
    pub icp_iterations: usize,
    /// A point of the object lies on the scene when the scene's nearest point is within
    /// this, voxels, with a normal within 60°.
    pub fit_voxels: f64,
}

impl Default for RegisterParams {
    fn default() -> Self {
        Self {
            voxel_of_diagonal: 1.0 / 40.0,
            min_voxel_m: 0.004,
            max_voxel_m: 0.02,
            feature_radius_voxels: 5.0,
            min_salience: 0.15,
            max_object_features: 1500,
            max_scene_features: 20_000,
            ransac_iterations: 40_000,
            inlier_voxels: 2.0,
            edge_ratio: 0.9,
            hypotheses: 10,
            icp_iterations: 20,
            fit_voxels: 1.5,
        }
    }
}

/// One placement of the object in the scene, after ICP.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Placement {
    /// Maps the object's recording's world into the scene's.
    pub scene_from_object: DAffine3,
    /// Share of the object's points that lie on the scene's surface.
    pub fitness: f64,
    /// RMS distance of those points to the scene's surface, metres.
    pub inlier_rmse_m: f64,
    /// Correspondences RANSAC found in agreement before ICP.
    pub ransac_inliers: usize,
    /// How surely the best placement fits better than this one (0 for the best itself, and
    /// before polishing): McNemar's z over the coarse voxels of the object's surface
    /// where one of the two lays more points on the scene's surface than the other
    /// (neighbouring points fit or miss together, so voxels, not points, are the trials).
    pub worse_than_best_z: f64,
    /// Pairs of points clicked on both surfaces that this placement was started from (0:
    /// the search found it).
    pub point_pairs: usize,
    /// Share of the scene's surface inside the object's region where this placement puts
    /// it that lies on the object's surface: the other way round from `fitness`, so that
    /// an object seen from one side in the scene, fitted one repeat of its pattern off
    /// (a keyboard one key along), leaves part of the scene's object uncovered. Measured
    /// when polished; 1 before.
    pub covered: f64,
}

/// The object and the scene as registration sees them.
pub struct Prepared {
    /// Voxel size both were sampled at, metres.
    pub voxel_m: f64,
    /// The object's surface.
    pub object: OrientedCloud,
    /// The scene's surface.
    pub scene: OrientedCloud,
}

/// The voxel for an object whose surface spans `diagonal_m`.
#[must_use]
pub fn voxel_for(diagonal_m: f64, params: &RegisterParams) -> f64 {
    (diagonal_m * params.voxel_of_diagonal).clamp(params.min_voxel_m, params.max_voxel_m)
}

/// At most `limit` positions in `features`, spread evenly over them (in index order, so
/// over the surface the cloud's voxel order sweeps). Not the most salient: on a real,
/// noisy reconstruction those are noise, and the object's own points would be left out.
fn spread_subset(features: &SalientFeatures, limit: usize) -> Vec<usize> {
    let count = features.descriptors.len();
    if count <= limit {
        return (0..count).collect();
    }
    (0..limit).map(|k| k * count / limit).collect()
}

/// Pairs (object point, scene point) of near descriptors: each salient object point with
/// the `CANDIDATES` salient scene points whose descriptors are nearest to its own.
fn correspondences(
    object: &SalientFeatures,
    scene: &SalientFeatures,
    params: &RegisterParams,
    allowed: &(dyn Fn(usize, usize) -> bool + Sync),
    candidates: usize,
) -> Vec<(usize, usize)> {
    let from = spread_subset(object, params.max_object_features);
    let to = spread_subset(scene, params.max_scene_features);
    from.par_iter()
        .flat_map_iter(|&a| {
            let mut best = vec![(f64::INFINITY, usize::MAX); candidates.max(1)];
            for &b in &to {
                if !allowed(object.indices[a] as usize, scene.indices[b] as usize) {
                    continue;
                }
                let last = best.len() - 1;
                if let Some(e) = distance_squared_below(
                    &object.descriptors[a],
                    &scene.descriptors[b],
                    best[last].0,
                ) {
                    best[last] = (e, b);
                    best.sort_by(|x, y| x.0.total_cmp(&y.0));
                }
            }
            best.into_iter()
                .filter(|(_, b)| *b != usize::MAX)
                .map(move |(_, b)| (object.indices[a] as usize, scene.indices[b] as usize))
        })
        .collect()
}

/// Scene points paired with each object point: the nearest descriptors of one copy of the
/// object are often two neighbouring points of it, so with two, a second copy standing
/// elsewhere went without pairs.
const CANDIDATES: usize = 3;
/// Other points of the object paired with each of its points when looking for its
/// symmetries: a box has several look-alikes of each corner.
const SELF_CANDIDATES: usize = 6;

fn to_na(p: DVec3) -> nalgebra::Vector3<f64> {
    nalgebra::Vector3::new(p.x, p.y, p.z)
}

/// The rigid motion taking `from` onto `to` in the least-squares sense (paired by index).
#[must_use]
pub fn rigid_fit(from: &[DVec3], to: &[DVec3]) -> DAffine3 {
    let a: Vec<_> = from.iter().copied().map(to_na).collect();
    let b: Vec<_> = to.iter().copied().map(to_na).collect();
    let (r, t) = weighted_procrustes(&a, &b, &vec![1.0; a.len()]);
    let rotation = DMat3::from_cols(
        DVec3::new(r[(0, 0)], r[(1, 0)], r[(2, 0)]),
        DVec3::new(r[(0, 1)], r[(1, 1)], r[(2, 1)]),
        DVec3::new(r[(0, 2)], r[(1, 2)], r[(2, 2)]),
    );
    DAffine3::from_mat3_translation(rotation, DVec3::new(t.x, t.y, t.z))
}

/// A drawn triple's normals must meet at the same angles in both clouds within this
/// difference of cosines (about 15° near a right angle).
const NORMAL_ANGLE_COSINE: f64 = 0.25;

/// RANSAC draws per chunk: each chunk has its own seeded stream, so that the hypotheses
/// are the same whatever the number of threads.
const DRAWS_PER_CHUNK: usize = 2000;

/// The best hypotheses of RANSAC, most correspondences in agreement first.
fn ransac(
    prepared: &Prepared,
    pairs: &[(usize, usize)],
    params: &RegisterParams,
) -> Vec<(usize, DAffine3)> {
    if pairs.len() < 3 {
        return Vec::new();
    }
    let (object, scene) = (&prepared.object.points_m, &prepared.scene.points_m);
    let (object_normals, scene_normals) = (&prepared.object.normals, &prepared.scene.normals);
    let inlier2 = (params.inlier_voxels * prepared.voxel_m).powi(2);
    let min_edge = 3.0 * prepared.voxel_m;
    let chunks = params.ransac_iterations.div_ceil(DRAWS_PER_CHUNK);
    let mut found: Vec<(usize, DAffine3)> = (0..chunks)
        .into_par_iter()
        .flat_map_iter(|chunk| {
            let mut rng = crate::synth::random::stream(0x7261_6e73, chunk as u64);
            let mut kept: Vec<(usize, DAffine3)> = Vec::new();
            for _ in 0..DRAWS_PER_CHUNK {
                let picks = [0; 3].map(|_| rng.random_range(0..pairs.len()));
                if picks[0] == picks[1] || picks[1] == picks[2] || picks[0] == picks[2] {
                    continue;
                }
                let a = picks.map(|k| object[pairs[k].0]);
                let b = picks.map(|k| scene[pairs[k].1]);
                let na = picks.map(|k| object_normals[pairs[k].0]);
                let nb = picks.map(|k| scene_normals[pairs[k].1]);
                // A rigid motion keeps the lengths of the triple's edges and the angles
                // between its normals.
                let consistent = [(0, 1), (1, 2), (0, 2)].iter().all(|&(i, j)| {
                    let (la, lb) = (a[i].distance(a[j]), b[i].distance(b[j]));
                    la >= min_edge
                        && la.min(lb) >= params.edge_ratio * la.max(lb)
                        && (na[i].dot(na[j]) - nb[i].dot(nb[j])).abs() <= NORMAL_ANGLE_COSINE
                });
                if !consistent {
                    continue;
                }
                let motion = rigid_fit(&a, &b);
                let agree = pairs
                    .iter()
                    .filter(|(i, j)| {
                        motion
                            .transform_point3(object[*i])
                            .distance_squared(scene[*j])
                            <= inlier2
                    })
                    .count();
                kept.push((agree, motion));
                kept.sort_by_key(|x| std::cmp::Reverse(x.0));
                kept.truncate(4 * params.hypotheses);
            }
            kept
        })
        .collect();
    found.sort_by_key(|x| std::cmp::Reverse(x.0));
    found
}

/// How far `a` and `b` move the object's points apart at most (its centroid and the ends
/// of its three axes), metres.
fn motion_difference_m(a: &DAffine3, b: &DAffine3, centroid: DVec3, reach_m: f64) -> f64 {
    [
        DVec3::ZERO,
        DVec3::X * reach_m,
        DVec3::Y * reach_m,
        DVec3::Z * reach_m,
    ]
    .iter()
    .map(|d| {
        let p = centroid + *d;
        a.transform_point3(p).distance(b.transform_point3(p))
    })
    .fold(0.0, f64::max)
}

/// ICP aligns at most about this many of the object's points (a regular subset).
const ICP_POINTS: usize = 4000;

/// The placements (best first) without those that move the object's points (its
/// centroid and the ends of its axes, `diagonal_m / 2` long) within `apart_m` of a
/// better one's.
fn distinct(
    placements: impl Iterator<Item = Placement>,
    centroid: DVec3,
    diagonal_m: f64,
    apart_m: f64,
) -> Vec<Placement> {
    let mut kept: Vec<Placement> = Vec::new();
    for p in placements {
        if kept.iter().all(|q| {
            motion_difference_m(
                &q.scene_from_object,
                &p.scene_from_object,
                centroid,
                diagonal_m / 2.0,
            ) > apart_m
        }) {
            kept.push(p);
        }
    }
    kept
}

/// Point-to-plane ICP of the object's points onto the scene's, from `start`; the
/// correspondence reach shrinks from three voxels to `fit_voxels`.
fn refine(
    prepared: &Prepared,
    grid: &PointGrid,
    start: DAffine3,
    params: &RegisterParams,
) -> DAffine3 {
    let (object, scene) = (&prepared.object, &prepared.scene);
    let stride = object.len().div_ceil(ICP_POINTS).max(1);
    let mut motion = start;
    for iteration in 0..params.icp_iterations {
        // The reach shrinks over the first half of the iterations, then stays.
        let share = (2.0 * iteration as f64 / params.icp_iterations.max(2) as f64).min(1.0);
        let reach =
            prepared.voxel_m * (3.0 + (params.fit_voxels - 3.0) * share).max(params.fit_voxels);
        let rotation = motion.matrix3;
        let moved: Vec<(DVec3, DVec3)> = object
            .points_m
            .iter()
            .zip(&object.normals)
            .step_by(stride)
            .map(|(p, n)| (motion.transform_point3(*p), *n))
            .collect();
        let pivot = moved.iter().map(|(q, _)| *q).sum::<DVec3>() / moved.len().max(1) as f64;
        let mut h = nalgebra::Matrix6::<f64>::zeros();
        let mut g = nalgebra::Vector6::<f64>::zeros();
        let mut count = 0usize;
        for (q, n_object) in &moved {
            let Some((j, _)) = grid.nearest(&scene.points_m, *q, reach) else {
                continue;
            };
            let (b, n) = (scene.points_m[j as usize], scene.normals[j as usize]);
            if n.dot(rotation * *n_object) < 0.5 {
                continue;
            }
            let r = (*q - b).dot(n);
            let m = (*q - pivot).cross(n);
            let jac = nalgebra::Vector6::new(m.x, m.y, m.z, n.x, n.y, n.z);
            h += jac * jac.transpose();
            g += jac * r;
            count += 1;
        }
        if count < 6 {
            break;
        }
        let Some(step) = h.cholesky().map(|c| c.solve(&(-g))) else {
            break;
        };
        let omega = DVec3::new(step[0], step[1], step[2]);
        let turn = DMat3::from_quat(DQuat::from_scaled_axis(omega));
        let shift = DVec3::new(step[3], step[4], step[5]);
        let update = DAffine3::from_mat3_translation(turn, pivot + shift - turn * pivot);
        motion = update * motion;
        // Converged: the step moves no point by more than a micrometre per voxel.
        let moved_m = shift.length() + omega.length() * prepared.voxel_m * 10.0;
        if share >= 1.0 && moved_m < 1e-3 * prepared.voxel_m {
            break;
        }
    }
    motion
}

/// Point-to-plane ICP of `object` (sampled at `voxel_m`) from `start` onto the part of
/// `scene` around where `start` puts it, sampled as coarsely: the stage that follows
/// RANSAC, for a start from elsewhere (points clicked on both surfaces). It reaches
/// about three voxels.
#[must_use]
pub fn refine_near(
    object: &OrientedCloud,
    scene: &crate::model::Reconstruction,
    start: DAffine3,
    voxel_m: f64,
    params: &RegisterParams,
) -> DAffine3 {
    let moved = object.moved(&start);
    let (mut lo, mut hi) = (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY));
    for p in &moved.points_m {
        lo = lo.min(*p);
        hi = hi.max(*p);
    }
    let margin = DVec3::splat(4.0 * voxel_m);
    let prepared = Prepared {
        voxel_m,
        object: object.clone(),
        scene: OrientedCloud::sample_in_box(scene, voxel_m, lo - margin, hi + margin),
    };
    let grid = PointGrid::new(&prepared.scene.points_m, 3.0 * voxel_m);
    refine(&prepared, &grid, start, params)
}

/// Share of the object's points on the scene's surface under `motion`, and their RMS
/// distance to it (along the scene's normals: the sampling grids' offsets along the
/// surface do not count).
fn fit(prepared: &Prepared, grid: &PointGrid, motion: &DAffine3, fit_voxels: f64) -> (f64, f64) {
    let (on, rmse) = fit_per_point(prepared, grid, motion, fit_voxels);
    let count = on.iter().filter(|o| **o).count();
    (count as f64 / on.len().max(1) as f64, rmse)
}

/// [`covered_share`] reaches this many times as far as the fit: a scene sampled at its
/// own density (a surfel map) still counts as covered where it lies on the object.
const COVERED_REACH_OF_FIT: f64 = 2.0;

/// Share of `scene`'s points (a regular subset of at most twice [`ICP_POINTS`]) inside the
/// object's `region` (its sampled surface's box in its own frame, two grid cells in from
/// each side) under `motion` that have a point of `object` (bucketed by `object_grid`)
/// within `reach_m`, normals within 60°; 1 when none is inside.
fn covered_share(
    scene: &OrientedCloud,
    object: &OrientedCloud,
    object_grid: &PointGrid,
    region: (DVec3, DVec3),
    motion: &DAffine3,
    reach_m: f64,
) -> f64 {
    let inverse = motion.inverse();
    let inset = DVec3::splat(2.0 * object_grid.cell_m() / 3.0);
    let (lo, hi) = (region.0 + inset, region.1 - inset);
    let (mut inside, mut covered) = (0usize, 0usize);
    // A regular subset is enough for a share, as ICP aligns one.
    let stride = scene.len().div_ceil(2 * ICP_POINTS).max(1);
    for (p, n) in scene.points_m.iter().zip(&scene.normals).step_by(stride) {
        let q = inverse.transform_point3(*p);
        if !(q.cmpge(lo).all() && q.cmple(hi).all()) {
            continue;
        }
        inside += 1;
        if let Some((j, _)) = object_grid.nearest(&object.points_m, q, reach_m)
            && object.normals[j as usize].dot(inverse.matrix3 * *n) >= 0.5
        {
            covered += 1;
        }
    }
    if inside == 0 {
        1.0
    } else {
        covered as f64 / inside as f64
    }
}

/// Which of the object's points lie on the scene's surface under `motion`, and their RMS
/// distance to it.
fn fit_per_point(
    prepared: &Prepared,
    grid: &PointGrid,
    motion: &DAffine3,
    fit_voxels: f64,
) -> (Vec<bool>, f64) {
    let reach = fit_voxels * prepared.voxel_m;
    let (object, scene) = (&prepared.object, &prepared.scene);
    let mut squared = 0.0;
    let on: Vec<bool> = object
        .points_m
        .iter()
        .zip(&object.normals)
        .map(|(p, n)| {
            let q = motion.transform_point3(*p);
            match grid.nearest(&scene.points_m, q, reach) {
                Some((j, _)) if scene.normals[j as usize].dot(motion.matrix3 * *n) >= 0.5 => {
                    squared += (q - scene.points_m[j as usize])
                        .dot(scene.normals[j as usize])
                        .powi(2);
                    true
                }
                _ => false,
            }
        })
        .collect();
    let count = on.iter().filter(|o| **o).count();
    (on, (squared / count.max(1) as f64).sqrt())
}

/// McNemar's z that `best` lays more of the object on the scene than `other`: each cell
/// (`cells[i]` is point `i`'s) where more points fit under one than under the other is a
/// trial won by that one.
fn mcnemar_z(best: &[bool], other: &[bool], cells: &[[i64; 3]]) -> f64 {
    let mut score: std::collections::BTreeMap<[i64; 3], i64> = std::collections::BTreeMap::new();
    for ((b, o), cell) in best.iter().zip(other).zip(cells) {
        *score.entry(*cell).or_default() += i64::from(*b) - i64::from(*o);
    }
    let won = score.values().filter(|s| **s > 0).count() as f64;
    let lost = score.values().filter(|s| **s < 0).count() as f64;
    if won + lost == 0.0 {
        return 0.0;
    }
    (won - lost) / (won + lost).sqrt()
}

/// Registers the object into the scene: the distinct placements ICP reaches from the best
/// RANSAC hypotheses, best fit first (duplicates that converged to the same placement
/// removed).
#[must_use]
pub fn register(prepared: &Prepared, params: &RegisterParams) -> Vec<Placement> {
    register_pairing(prepared, params, &|_, _| true, CANDIDATES)
}

/// [`register`], pairing object point `a` with scene point `b` only where `allowed(a, b)`.
fn register_pairing(
    prepared: &Prepared,
    params: &RegisterParams,
    allowed: &(dyn Fn(usize, usize) -> bool + Sync),
    candidates: usize,
) -> Vec<Placement> {
    let radius = params.feature_radius_voxels * prepared.voxel_m;
    let (object_features, scene_features) = rayon::join(
        || salient_descriptors(&prepared.object, radius, params.min_salience),
        || salient_descriptors(&prepared.scene, radius, params.min_salience),
    );
    let pairs = correspondences(
        &object_features,
        &scene_features,
        params,
        allowed,
        candidates,
    );
    let hypotheses = ransac(prepared, &pairs, params);
    let (centroid, diagonal) = prepared.object.centroid_and_diagonal_m();
    let distinct_m = 3.0 * prepared.voxel_m;
    let mut starts: Vec<(usize, DAffine3)> = Vec::new();
    for (agree, motion) in hypotheses {
        if starts.len() >= params.hypotheses {
            break;
        }
        let place = motion.transform_point3(centroid);
        let here = starts
            .iter()
            .filter(|(_, m)| m.transform_point3(centroid).distance(place) < diagonal / 2.0)
            .count();
        if here < MAX_STARTS_PER_PLACE
            && starts.iter().all(|(_, m)| {
                motion_difference_m(m, &motion, centroid, diagonal / 2.0) > distinct_m
            })
        {
            starts.push((agree, motion));
        }
    }
    let grid = PointGrid::new(&prepared.scene.points_m, 3.0 * prepared.voxel_m);
    let mut placements: Vec<Placement> = starts
        .par_iter()
        .map(|(agree, start)| {
            let motion = refine(prepared, &grid, *start, params);
            let (fitness, inlier_rmse_m) = fit(prepared, &grid, &motion, params.fit_voxels);
            Placement {
                scene_from_object: motion,
                fitness,
                inlier_rmse_m,
                ransac_inliers: *agree,
                worse_than_best_z: 0.0,
                point_pairs: 0,
                covered: 1.0,
            }
        })
        .collect();
    placements.sort_by(|a, b| {
        b.fitness
            .total_cmp(&a.fitness)
            .then(a.inlier_rmse_m.total_cmp(&b.inlier_rmse_m))
    });
    distinct(placements.into_iter(), centroid, diagonal, distinct_m)
}

/// At most this many RANSAC hypotheses put the object in one place (its centroid within
/// half its diagonal) start ICP: the rest of the starts go to other places, where a
/// second copy of the object may stand.
const MAX_STARTS_PER_PLACE: usize = 6;

/// The fine stage samples at the coarse voxel divided by this.
pub const FINE_DIVISOR: f64 = 3.0;
/// At most this many coarse placements are polished at the fine voxel.
pub const POLISHED: usize = 6;

/// The rigid motions other than the identity that lay at least `min_fitness` of the
/// object's surface onto itself: its symmetries as registration sees them (a crate turned
/// by 180°, a barrel about its axis). For any placement `P` of the object in a scene,
/// `P · S` fits about as well for each symmetry `S`, whether or not the scene's search
/// found it.
#[must_use]
pub fn self_symmetries(
    object: &OrientedCloud,
    voxel_m: f64,
    min_fitness: f64,
    params: &RegisterParams,
) -> Vec<DAffine3> {
    let prepared = Prepared {
        voxel_m,
        object: object.clone(),
        scene: object.clone(),
    };
    let (centroid, diagonal) = object.centroid_and_diagonal_m();
    // A point is not paired with itself or its surroundings: only with look-alikes
    // elsewhere on the object.
    let apart_m = 3.0 * voxel_m;
    let points = &object.points_m;
    let elsewhere = |a: usize, b: usize| points[a].distance(points[b]) > apart_m;
    register_pairing(&prepared, params, &elsewhere, SELF_CANDIDATES)
        .into_iter()
        .filter(|p| {
            p.fitness >= min_fitness
                && motion_difference_m(
                    &DAffine3::IDENTITY,
                    &p.scene_from_object,
                    centroid,
                    diagonal / 2.0,
                ) > 3.0 * voxel_m
        })
        .map(|p| p.scene_from_object)
        .collect()
}

/// Polishes `placements` at a third of the voxel: the object's surface sampled
/// finely (`object_fine`) is aligned again with the scene's surface around each placement,
/// sampled as finely, and the fit measured there. Small features a coarse grid blurs (a
/// car's cabin a centimetre off centre, a bung) then separate placements that a
/// symmetric silhouette makes look alike. Then the best placement turned by each of
/// `symmetries` (the object's own, [`self_symmetries`]) is polished too: a rival whether
/// or not the search found it. Best first, duplicates removed.
#[must_use]
pub fn polish(
    object_fine: &OrientedCloud,
    scene: &crate::model::Reconstruction,
    placements: &[Placement],
    symmetries: &[DAffine3],
    coarse_voxel_m: f64,
    params: &RegisterParams,
) -> Vec<Placement> {
    let voxel_m = coarse_voxel_m / FINE_DIVISOR;
    let margin = DVec3::splat(3.0 * coarse_voxel_m);
    let object_grid = PointGrid::new(&object_fine.points_m, 3.0 * voxel_m);
    let region = object_fine.points_m.iter().fold(
        (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY)),
        |(lo, hi), p| (lo.min(*p), hi.max(*p)),
    );
    let polish_one = |start: &DAffine3, from: &Placement| -> (Placement, Vec<bool>) {
        let moved = object_fine.moved(start);
        let (mut lo, mut hi) = (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY));
        for p in &moved.points_m {
            lo = lo.min(*p);
            hi = hi.max(*p);
        }
        let prepared = Prepared {
            voxel_m,
            object: object_fine.clone(),
            scene: OrientedCloud::sample_in_box(scene, voxel_m, lo - margin, hi + margin),
        };
        let grid = PointGrid::new(&prepared.scene.points_m, 3.0 * voxel_m);
        let motion = refine(&prepared, &grid, *start, params);
        let (on, inlier_rmse_m) = fit_per_point(&prepared, &grid, &motion, params.fit_voxels);
        let fitness = on.iter().filter(|o| **o).count() as f64 / on.len().max(1) as f64;
        let placement = Placement {
            scene_from_object: motion,
            fitness,
            inlier_rmse_m,
            ransac_inliers: from.ransac_inliers,
            worse_than_best_z: 0.0,
            point_pairs: from.point_pairs,
            covered: covered_share(
                &prepared.scene,
                object_fine,
                &object_grid,
                region,
                &motion,
                COVERED_REACH_OF_FIT * params.fit_voxels * voxel_m,
            ),
        };
        (placement, on)
    };
    let by_fit = |(a, _): &(Placement, Vec<bool>), (b, _): &(Placement, Vec<bool>)| {
        b.fitness
            .total_cmp(&a.fitness)
            .then(a.inlier_rmse_m.total_cmp(&b.inlier_rmse_m))
    };
    let mut polished: Vec<(Placement, Vec<bool>)> = placements
        .par_iter()
        .map(|p| polish_one(&p.scene_from_object, p))
        .collect();
    polished.sort_by(by_fit);
    if let Some((best, _)) = polished.first().cloned() {
        let twins: Vec<(Placement, Vec<bool>)> = symmetries
            .par_iter()
            .map(|s| polish_one(&(best.scene_from_object * *s), &best))
            .collect();
        polished.extend(twins);
    }
    polished.sort_by(by_fit);
    let cells: Vec<[i64; 3]> = object_fine
        .points_m
        .iter()
        .map(|p| {
            let c = (*p / coarse_voxel_m).floor();
            [c.x as i64, c.y as i64, c.z as i64]
        })
        .collect();
    if let Some((_, best_on)) = polished.first().cloned() {
        for (placement, on) in &mut polished {
            placement.worse_than_best_z = mcnemar_z(&best_on, on, &cells);
        }
    }
    let (centroid, diagonal) = object_fine.centroid_and_diagonal_m();
    distinct(
        polished.into_iter().map(|(p, _)| p),
        centroid,
        diagonal,
        3.0 * voxel_m,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Reconstruction;

    /// An L-shaped block on a floor: an asymmetric object in a plain scene.
    fn scene_mesh() -> Reconstruction {
        let mut b = crate::synth::mesh_builder::MeshBuilder::new();
        b.aligned_box(
            glam::Vec3::new(-0.5, -0.5, -0.02),
            glam::Vec3::new(0.5, 0.5, 0.0),
            [100, 100, 100],
            8,
        );
        b.aligned_box(
            glam::Vec3::new(0.0, 0.0, 0.0),
            glam::Vec3::new(0.2, 0.08, 0.1),
            [200, 0, 0],
            2,
        );
        b.aligned_box(
            glam::Vec3::new(0.0, 0.08, 0.0),
            glam::Vec3::new(0.06, 0.2, 0.16),
            [200, 0, 0],
            2,
        );
        b.build()
    }

    #[test]
    fn an_object_cut_from_a_scene_is_found_in_a_moved_copy_of_it() {
        let mesh = scene_mesh();
        let params = RegisterParams::default();
        let lo = DVec3::new(-0.02, -0.02, -0.01);
        let hi = DVec3::new(0.22, 0.22, 0.18);
        let object_cloud = |voxel| {
            OrientedCloud::sample(&mesh, voxel, |p: DVec3| {
                p.cmpge(lo).all() && p.cmple(hi).all()
            })
        };
        let (_, diagonal) = object_cloud(0.01).centroid_and_diagonal_m();
        let voxel_m = voxel_for(diagonal, &params);
        let truth = DAffine3::from_rotation_translation(
            DQuat::from_euler(glam::EulerRot::ZYX, 2.0, 0.3, -0.4),
            DVec3::new(0.4, -1.2, 0.7),
        );
        let mut moved = mesh.clone();
        for p in &mut moved.positions_m {
            *p = truth.transform_point3(p.as_dvec3()).as_vec3();
        }
        for n in &mut moved.normals {
            *n = (truth.matrix3 * n.as_dvec3()).as_vec3();
        }
        let prepared = Prepared {
            voxel_m,
            object: object_cloud(voxel_m),
            scene: OrientedCloud::sample(&moved, voxel_m, |_| true),
        };
        let placements = register(&prepared, &params);
        let best = placements.first().expect("a placement");
        let (centroid, _) = prepared.object.centroid_and_diagonal_m();
        let error = motion_difference_m(&best.scene_from_object, &truth, centroid, 0.1);
        assert!(error < 0.002, "{error} m off; {placements:?}");
        assert!(best.fitness > 0.9, "{best:?}");
    }
}
