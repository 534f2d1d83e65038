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
fn region_of(object: &AnnotatedObject, margin_m: f64) -> Option<(DVec3, DVec3)> {
    let mut points = object
        .keypoints
        .iter()
        .map(|k| DVec3::from_array(k.position_m));
    let first = points.next()?;
    let (lo, hi) = points.fold((first, first), |(lo, hi), p| (lo.min(p), hi.max(p)));
    Some((lo - DVec3::splat(margin_m), hi + DVec3::splat(margin_m)))
}

/// Finds `object` (annotated on `from`) in `to`.
pub fn find_object(
    from: &Reconstruction,
    object: &AnnotatedObject,
    to: &Reconstruction,
    params: &TransferParams,
) -> Result<Transfer, CarryError> {
    let (lo, hi) = region_of(object, params.region_margin_m)
        .ok_or_else(|| CarryError::NoKeypoints(object.instance.clone()))?;
    let inside = |p: DVec3| p.cmpge(lo).all() && p.cmple(hi).all();
    // The voxel follows the surface's own extent, measured on a first coarse sampling.
    let rough = OrientedCloud::sample(from, params.register.max_voxel_m, inside);
    let (_, diagonal_m) = rough.centroid_and_diagonal_m();
    let voxel_m = voxel_for(diagonal_m, &params.register);
    let object_cloud = OrientedCloud::sample(from, voxel_m, inside);
    if object_cloud.len() < MIN_OBJECT_POINTS {
        return Err(CarryError::EmptyRegion {
            instance: object.instance.clone(),
            points: object_cloud.len(),
            needed: MIN_OBJECT_POINTS,
        });
    }
    let prepared = Prepared {
        voxel_m,
        object: object_cloud,
        scene: OrientedCloud::sample(to, voxel_m, |_| true),
    };
    let coarse = register(&prepared, &params.register);
    let fine_voxel_m = voxel_m / FINE_DIVISOR;
    let object_fine = OrientedCloud::sample(from, fine_voxel_m, inside);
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
    let candidates: Vec<Placement> = coarse.iter().take(POLISHED).copied().collect();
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

/// Mean distance between the keypoints as two placements put them, metres.
fn keypoints_apart_m(object: &AnnotatedObject, a: &DAffine3, b: &DAffine3) -> f64 {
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
    let (runner_up, apart_m) = rivals.first()?;
    Some(Doubt::Ambiguous {
        others: rivals.len(),
        fitness: best.fitness,
        runner_up_fitness: runner_up.fitness,
        apart_m: *apart_m,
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
        confident: doubt.is_none() && rank == 0,
        doubt: doubt.map(ToString::to_string),
    };
    carried.extra.insert(
        "transfer".to_owned(),
        serde_json::to_value(record).unwrap_or_default(),
    );
    Some(carried)
}

/// Adds `carried` to `annotation`: refused when an object of the same instance is there
/// already, unless `replace` (then it takes that object's place).
pub fn add_object(
    annotation: &mut Annotation,
    carried: AnnotatedObject,
    replace: bool,
) -> Result<(), String> {
    match annotation
        .objects
        .iter()
        .position(|o| o.instance == carried.instance)
    {
        Some(i) if replace => {
            annotation.objects[i] = carried;
            Ok(())
        }
        Some(i) => Err(format!(
            "it already has object {:?} ({} keypoints); pass --force to replace it",
            carried.instance,
            annotation.objects[i].keypoints.len()
        )),
        None => {
            annotation.objects.push(carried);
            Ok(())
        }
    }
}
