//! Everything fixed over a run ([`Prepared`]): subsampled model and target, their indices, the
//! 2D target, the observed pixels and the initial translation and scale.

use super::config::{LayoutConfig, NnSearch, ScaleInit, TranslationInit};
use super::loss::{KiddoTrees, Prepared, Projector};
use super::problem::{LayoutError, LayoutProblem, Occlusion};
use super::support::Support;
use crate::geom::camera::{PinholeCamera, MIN_DEPTH_M};
use crate::geom::depth::{backproject_mask, BackprojectConfig};
use crate::geom::mesh::bounds_of;
use crate::geom::nn::{ExactIndex2, ExactIndex3, KdTree2, KdTree3};
use crate::geom::pointcloud::{centroid, covariance, estimate_normals, median_spacing, PointSet};
use crate::geom::sampling::subsample;
use glam::{Vec2, Vec3};

impl Prepared {
    pub(super) fn new(problem: &LayoutProblem<'_>, config: &LayoutConfig) -> Result<Self, LayoutError> {
        problem.model.validate().map_err(LayoutError::Model)?;
        PointSet::new(problem.target.to_vec()).validate().map_err(LayoutError::Target)?;
        let model = subsample(problem.model, config.model_points, config.seed ^ 0x6d6f_6465_6c00);
        let target_set =
            subsample(&PointSet::new(problem.target.to_vec()), config.target_points, config.seed ^ 0x7461_7267_6574);
        let target = target_set.points;
        if target.iter().any(|p| p.z <= MIN_DEPTH_M) {
            return Err(LayoutError::TargetBehindCamera);
        }
        if let Some(occ) = problem.occlusion {
            let n = (problem.camera.width as usize) * (problem.camera.height as usize);
            if occ.depth.width != problem.camera.width
                || occ.depth.height != problem.camera.height
                || occ.instance_mask.len() != n
            {
                return Err(LayoutError::OcclusionSize);
            }
        }
        let model_centroid = centroid(&model.points).unwrap_or(Vec3::ZERO);
        let x: Vec<Vec3> = model.points.iter().map(|&p| p - model_centroid).collect();
        let normals = if model.has_normals() {
            model.normals.clone()
        } else if (config.visibility.enabled || config.refine.enabled) && config.visibility.use_normals && x.len() >= 4
        {
            estimate_normals(&x, 12)?
        } else {
            Vec::new()
        };
        let model_index = ExactIndex3::from_vec3(&x)?;
        let spacing = median_spacing(&x)?;
        let target_index = ExactIndex3::from_vec3(&target)?;
        let proj = Projector::new(&problem.camera, config.units_2d);
        let target_2d: Vec<Vec2> = target.iter().map(|&p| proj.project(p)).collect();
        let target_2d_index = if config.lambda_2d > 0.0 { Some(ExactIndex2::from_vec2(&target_2d)?) } else { None };
        let kiddo = match config.nn_search {
            NnSearch::Batched => None,
            NnSearch::Kiddo => Some(KiddoTrees {
                model: KdTree3::new(&x)?,
                target: KdTree3::new(&target)?,
                target_2d: if config.lambda_2d > 0.0 { Some(KdTree2::new(&target_2d)?) } else { None },
            }),
        };

        let t_centroid = centroid(&target).unwrap_or(Vec3::Z);
        let s0 = match config.scale_init {
            ScaleInit::Fixed(s) => s,
            ScaleInit::BoundingBoxDiagonal => {
                let d = |pts: &[Vec3]| bounds_of(pts).map_or(0.0, |(lo, hi)| (hi - lo).length());
                ratio(d(&target), d(&x))
            }
            ScaleInit::Pca => {
                let r = |pts: &[Vec3]| {
                    covariance(pts).map_or(0.0, |c| (c.x_axis.x + c.y_axis.y + c.z_axis.z).max(0.0).sqrt())
                };
                ratio(r(&target), r(&x))
            }
        };
        let observed_pixels = |points: &[Vec3], dilate: i64| {
            problem.occlusion.map(|_| {
                let cam = &problem.camera;
                let (w, h) = (i64::from(cam.width), i64::from(cam.height));
                let mut obs = vec![false; (cam.width as usize) * (cam.height as usize)];
                for &q in points {
                    if let Some(px) = cam.project(q) {
                        let (xi, yi) = (px.x.round() as i64, px.y.round() as i64);
                        for dy in -dilate..=dilate {
                            for dx in -dilate..=dilate {
                                let (xx, yy) = (xi + dx, yi + dy);
                                if xx >= 0 && yy >= 0 && xx < w && yy < h {
                                    obs[(yy * w + xx) as usize] = true;
                                }
                            }
                        }
                    }
                }
                obs
            })
        };
        let full_target = match problem.occlusion {
            Some(occ) if config.refine.enabled && config.refine.full_mask_target => {
                full_mask_target(&problem.camera, &occ, config)?
            }
            _ => None,
        };
        let observed = observed_pixels(problem.target, 1);
        let (refine_target, observed_strict) = match full_target {
            Some((points, index, pixels)) => (Some((points, index)), Some(pixels)),
            None if config.refine.enabled => (None, observed_pixels(problem.target, 0)),
            None => (None, None),
        };
        let silhouette = match (problem.occlusion, config.refine.enabled && config.refine.silhouette) {
            (Some(occ), true) => {
                let cam = &problem.camera;
                let w = cam.width as usize;
                let mut px: Vec<Vec2> = occ
                    .instance_mask
                    .iter()
                    .enumerate()
                    .filter(|(_, &m)| m)
                    .map(|(i, _)| proj.project(cam.unproject(Vec2::new((i % w) as f32, (i / w) as f32), 1.0)))
                    .collect();
                if px.len() > config.target_points {
                    // A seeded subset, as for the target points.
                    let subset = subsample(
                        &PointSet::new(px.iter().map(|u| u.extend(0.0)).collect()),
                        config.target_points,
                        config.seed ^ 0x7369_6c68,
                    );
                    px = subset.points.iter().map(|p| p.truncate()).collect();
                }
                if px.is_empty() {
                    None
                } else {
                    let index = ExactIndex2::from_vec2(&px)?;
                    Some((px, index))
                }
            }
            _ => None,
        };
        let support = match problem.occlusion {
            Some(occ @ Occlusion { support: Some(plane), .. })
                if config.refine.enabled && config.refine.support_weight > 0.0 =>
            {
                let points = refine_target.as_ref().map_or(target.as_slice(), |(t, _)| t.as_slice());
                let scene = (occ.depth, occ.instance_mask, &problem.camera);
                Support::new(plane, points, &x, Some(scene), &config.refine)
            }
            _ => None,
        };
        let radius = x.iter().map(|p| p.length()).fold(0.0f32, f32::max) * s0;
        let t0 = match config.translation_init {
            TranslationInit::TargetCentroid => {
                t_centroid + t_centroid.normalize_or(Vec3::Z) * (config.init_push_back * radius)
            }
            TranslationInit::AssetFrame => model_centroid,
        };
        Ok(Self {
            x,
            normals,
            model_index,
            model_centroid,
            spacing,
            target,
            target_index,
            target_2d,
            target_2d_index,
            kiddo,
            observed,
            observed_strict,
            refine_target,
            silhouette,
            support,
            proj,
            camera: problem.camera,
            t0,
            s0,
        })
    }
}

/// Every pixel of the instance mask with depth, back-projected (a seeded subset of at most
/// `target_points`), its index, and those pixels (all of them, the observed set); `None` when
/// there are fewer than 4 such pixels.
#[allow(clippy::type_complexity)]
fn full_mask_target(
    cam: &PinholeCamera,
    occ: &Occlusion<'_>,
    config: &LayoutConfig,
) -> Result<Option<(Vec<Vec3>, ExactIndex3, Vec<bool>)>, LayoutError> {
    let w = cam.width as usize;
    let mut observed = vec![false; occ.instance_mask.len()];
    let mut points = Vec::new();
    if config.refine.filter_full_target {
        let filter = BackprojectConfig { erode_px: 0, min_points: 1, ..BackprojectConfig::default() };
        if let Ok(kept) = backproject_mask(occ.depth, cam, occ.instance_mask, &filter) {
            for q in kept {
                if let Some(px) = cam.project(q) {
                    let (x, y) = (px.x.round() as i64, px.y.round() as i64);
                    if x >= 0 && y >= 0 && x < i64::from(cam.width) && y < i64::from(cam.height) {
                        observed[(y as usize) * w + x as usize] = true;
                        points.push(q);
                    }
                }
            }
        }
    } else {
        for (i, _) in occ.instance_mask.iter().enumerate().filter(|(_, &m)| m) {
            let (x, y) = ((i % w) as i64, (i / w) as i64);
            if let Some(d) = occ.depth.valid_at(x, y).filter(|&d| d > MIN_DEPTH_M) {
                observed[i] = true;
                points.push(cam.unproject(Vec2::new(x as f32, y as f32), d));
            }
        }
    }
    if points.len() < 4 {
        return Ok(None);
    }
    let points = subsample(&PointSet::new(points), config.target_points, config.seed ^ 0x6675_6c6c).points;
    let index = ExactIndex3::from_vec3(&points)?;
    Ok(Some((points, index, observed)))
}

fn ratio(a: f32, b: f32) -> f32 {
    if a > 0.0 && b > 0.0 && (a / b).is_finite() {
        a / b
    } else {
        1.0
    }
}
