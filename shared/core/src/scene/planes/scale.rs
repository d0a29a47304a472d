//! Scale calibration of the background against the foreground (paper Sec. 3.2).

use super::fit::{BackgroundResult, PlaneLabel, PlanesError};
use crate::geom::camera::PinholeCamera;
use crate::geom::plane::Plane;
use glam::Vec2;

/// One foreground object's contact with the support: the pixels where it touches the support
/// (e.g. the bottom pixels of its mask) and its depth there from the foreground geometry.
#[derive(Debug, Clone, PartialEq)]
pub struct ContactObservation {
    pub pixels: Vec<Vec2>,
    pub depth_m: f32,
}

/// Output of [`calibrate_background_scale`].
#[derive(Debug, Clone, PartialEq)]
pub struct ScaleCalibration {
    /// Multiply background geometry (about the camera centre) by this.
    pub scale: f32,
    /// Foreground / background depth ratio per observation (`NaN` where no plane was hit).
    pub per_object: Vec<f32>,
}

/// Calibrates the background's scale against the foreground depth (paper Sec. 3.2).
///
/// Rule (ours; the paper does not spell it out): for each object, the rays through its contact
/// pixels are intersected with the nearest support plane (floor or table; any plane when there
/// is none); the ratio of the object's contact depth to the median intersected depth is the
/// object's scale estimate, and the background scale is the median over objects. Scaling about
/// the camera centre keeps every plane's projection (and so its texture) unchanged.
///
/// # Errors
/// [`PlanesError::NoContactHit`] when no ray meets a plane.
pub fn calibrate_background_scale(
    result: &BackgroundResult,
    camera: &PinholeCamera,
    contacts: &[ContactObservation],
) -> Result<ScaleCalibration, PlanesError> {
    let supports: Vec<&Plane> = {
        let s: Vec<&Plane> = result
            .planes
            .iter()
            .filter(|p| matches!(p.label, PlaneLabel::Floor | PlaneLabel::Table))
            .map(|p| &p.plane)
            .collect();
        if s.is_empty() {
            result.planes.iter().map(|p| &p.plane).collect()
        } else {
            s
        }
    };
    let mut per_object = Vec::with_capacity(contacts.len());
    for c in contacts {
        let mut depths: Vec<f32> = c
            .pixels
            .iter()
            .filter_map(|px| {
                let dir = camera.unproject(*px, 1.0);
                supports.iter().filter_map(|p| p.intersect_ray(dir)).min_by(|a, b| a.total_cmp(b))
            })
            .collect();
        if depths.is_empty() || c.depth_m.is_nan() || c.depth_m <= 0.0 {
            per_object.push(f32::NAN);
            continue;
        }
        depths.sort_by(|a, b| a.total_cmp(b));
        per_object.push(c.depth_m / depths[depths.len() / 2]);
    }
    let mut ok: Vec<f32> = per_object.iter().copied().filter(|r| r.is_finite()).collect();
    if ok.is_empty() {
        return Err(PlanesError::NoContactHit);
    }
    ok.sort_by(|a, b| a.total_cmp(b));
    Ok(ScaleCalibration { scale: ok[ok.len() / 2], per_object })
}

/// Scales the background about the camera centre (planes, denoised points and meshes).
///
/// # Errors
/// [`PlanesError::BadScale`] for a non-positive or non-finite scale.
pub fn apply_background_scale(result: &mut BackgroundResult, scale: f32) -> Result<(), PlanesError> {
    if !(scale.is_finite() && scale > 0.0) {
        return Err(PlanesError::BadScale(scale));
    }
    for p in &mut result.planes {
        p.plane.offset *= scale;
        p.rms_m *= scale;
        p.points.iter_mut().for_each(|q| *q *= scale);
        p.mesh.positions.iter_mut().for_each(|q| *q *= scale);
    }
    Ok(())
}
