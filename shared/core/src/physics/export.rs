//! What a simulator needs of a settled scene: per object its collider, mass properties and
//! provenance, the static supports and gravity; the GLB physics extensions and the URDF / MJCF
//! writers read this.

use super::relations::{Provenance, SupportPlane};
use super::settle::SettleReport;
use crate::geom::hull::{ConvexHull, MassProperties};
use crate::scene::Scene;
use glam::{DMat3, DVec3, Mat3, Quat, Vec3};
use serde::{Deserialize, Serialize};

/// Standard gravity (m/s^2) that the exports scale [`ScenePhysics::down`] by.
pub const GRAVITY_M_S2: f32 = 9.81;
/// Coulomb friction of every collider in the exports (static; wood or plastic on wood).
pub const STATIC_FRICTION: f32 = 0.8;
/// Sliding friction of every collider in the exports.
pub const DYNAMIC_FRICTION: f32 = 0.6;
/// Restitution of every collider in the exports (household objects barely bounce).
pub const RESTITUTION: f32 = 0.05;
/// Thickness of the static box that stands for a support plane in the exports (m): the box's
/// top face lies on the plane, the box below it (behind it, for walls).
pub const SUPPORT_BOX_THICKNESS_M: f32 = 0.05;

/// Density used when a label has no entry in [`density_for_label`] (kg/m^3): a filled
/// household object (between wood, ~600, and plastics, ~1,000).
pub const DEFAULT_DENSITY_KG_M3: f32 = 700.0;

/// Density for an object label (kg/m^3): a few common tabletop classes by name, else
/// [`DEFAULT_DENSITY_KG_M3`]. Colliders of generated objects are filled (solid), so these are
/// densities of the filled shape, lower than the material's for hollow things (cups, cans).
pub fn density_for_label(label: &str) -> f32 {
    let l = label.to_ascii_lowercase();
    let table: [(&str, f32); 12] = [
        ("can", 350.0),
        ("bottle", 400.0),
        ("cup", 300.0),
        ("mug", 350.0),
        ("bowl", 300.0),
        ("box", 250.0),
        ("book", 700.0),
        ("brick", 150.0),
        ("banana", 950.0),
        ("apple", 800.0),
        ("vase", 500.0),
        ("drill", 900.0),
    ];
    table.iter().find(|(k, _)| l.contains(k)).map(|(_, d)| *d).unwrap_or(DEFAULT_DENSITY_KG_M3)
}

/// One dynamic body.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BodyPhysics {
    /// Scene asset id.
    pub id: String,
    pub name: String,
    pub provenance: Provenance,
    /// Collider in the asset's own frame (apply the asset's pose, scale included).
    pub collider: ConvexHull,
    pub density_kg_m3: f32,
    /// Of the collider posed in the scene (metres, kg), centre and inertia in the scene frame.
    pub mass: MassProperties,
    pub rests_on: Option<String>,
}

/// The physics of a scene.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScenePhysics {
    /// Unit gravity in the scene frame (OpenCV input camera frame).
    pub down: Vec3,
    pub gravity_source: String,
    pub bodies: Vec<BodyPhysics>,
    /// Static planes (floor, table, walls), scene frame.
    pub supports: Vec<SupportPlane>,
}

impl ScenePhysics {
    /// From a settle (or measure) report on `scene`; `label_of(asset id)` names an object's
    /// class for its density (e.g. the instance's label), `None` for the default.
    pub fn from_report(scene: &Scene, report: &SettleReport, label_of: &dyn Fn(&str) -> Option<String>) -> Self {
        let mut bodies = Vec::new();
        for (b, collider) in report.bodies.iter().zip(&report.colliders) {
            let (Some(collider), Some(asset)) = (collider, scene.assets.iter().find(|a| a.id == b.id)) else {
                continue;
            };
            let density = label_of(&b.id).map(|l| density_for_label(&l)).unwrap_or(DEFAULT_DENSITY_KG_M3);
            let posed = collider.transformed(|p| asset.camera_from_object.transform_point(p));
            let mass = crate::geom::hull::mass_properties(&posed.vertices, &posed.mesh_indices(), density);
            bodies.push(BodyPhysics {
                id: b.id.clone(),
                name: b.name.clone(),
                provenance: b.provenance,
                collider: collider.clone(),
                density_kg_m3: density,
                mass,
                rests_on: b.rests_on.clone(),
            });
        }
        Self {
            down: report.graph.down,
            gravity_source: report.graph.gravity_source.clone(),
            bodies,
            supports: report.supports.clone(),
        }
    }
}

/// A static box standing for a support plane in the exports: glTF's `KHR_implicit_shapes` has
/// no infinite plane, and a finite box covering the plane's mesh is what every simulator takes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SupportBox {
    /// Box centre, scene frame (OpenCV).
    pub center: Vec3,
    /// Box axes in the scene frame: local +y is the plane's normal (up, or away from a wall).
    pub rotation: Quat,
    /// Full extents along the local x, y (the thickness) and z axes (m).
    pub size: Vec3,
}

/// The box of `support`: its mesh (the background asset with the support's id) projected on the
/// plane gives the extents along two in-plane axes, the thickness is
/// [`SUPPORT_BOX_THICKNESS_M`] below the plane. Without that asset (or with a degenerate mesh)
/// the box is 10 m square around the point of the plane nearest the camera.
pub fn support_box(scene: &Scene, support: &SupportPlane) -> SupportBox {
    let n = support.plane.normal.normalize_or(Vec3::NEG_Y);
    let u = n.any_orthonormal_vector();
    let w = u.cross(n);
    let rotation = Quat::from_mat3(&Mat3::from_cols(u, n, w)).normalize();
    let origin = -support.plane.offset * n;
    let points: Vec<Vec3> = scene
        .assets
        .iter()
        .filter(|a| a.id == support.id)
        .flat_map(|a| a.mesh.positions.iter().map(|p| a.camera_from_object.transform_point(*p)))
        .filter(|p| p.is_finite())
        .collect();
    let (mut lo, mut hi) = (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY));
    for p in &points {
        let q = Vec3::new(u.dot(*p - origin), 0.0, w.dot(*p - origin));
        lo = lo.min(q);
        hi = hi.max(q);
    }
    let extent = hi - lo;
    let (lo, hi) = if points.is_empty() || extent.x < 1e-3 || extent.z < 1e-3 {
        (Vec3::new(-5.0, 0.0, -5.0), Vec3::new(5.0, 0.0, 5.0))
    } else {
        (lo, hi)
    };
    let mid = 0.5 * (lo + hi);
    let t = SUPPORT_BOX_THICKNESS_M;
    SupportBox {
        center: origin + u * mid.x + w * mid.z - n * (0.5 * t),
        rotation,
        size: Vec3::new(hi.x - lo.x, t, hi.z - lo.z),
    }
}

/// Principal moments and axes of a symmetric inertia tensor: `(d, q)` with
/// `inertia = R(q) diag(d) R(q)^T`, `q` a proper rotation (cyclic Jacobi in f64, Golub & Van
/// Loan, *Matrix Computations*, 8.5). This is the form of glTF's `inertiaDiagonal` +
/// `inertiaOrientation` and of MJCF's `diaginertia` + `quat`.
pub fn principal_inertia(inertia: Mat3) -> (Vec3, Quat) {
    let m = inertia.as_dmat3();
    let mut a = [[0.0f64; 3]; 3];
    for (i, row) in a.iter_mut().enumerate() {
        for (j, x) in row.iter_mut().enumerate() {
            // Row i, column j, symmetrised.
            *x = 0.5 * (m.col(j)[i] + m.col(i)[j]);
        }
    }
    let mut v = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0f64]];
    let scale = a.iter().flatten().map(|x| x.abs()).fold(0.0, f64::max);
    for _ in 0..64 {
        let off = a[0][1].abs() + a[0][2].abs() + a[1][2].abs();
        // Converged, or NaN.
        if off.partial_cmp(&(1e-15 * scale)) != Some(std::cmp::Ordering::Greater) {
            break;
        }
        for (p, q) in [(0, 1), (0, 2), (1, 2)] {
            if a[p][q].abs() <= 1e-300 {
                continue;
            }
            let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
            let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
            let c = 1.0 / (t * t + 1.0).sqrt();
            let s = t * c;
            // a <- J^T a J, v <- v J with J = I except J[p][p] = J[q][q] = c, J[p][q] = s,
            // J[q][p] = -s: zeroes a[p][q].
            for row in a.iter_mut() {
                let (akp, akq) = (row[p], row[q]);
                row[p] = c * akp - s * akq;
                row[q] = s * akp + c * akq;
            }
            let (ap, aq) = (a[p], a[q]);
            a[p] = std::array::from_fn(|k| c * ap[k] - s * aq[k]);
            a[q] = std::array::from_fn(|k| s * ap[k] + c * aq[k]);
            for row in v.iter_mut() {
                let (vp, vq) = (row[p], row[q]);
                row[p] = c * vp - s * vq;
                row[q] = s * vp + c * vq;
            }
        }
    }
    let col = |j: usize| DVec3::new(v[0][j], v[1][j], v[2][j]);
    let mut axes = DMat3::from_cols(col(0), col(1), col(2));
    if axes.determinant() < 0.0 {
        axes.z_axis = -axes.z_axis;
    }
    let d = Vec3::new(a[0][0] as f32, a[1][1] as f32, a[2][2] as f32);
    (d, Quat::from_mat3(&axes.as_mat3()).normalize())
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use crate::geom::plane::Plane;

    #[test]
    fn principal_axes_rebuild_the_tensor() {
        let r = Quat::from_euler(glam::EulerRot::ZYX, 0.3, -0.7, 1.1);
        let d = Vec3::new(0.5, 2.0, 3.0);
        let tensor = Mat3::from_quat(r) * Mat3::from_diagonal(d) * Mat3::from_quat(r).transpose();
        let (d2, q) = principal_inertia(tensor);
        let back = Mat3::from_quat(q) * Mat3::from_diagonal(d2) * Mat3::from_quat(q).transpose();
        assert!((back - tensor).abs().to_cols_array().iter().all(|x| *x < 1e-5), "{back} vs {tensor}");
        let mut sorted = d2.to_array();
        sorted.sort_by(f32::total_cmp);
        assert!((Vec3::from(sorted) - d).abs().max_element() < 1e-5, "{d2}");
        // Already diagonal (and with equal moments): identity-like axes, same moments.
        let (d3, q3) = principal_inertia(Mat3::from_diagonal(Vec3::new(1.0, 1.0, 2.0)));
        assert_eq!(d3, Vec3::new(1.0, 1.0, 2.0));
        assert!(q3.angle_between(Quat::IDENTITY) < 1e-6);
    }

    #[test]
    fn support_box_covers_the_plane_mesh_below_it() {
        let scene = Scene { camera: None, assets: vec![crate::physics::test_scenes::table()] };
        let sp = SupportPlane {
            id: "plane-0".into(),
            name: "background_table_0".into(),
            plane: Plane { normal: Vec3::NEG_Y, offset: 0.2 },
            horizontal: true,
            area_m2: 0.48,
        };
        let b = support_box(&scene, &sp);
        assert!((b.rotation * Vec3::Y - Vec3::NEG_Y).length() < 1e-6);
        let mut sizes = [b.size.x, b.size.z];
        sizes.sort_by(f32::total_cmp);
        assert!((sizes[0] - 0.6).abs() < 1e-5 && (sizes[1] - 0.8).abs() < 1e-5, "{}", b.size);
        assert_eq!(b.size.y, SUPPORT_BOX_THICKNESS_M);
        // The top face lies on the plane (y = 0.2, up is -y).
        let top = b.center + b.rotation * Vec3::new(0.0, 0.5 * b.size.y, 0.0);
        assert!((top - Vec3::new(0.0, 0.2, 1.0)).length() < 1e-5, "{top}");
    }
}
