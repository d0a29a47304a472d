//! The camera set used for texturing (paper Sec. 3.3): 6 principal views with weight 1 and 4
//! oblique views with weight 0.1, all looking at the centre of the object's bounding box.
//!
//! Conventions: the object frame is glTF's (y up, the asset's front faces +z). Azimuth is
//! measured about +y from +z towards +x (azimuth 0 = camera in front of the object on +z, 90 =
//! on +x); elevation is positive above the object (+90 = looking straight down from +y).
//! Cameras are OpenCV pinhole cameras (x right, y down, z forward), so
//! `camera_from_object * p_in_object = p_in_camera`.
//!
//! The paper lists the oblique views as "elevations -20/+20 deg, azimuths 45/135/225/325 deg"
//! without saying how they pair. We pair them alternately (+20 at 45, -20 at 135, +20 at 225,
//! -20 at 325), so every oblique view looks from a different quadrant and from above and below
//! equally. The paper writes 325 where 315 would be the symmetric choice; the default follows
//! the paper (325) and [`ViewSetConfig::symmetric`] gives 315. Both are configuration.
//!
//! ```
//! use zeroscene_core::texturing::views::{default_views, ViewSetConfig};
//! use glam::Vec3;
//! let views = default_views(&ViewSetConfig::default(), Vec3::splat(-1.0), Vec3::splat(1.0)).unwrap();
//! assert_eq!(views.len(), 10);
//! // Every camera looks at the centre: it projects to the principal point.
//! for v in &views {
//!     let px = v.camera.project(v.camera_from_object.transform_point3(Vec3::ZERO)).unwrap();
//!     assert!((px.x - v.camera.cx).abs() < 1e-3 && (px.y - v.camera.cy).abs() < 1e-3);
//! }
//! ```

use crate::geom::camera::PinholeCamera;
use glam::{Mat3, Mat4, Vec3};
use serde::{Deserialize, Serialize};

/// One view direction of the texturing camera set.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ViewDirection {
    pub azimuth_deg: f32,
    pub elevation_deg: f32,
    /// Weight of this view's confidence in the back-projection.
    pub weight: f32,
}

/// The camera set of paper Sec. 3.3 and how the cameras frame the object.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ViewSetConfig {
    /// The views. Default: 6 principal views (front, right, back, left, top, bottom) with weight
    /// 1, then 4 oblique views (45, +20), (135, -20), (225, +20), (325, -20) with weight 0.1
    /// (paper Sec. 3.3; the pairing and 325 are discussed in the module docs).
    pub directions: Vec<ViewDirection>,
    /// Vertical field of view (degrees). The paper does not give one; 30 deg keeps perspective
    /// foreshortening small while staying a pinhole camera.
    pub fov_y_deg: f32,
    /// Image side (pixels; images are square). Default 1024.
    pub resolution: u32,
    /// The bounding sphere fills this fraction of the image height (< 1 leaves a margin).
    pub fill_fraction: f32,
}

/// Weight of the 6 principal views (paper Sec. 3.3).
pub const PRINCIPAL_VIEW_WEIGHT: f32 = 1.0;
/// Weight of the 4 oblique views (paper Sec. 3.3).
pub const OBLIQUE_VIEW_WEIGHT: f32 = 0.1;

impl ViewSetConfig {
    /// The paper's 10 views with the given fourth oblique azimuth (325 as written, 315 symmetric).
    pub fn with_last_oblique_azimuth(last_azimuth_deg: f32) -> Self {
        let principal = [(0.0, 0.0), (90.0, 0.0), (180.0, 0.0), (270.0, 0.0), (0.0, 90.0), (0.0, -90.0)];
        let oblique = [(45.0, 20.0), (135.0, -20.0), (225.0, 20.0), (last_azimuth_deg, -20.0)];
        let mut directions: Vec<ViewDirection> = principal
            .iter()
            .map(|&(azimuth_deg, elevation_deg)| ViewDirection {
                azimuth_deg,
                elevation_deg,
                weight: PRINCIPAL_VIEW_WEIGHT,
            })
            .collect();
        directions.extend(oblique.iter().map(|&(azimuth_deg, elevation_deg)| ViewDirection {
            azimuth_deg,
            elevation_deg,
            weight: OBLIQUE_VIEW_WEIGHT,
        }));
        Self { directions, fov_y_deg: 30.0, resolution: 1024, fill_fraction: 0.9 }
    }

    /// The symmetric variant: the fourth oblique view at azimuth 315 instead of the paper's 325.
    pub fn symmetric() -> Self {
        Self::with_last_oblique_azimuth(315.0)
    }
}

impl Default for ViewSetConfig {
    /// The paper's set as written (fourth oblique azimuth 325 deg).
    fn default() -> Self {
        Self::with_last_oblique_azimuth(325.0)
    }
}

/// A posed camera of the set.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct View {
    pub camera: PinholeCamera,
    /// Rigid transform (rotation + translation) from the object frame to the OpenCV camera frame.
    pub camera_from_object: Mat4,
    pub camera_position_in_object: Vec3,
    pub weight: f32,
    /// Near and far distances (metres along the optical axis) that enclose the object.
    pub near_m: f32,
    pub far_m: f32,
}

/// Errors building a view set.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ViewError {
    #[error("the object's bounds are empty or not finite")]
    BadBounds,
    #[error("bad view set configuration: {0}")]
    BadConfig(&'static str),
}

/// A look-at camera pose: OpenCV frame at `eye`, +z towards `target`, image "down" (+y) as close
/// to `-up` as possible. Returns `camera_from_object`.
pub fn look_at_opencv(eye: Vec3, target: Vec3, up: Vec3) -> Mat4 {
    let forward = (target - eye).normalize_or(Vec3::NEG_Z);
    // Fall back to another up vector when looking along `up`.
    let up = if forward.cross(up).length_squared() < 1e-8 {
        Vec3::NEG_Z.cross(forward).cross(forward).normalize_or(Vec3::Z)
    } else {
        up
    };
    let right = forward.cross(up).normalize_or(Vec3::X);
    let down = forward.cross(right);
    // Rows of the rotation camera_from_object are the camera axes in object coordinates.
    let rotation = Mat3::from_cols(right, down, forward).transpose();
    let translation = -(rotation * eye);
    Mat4::from_cols(
        rotation.x_axis.extend(0.0),
        rotation.y_axis.extend(0.0),
        rotation.z_axis.extend(0.0),
        translation.extend(1.0),
    )
}

/// Unit direction from the object centre towards a camera at the given azimuth/elevation.
pub fn direction_to_camera(azimuth_deg: f32, elevation_deg: f32) -> Vec3 {
    let (az, el) = (azimuth_deg.to_radians(), elevation_deg.to_radians());
    Vec3::new(el.cos() * az.sin(), el.sin(), el.cos() * az.cos())
}

/// The cameras of `config` framing the box `[bounds_min, bounds_max]` (object frame).
///
/// # Errors
/// [`ViewError::BadBounds`] for an empty or non-finite box, [`ViewError::BadConfig`] for a zero
/// resolution, a field of view outside (0, 180) deg or a non-positive fill fraction.
pub fn default_views(config: &ViewSetConfig, bounds_min: Vec3, bounds_max: Vec3) -> Result<Vec<View>, ViewError> {
    if !(bounds_min.is_finite() && bounds_max.is_finite()) || bounds_min.cmpgt(bounds_max).any() {
        return Err(ViewError::BadBounds);
    }
    if config.resolution == 0 {
        return Err(ViewError::BadConfig("resolution must be positive"));
    }
    if !(config.fov_y_deg > 0.0 && config.fov_y_deg < 180.0) {
        return Err(ViewError::BadConfig("fov_y_deg must be in (0, 180)"));
    }
    if !(config.fill_fraction > 0.0 && config.fill_fraction.is_finite()) {
        return Err(ViewError::BadConfig("fill_fraction must be positive"));
    }
    let centre = 0.5 * (bounds_min + bounds_max);
    let radius = (0.5 * (bounds_max - bounds_min).length()).max(1e-6);
    let half_fov = 0.5 * config.fov_y_deg.to_radians();
    // The sphere's silhouette half-angle is asin(r / d); make it fill_fraction of the half fov.
    let distance = radius / (config.fill_fraction * half_fov).sin().max(1e-6);
    let camera = PinholeCamera::from_fov_y(config.fov_y_deg.to_radians(), config.resolution, config.resolution);
    let near_m = (distance - 1.5 * radius).max(1e-3 * distance);
    let far_m = distance + 1.5 * radius;
    Ok(config
        .directions
        .iter()
        .map(|d| {
            let eye = centre + distance * direction_to_camera(d.azimuth_deg, d.elevation_deg);
            View {
                camera,
                camera_from_object: look_at_opencv(eye, centre, Vec3::Y),
                camera_position_in_object: eye,
                weight: d.weight,
                near_m,
                far_m,
            }
        })
        .collect())
}

fn rows(m: &Mat4) -> [[f32; 4]; 4] {
    m.transpose().to_cols_array_2d()
}

/// The JSON form of a view used by the texture-edit API (a client rebuilds the [`View`] with
/// [`view_from_json`] and back-projects on its own GPU): `camera_from_object` and
/// `world_from_camera` as row-major 4x4 ("world" = the mesh's own frame, OpenCV camera axes),
/// `camera_position`, intrinsics `fx fy cx cy`, `fov_y_deg`, `width`, `height`, `near_m`,
/// `far_m`, `weight`.
pub fn view_to_json(view: &View) -> serde_json::Value {
    let c = &view.camera;
    serde_json::json!({
        "weight": view.weight,
        "camera_from_object": rows(&view.camera_from_object),
        "world_from_camera": rows(&view.camera_from_object.inverse()),
        "camera_position": view.camera_position_in_object.to_array(),
        "fov_y_deg": c.fov_y_rad().to_degrees(),
        "fx": c.fx, "fy": c.fy, "cx": c.cx, "cy": c.cy,
        "width": c.width, "height": c.height,
        "near_m": view.near_m, "far_m": view.far_m,
    })
}

/// Reads [`view_to_json`]'s form back (extra fields are ignored).
///
/// # Errors
/// [`ViewError::BadConfig`] when a field is missing or not a finite number, the size is zero,
/// or the focal lengths or the near/far range are not positive.
pub fn view_from_json(v: &serde_json::Value) -> Result<View, ViewError> {
    let num = |k: &str| v.get(k).and_then(serde_json::Value::as_f64).map(|x| x as f32).filter(|x| x.is_finite());
    let int =
        |k: &str| v.get(k).and_then(serde_json::Value::as_u64).and_then(|x| u32::try_from(x).ok()).filter(|&x| x > 0);
    let bad = ViewError::BadConfig(
        "a view needs finite fx, fy, cx, cy, near_m, far_m, weight, camera_from_object and a positive width and height",
    );
    let m: [[f32; 4]; 4] =
        v.get("camera_from_object").cloned().and_then(|m| serde_json::from_value(m).ok()).ok_or(bad.clone())?;
    let camera_from_object = Mat4::from_cols_array_2d(&m).transpose();
    if !camera_from_object.is_finite() {
        return Err(bad);
    }
    let (fx, fy, cx, cy) = (
        num("fx").ok_or(bad.clone())?,
        num("fy").ok_or(bad.clone())?,
        num("cx").ok_or(bad.clone())?,
        num("cy").ok_or(bad.clone())?,
    );
    let (width, height) = (int("width").ok_or(bad.clone())?, int("height").ok_or(bad.clone())?);
    let (near_m, far_m, weight) =
        (num("near_m").ok_or(bad.clone())?, num("far_m").ok_or(bad.clone())?, num("weight").ok_or(bad.clone())?);
    if fx <= 0.0 || fy <= 0.0 || near_m <= 0.0 || far_m <= near_m {
        return Err(bad);
    }
    Ok(View {
        camera: PinholeCamera::new(fx, fy, cx, cy, width, height),
        camera_from_object,
        camera_position_in_object: v
            .get("camera_position")
            .cloned()
            .and_then(|p| serde_json::from_value::<[f32; 3]>(p).ok())
            .map(Vec3::from_array)
            .filter(|p| p.is_finite())
            .unwrap_or_else(|| camera_from_object.inverse().transform_point3(Vec3::ZERO)),
        weight,
        near_m,
        far_m,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn views_round_trip_through_the_api_json() {
        let views = default_views(
            &ViewSetConfig { resolution: 96, ..Default::default() },
            Vec3::splat(-0.2),
            Vec3::new(0.3, 0.1, 0.2),
        )
        .unwrap();
        for v in &views {
            let back = view_from_json(&view_to_json(v)).unwrap();
            assert_eq!(back.camera, v.camera);
            assert!(back.camera_from_object.abs_diff_eq(v.camera_from_object, 1e-6));
            assert!((back.camera_position_in_object - v.camera_position_in_object).length() < 1e-4);
            assert_eq!((back.weight, back.near_m, back.far_m), (v.weight, v.near_m, v.far_m));
        }
        let mut j = view_to_json(&views[0]);
        j["width"] = serde_json::json!(0);
        assert!(view_from_json(&j).is_err());
        assert!(view_from_json(&serde_json::json!({"fx": 1.0})).is_err());
    }

    #[test]
    fn default_set_is_the_papers() {
        let c = ViewSetConfig::default();
        assert_eq!(c.directions.len(), 10);
        assert_eq!(c.directions.iter().filter(|d| d.weight == 1.0).count(), 6);
        assert_eq!(c.directions.iter().filter(|d| d.weight == 0.1).count(), 4);
        assert_eq!(c.directions[9].azimuth_deg, 325.0);
        assert_eq!(ViewSetConfig::symmetric().directions[9].azimuth_deg, 315.0);
    }

    #[test]
    fn cameras_are_rigid_look_at_the_centre_and_see_the_whole_box() {
        let (lo, hi) = (Vec3::new(-1.0, 0.0, -0.5), Vec3::new(1.0, 2.0, 0.5));
        let views = default_views(&ViewSetConfig::default(), lo, hi).unwrap();
        for v in &views {
            let r = Mat3::from_mat4(v.camera_from_object);
            assert!((r * r.transpose() - Mat3::IDENTITY).abs_diff_eq(Mat3::ZERO, 1e-5));
            assert!((r.determinant() - 1.0).abs() < 1e-5);
            let eye_in_cam = v.camera_from_object.transform_point3(v.camera_position_in_object);
            assert!(eye_in_cam.length() < 1e-4);
            for corner in 0..8 {
                let p = Vec3::new(
                    if corner & 1 == 0 { lo.x } else { hi.x },
                    if corner & 2 == 0 { lo.y } else { hi.y },
                    if corner & 4 == 0 { lo.z } else { hi.z },
                );
                let pc = v.camera_from_object.transform_point3(p);
                assert!(pc.z > v.near_m && pc.z < v.far_m);
                let px = v.camera.project(pc).unwrap();
                assert!(v.camera.contains(px), "corner {corner} outside the image: {px:?}");
            }
        }
    }

    #[test]
    fn front_view_has_y_up_in_the_image() {
        let views = default_views(&ViewSetConfig::default(), Vec3::splat(-1.0), Vec3::splat(1.0)).unwrap();
        let front = &views[0];
        assert!(front.camera_position_in_object.z > 0.0);
        let top = front.camera.project(front.camera_from_object.transform_point3(Vec3::Y)).unwrap();
        assert!(top.y < front.camera.cy, "object +y appears above the centre");
        let right = front.camera.project(front.camera_from_object.transform_point3(Vec3::X)).unwrap();
        assert!(right.x > front.camera.cx, "object +x appears right of the centre (camera on +z)");
    }
}
