//! One object carried from one recording's reconstruction into another's: its region's
//! surface registered into the whole second reconstruction, its keypoints moved by the
//! best placement, and a verdict on whether the placement can be trusted without a look.

use glam::{DAffine3, DVec3};
use serde::{Deserialize, Serialize};

use crate::model::Reconstruction;
use crate::model::annotation::{AnnotatedObject, Annotation};
use crate::transfer::cloud::OrientedCloud;
use crate::transfer::register::{
    FINE_DIVISOR, POLISHED, Placement, Prepared, RegisterParams, polish, register, self_symmetries,
    voxel_for,
};

/// Transfer parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TransferParams {
    /// Registration.
    pub register: RegisterParams,
    /// The object's region is its keypoints' box grown by this, metres (the labels'
    /// region: `VisibilityParams::object_margin_m`).
    pub region_margin_m: f64,
    /// Below this share of the object's surface on the scene's, a placement is not
    /// trusted.
    pub min_fitness: f64,
    /// Above this RMS distance of the object's surface to the scene's, in voxels, a
    /// placement is not trusted.
    pub max_rmse_voxels: f64,
    /// Another placement is as good unless the best fits surely better: McNemar's z of
    /// the best over it (see [`Placement::worse_than_best_z`]) reaches this...
    pub min_better_z: f64,
    /// ...and makes the transfer ambiguous when it puts the keypoints farther than this
    /// from the best's (mean over keypoints), metres.
    pub keypoint_tolerance_m: f64,
    /// A placement elsewhere in the scene (the keypoints' centre moved by more than half
    /// their box's diagonal) that fits within this share of the best's fitness, and well
    /// enough to be trusted by itself, is a second copy of the object: the transfer asks
    /// which copy is meant.
    pub copy_fitness_margin: f64,
    /// Below this share of the scene's surface in the placed region covered by the
    /// object's ([`Placement::covered`]), a placement is not trusted.
    pub min_covered: f64,
}

impl Default for TransferParams {
    fn default() -> Self {
        Self {
            register: RegisterParams::default(),
            region_margin_m: 0.02,
            min_fitness: 0.5,
            max_rmse_voxels: 0.75,
            min_better_z: 3.0,
            keypoint_tolerance_m: 0.01,
            copy_fitness_margin: 0.05,
            min_covered: 0.85,
        }
    }
}

/// Why a placement is not trusted without a look.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, thiserror::Error)]
#[serde(rename_all = "snake_case", tag = "reason")]
pub enum Doubt {
    /// Nothing in the scene matched the object's surface.
    #[error("the object's surface was not found in the scene")]
    NotFound,
    /// Too little of the object lies on the scene's surface.
    #[error("only {:.0}% of the object's surface lies on the scene's (at least {:.0}% needed)", 100.0 * fitness, 100.0 * minimum)]
    LowFitness {
        /// Reached.
        fitness: f64,
        /// Needed.
        minimum: f64,
    },
    /// The surfaces are too far apart.
    #[error("the surfaces lie {:.1} mm apart (RMS; at most {:.1} mm)", 1e3 * rmse_m, 1e3 * maximum_m)]
    HighRmse {
        /// Reached.
        rmse_m: f64,
        /// Allowed.
        maximum_m: f64,
    },
    /// Too much of the scene's surface where the object is put is not the object's.
    #[error(
        "only {:.0}% of this scene's surface where the placement puts the object lies on the \
         object's (at least {:.0}% needed): it may sit one repeat of its pattern off (a key \
         along), or something else stands against it here",
        100.0 * covered, 100.0 * minimum
    )]
    Uncovered {
        /// Reached.
        covered: f64,
        /// Needed.
        minimum: f64,
    },
    /// The object fits in several places of the scene: several copies of it stand there.
    #[error(
        "the object fits in {copies} places ({:.0}% and {:.0}% of its surface on the \
         scene's): several copies stand in the scene; choose the one meant",
        100.0 * fitness, 100.0 * other_fitness
    )]
    SeveralCopies {
        /// How many places, the best's included.
        copies: usize,
        /// The best's fitness.
        fitness: f64,
        /// The next place's fitness.
        other_fitness: f64,
    },
    /// Another placement fits as well and puts the keypoints elsewhere.
    #[error(
        "{others} other placement(s) fit about as well ({:.0}% against {:.0}% of the surface) \
         and put the keypoints {:.0} mm away: a symmetric object, or several copies in the scene",
        100.0 * runner_up_fitness, 100.0 * fitness, 1e3 * apart_m
    )]
    Ambiguous {
        /// How many.
        others: usize,
        /// The best's fitness.
        fitness: f64,
        /// The closest rival's fitness.
        runner_up_fitness: f64,
        /// How far the closest rival puts the keypoints from the best's, metres.
        apart_m: f64,
    },
}

/// What was found.
#[derive(Debug, Clone, PartialEq)]
pub struct Transfer {
    /// The distinct placements, best first.
    pub placements: Vec<Placement>,
    /// The voxel the placements were polished and measured at, metres (a third of the
    /// registration's).
    pub voxel_m: f64,
    /// Points of the object's surface registered (at the coarse voxel).
    pub object_points: usize,
    /// Points of the scene's surface (at the coarse voxel).
    pub scene_points: usize,
    /// Why the best placement is not trusted; `None`: it is.
    pub doubt: Option<Doubt>,
    /// The object's surface in its own recording's world, metres: up to
    /// [`SHOWN_SURFACE_POINTS`] points of the fine sampling the placements were polished
    /// with, evenly taken, for showing it where a placement puts it.
    pub object_surface_m: Vec<DVec3>,
}

/// Most points of the object's surface a [`Transfer`] keeps for showing.
pub const SHOWN_SURFACE_POINTS: usize = 4000;

impl Transfer {
    /// The best placement.
    #[must_use]
    pub fn best(&self) -> Option<&Placement> {
        self.placements.first()
    }
}

/// The transfer could not be attempted.
#[derive(Debug, thiserror::Error)]
pub enum CarryError {
    /// The object has no keypoints, so no region.
    #[error("object {0:?} has no keypoints: its region is unknown")]
    NoKeypoints(String),
    /// The object's region holds (almost) none of the reconstruction.
    #[error(
        "object {instance:?}: its region holds {points} surface points of the reconstruction (at least {needed} needed)"
    )]
    EmptyRegion {
        /// The object.
        instance: String,
        /// Found.
        points: usize,
        /// Needed.
        needed: usize,
    },
}

/// Fewest points of the object's surface worth registering.
const MIN_OBJECT_POINTS: usize = 50;

/// The object's region: its keypoints' box grown by `margin_m`.
#[must_use]
pub fn region_of(object: &AnnotatedObject, margin_m: f64) -> Option<(DVec3, DVec3)> {
    let mut points = object
        .keypoints
        .iter()
        .map(|k| DVec3::from_array(k.position_m));
    let first = points.next()?;
    let (lo, hi) = points.fold((first, first), |(lo, hi), p| (lo.min(p), hi.max(p)));
    Some((lo - DVec3::splat(margin_m), hi + DVec3::splat(margin_m)))
}

/// An annotated object's surface, as registration samples it.
pub struct ObjectSurface {
    /// The registration's voxel, metres: it follows the surface's own extent.
    pub voxel_m: f64,
    /// The surface at that voxel.
    pub coarse: OrientedCloud,
    /// The surface at the fine voxel placements are polished at.
    pub fine: OrientedCloud,
}

impl ObjectSurface {
    /// The surface of `object`'s region (its keypoints' box grown by the margin) on
    /// `from`.
    ///
    /// # Errors
    /// The object has no keypoints, or its region holds too little surface.
    pub fn sample(
        from: &Reconstruction,
        object: &AnnotatedObject,
        params: &TransferParams,
    ) -> Result<Self, CarryError> {
        let (lo, hi) = region_of(object, params.region_margin_m)
            .ok_or_else(|| CarryError::NoKeypoints(object.instance.clone()))?;
        let inside = |p: DVec3| p.cmpge(lo).all() && p.cmple(hi).all();
        // The voxel follows the surface's own extent, measured on a first coarse sampling.
        let rough = OrientedCloud::sample(from, params.register.max_voxel_m, inside);
        let (_, diagonal_m) = rough.centroid_and_diagonal_m();
        let voxel_m = voxel_for(diagonal_m, &params.register);
        let coarse = OrientedCloud::sample(from, voxel_m, inside);
        if coarse.len() < MIN_OBJECT_POINTS {
            return Err(CarryError::EmptyRegion {
                instance: object.instance.clone(),
                points: coarse.len(),
                needed: MIN_OBJECT_POINTS,
            });
        }
        let fine = OrientedCloud::sample(from, voxel_m / FINE_DIVISOR, inside);
        Ok(Self {
            voxel_m,
            coarse,
            fine,
        })
    }
}

/// Finds `object` (annotated on `from`) in `to`.
pub fn find_object(
    from: &Reconstruction,
    object: &AnnotatedObject,
    to: &Reconstruction,
    params: &TransferParams,
) -> Result<Transfer, CarryError> {
    let ObjectSurface {
        voxel_m,
        coarse: object_cloud,
        fine: object_fine,
    } = ObjectSurface::sample(from, object, params)?;
    let prepared = Prepared {
        voxel_m,
        object: object_cloud,
        scene: OrientedCloud::sample(to, voxel_m, |_| true),
    };
    let coarse = register(&prepared, &params.register);
    let fine_voxel_m = voxel_m / FINE_DIVISOR;
    // The object's own symmetries, polished on the object itself so that a turn is as
    // exact as a placement: the best placement turned by each is a rival.
    let symmetries: Vec<Placement> = self_symmetries(
        &prepared.object,
        voxel_m,
        params.min_fitness,
        &params.register,
    )
    .into_iter()
    .map(|s| Placement {
        scene_from_object: s,
        fitness: 0.0,
        inlier_rmse_m: 0.0,
        ransac_inliers: 0,
        worse_than_best_z: 0.0,
        point_pairs: 0,
        covered: 1.0,
    })
    .collect();
    let symmetries: Vec<DAffine3> = polish(
        &object_fine,
        from,
        &symmetries,
        &[],
        voxel_m,
        &params.register,
    )
    .into_iter()
    .map(|s| s.scene_from_object)
    .collect();
    let candidates = to_polish(&coarse, &prepared.object, params);
    let placements = polish(
        &object_fine,
        to,
        &candidates,
        &symmetries,
        voxel_m,
        &params.register,
    );
    let doubt = judge(&placements, object, fine_voxel_m, params);
    Ok(Transfer {
        placements,
        voxel_m: fine_voxel_m,
        object_points: prepared.object.len(),
        scene_points: prepared.scene.len(),
        doubt,
        object_surface_m: object_fine
            .points_m
            .iter()
            .step_by(object_fine.len().div_ceil(SHOWN_SURFACE_POINTS).max(1))
            .copied()
            .collect(),
    })
}

/// Places elsewhere than the best ones that also get polished, at most.
const OTHER_PLACES: usize = 3;
/// Coarse placements polished per such place.
const POLISHED_PER_OTHER_PLACE: usize = 2;

/// The coarse placements to polish: the best [`POLISHED`], and where others that fit well
/// enough to be trusted put the object elsewhere (its centroid moved by more than half its
/// diagonal from every place so far), the best [`POLISHED_PER_OTHER_PLACE`] of each of up
/// to [`OTHER_PLACES`] such places: a second copy of a symmetric object would otherwise
/// lose every slot to the first copy's turned twins.
fn to_polish(
    coarse: &[Placement],
    object: &OrientedCloud,
    params: &TransferParams,
) -> Vec<Placement> {
    let (centroid, diagonal_m) = object.centroid_and_diagonal_m();
    let mut chosen: Vec<Placement> = coarse.iter().take(POLISHED).copied().collect();
    let mut places: Vec<(DVec3, usize)> = Vec::new();
    for p in &chosen {
        let at = p.scene_from_object.transform_point3(centroid);
        if places
            .iter()
            .all(|(q, _)| q.distance(at) > diagonal_m / 2.0)
        {
            places.push((at, 0));
        }
    }
    let known = places.len();
    for p in coarse.iter().skip(POLISHED) {
        if p.fitness < params.min_fitness {
            continue;
        }
        let at = p.scene_from_object.transform_point3(centroid);
        match places
            .iter_mut()
            .position(|(q, _)| q.distance(at) <= diagonal_m / 2.0)
        {
            Some(i) if i >= known && places[i].1 < POLISHED_PER_OTHER_PLACE => {
                places[i].1 += 1;
                chosen.push(*p);
            }
            None if places.len() < known + OTHER_PLACES => {
                places.push((at, 1));
                chosen.push(*p);
            }
            Some(_) | None => {}
        }
    }
    chosen
}

/// Mean distance between the keypoints as two placements put them, metres.
pub(crate) fn keypoints_apart_m(object: &AnnotatedObject, a: &DAffine3, b: &DAffine3) -> f64 {
    let distances: Vec<f64> = object
        .keypoints
        .iter()
        .map(|k| {
            let p = DVec3::from_array(k.position_m);
            a.transform_point3(p).distance(b.transform_point3(p))
        })
        .collect();
    distances.iter().sum::<f64>() / distances.len().max(1) as f64
}

/// Why the best of `placements` is not trusted, if it is not.
fn judge(
    placements: &[Placement],
    object: &AnnotatedObject,
    voxel_m: f64,
    params: &TransferParams,
) -> Option<Doubt> {
    let Some(best) = placements.first() else {
        return Some(Doubt::NotFound);
    };
    if best.fitness < params.min_fitness {
        return Some(Doubt::LowFitness {
            fitness: best.fitness,
            minimum: params.min_fitness,
        });
    }
    let maximum_m = params.max_rmse_voxels * voxel_m;
    if best.inlier_rmse_m > maximum_m {
        return Some(Doubt::HighRmse {
            rmse_m: best.inlier_rmse_m,
            maximum_m,
        });
    }
    if best.covered < params.min_covered {
        return Some(Doubt::Uncovered {
            covered: best.covered,
            minimum: params.min_covered,
        });
    }
    let rivals: Vec<(&Placement, f64)> = placements[1..]
        .iter()
        .filter(|p| p.worse_than_best_z < params.min_better_z)
        .map(|p| {
            (
                p,
                keypoints_apart_m(object, &best.scene_from_object, &p.scene_from_object),
            )
        })
        .filter(|(_, apart)| *apart > params.keypoint_tolerance_m)
        .collect();
    let Some((runner_up, apart_m)) = rivals.first() else {
        return several_copies(placements, object, maximum_m, params);
    };
    Some(Doubt::Ambiguous {
        others: rivals.len(),
        fitness: best.fitness,
        runner_up_fitness: runner_up.fitness,
        apart_m: *apart_m,
    })
}

/// Why the best of `placements` is not trusted when others fit about as well elsewhere
/// (see [`TransferParams::copy_fitness_margin`]).
fn several_copies(
    placements: &[Placement],
    object: &AnnotatedObject,
    maximum_rmse_m: f64,
    params: &TransferParams,
) -> Option<Doubt> {
    let best = placements.first()?;
    let points: Vec<DVec3> = object
        .keypoints
        .iter()
        .map(|k| DVec3::from_array(k.position_m))
        .collect();
    let (lo, hi) = region_of(object, 0.0)?;
    let centre = points.iter().copied().sum::<DVec3>() / points.len().max(1) as f64;
    let apart_m = (hi - lo).length() / 2.0;
    let place = |p: &Placement| p.scene_from_object.transform_point3(centre);
    let mut places: Vec<&Placement> = vec![best];
    for p in &placements[1..] {
        let fits = p.fitness >= params.min_fitness
            && p.fitness >= best.fitness - params.copy_fitness_margin
            && p.inlier_rmse_m <= maximum_rmse_m;
        if fits && places.iter().all(|q| place(q).distance(place(p)) > apart_m) {
            places.push(p);
        }
    }
    let other = places.get(1)?;
    Some(Doubt::SeveralCopies {
        copies: places.len(),
        fitness: best.fitness,
        other_fitness: other.fitness,
    })
}

/// What the carried object records about where it came from (its `transfer` field).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TransferRecord {
    /// The sequence the keypoints came from.
    pub from: String,
    /// The object's instance there.
    pub from_instance: String,
    /// Maps the source recording's world into this one's, row-major 4×4.
    pub here_from_there: [[f64; 4]; 4],
    /// Share of the object's surface on this reconstruction's.
    pub fitness: f64,
    /// RMS distance between the surfaces, metres.
    pub inlier_rmse_m: f64,
    /// Which of the placements found this is, best first from 1 (another than 1 was
    /// chosen by a person in the window).
    pub placement: usize,
    /// Whether the placement is the best and was trusted without a look.
    pub confident: bool,
    /// Why not, when not.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub doubt: Option<String>,
    /// Pairs of points a person clicked on both surfaces that the placement was started
    /// from (then aligned by ICP); absent when the search found it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub point_pairs: Option<usize>,
}

/// The object with its keypoints (and saved normals) moved by the placement of `transfer`
/// at `rank` (0: the best), recording the transfer in its `transfer` field; `None` when
/// there is no such placement.
#[must_use]
pub fn carried_object(
    object: &AnnotatedObject,
    transfer: &Transfer,
    rank: usize,
    from: &str,
) -> Option<AnnotatedObject> {
    let placement = transfer.placements.get(rank)?;
    let doubt = transfer.doubt.as_ref();
    let motion = placement.scene_from_object;
    let mut carried = object.clone();
    for k in &mut carried.keypoints {
        k.position_m = motion
            .transform_point3(DVec3::from_array(k.position_m))
            .to_array();
        if let Some(n) = k.normal {
            k.normal = Some(motion.transform_vector3(DVec3::from_array(n)).to_array());
        }
    }
    let record = TransferRecord {
        from: from.to_owned(),
        from_instance: object.instance.clone(),
        here_from_there: crate::model::pose::pose_to_rows(&motion),
        fitness: placement.fitness,
        inlier_rmse_m: placement.inlier_rmse_m,
        placement: rank + 1,
        confident: doubt.is_none() && rank == 0 && placement.point_pairs == 0,
        doubt: doubt.map(ToString::to_string),
        point_pairs: (placement.point_pairs > 0).then_some(placement.point_pairs),
    };
    carried.extra.insert(
        "transfer".to_owned(),
        serde_json::to_value(record).unwrap_or_default(),
    );
    Some(carried)
}

/// The target's annotation already has an object of the carried instance.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("it already has object {instance:?} ({keypoints} keypoints); pass --force to replace it")]
pub struct AlreadyAnnotated {
    /// The instance.
    pub instance: String,
    /// Keypoints the object there has.
    pub keypoints: usize,
}

/// Adds `carried` to `annotation`: refused when an object of the same instance is there
/// already, unless `replace` (then it takes that object's place).
pub fn add_object(
    annotation: &mut Annotation,
    carried: AnnotatedObject,
    replace: bool,
) -> Result<(), AlreadyAnnotated> {
    match annotation
        .objects
        .iter()
        .position(|o| o.instance == carried.instance)
    {
        Some(i) if replace => {
            annotation.objects[i] = carried;
            Ok(())
        }
        Some(i) => Err(AlreadyAnnotated {
            instance: carried.instance,
            keypoints: annotation.objects[i].keypoints.len(),
        }),
        None => {
            annotation.objects.push(carried);
            Ok(())
        }
    }
}
