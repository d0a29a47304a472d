//! Simulator exports: the scene as an MJCF model (MuJoCo) or a URDF, with OBJ meshes.
//!
//! Pure: [`export_simulator`] returns the files (relative paths and bytes), the caller writes
//! them (the CLI to a folder, the server into a zip).
//!
//! Frame: the GLB's scene frame, glTF axes (x right, y up, -z the input camera's view
//! direction; a scene point `p` in the OpenCV frame is `(p.x, -p.y, -p.z)`), metres. Gravity is
//! the scene's down direction (from its floor or table, see [`super::relations::gravity`]) times
//! [`GRAVITY_M_S2`], generally not -y: MJCF sets it with `<option gravity>`; URDF has no gravity
//! element, so the URDF says it in a comment and the loader must set it (PyBullet
//! `setGravity`, MuJoCo `model.opt.gravity`, ...).
//!
//! Per object with a collider: a free body (MJCF `<freejoint>`, URDF a `floating` joint from the
//! `world` link) posed as its GLB node (translation, rotation; the scale is baked into its
//! meshes), its inertial (mass = hull volume x [`super::density_for_label`] of its label, centre
//! of mass and principal inertia in the body frame), a collision mesh (its convex hull,
//! `meshes/<name>_collision.obj`) and a visual mesh (`meshes/<name>_visual.obj`, untextured,
//! its base colour as the geom's colour; MJCF visual geoms do not collide). Per support plane: a
//! static box ([`super::support_box`]) and the plane's visual mesh. Other background assets and
//! objects without a collider are static visuals. Friction and restitution are the constants of
//! [`super::export`].

use super::export::principal_inertia;
use super::export::{support_box, ScenePhysics, DYNAMIC_FRICTION, GRAVITY_M_S2, STATIC_FRICTION};
use crate::geom::mesh::Mesh;
use crate::scene::{AssetKind, Scene};
use glam::{EulerRot, Mat3, Quat, Vec3};
use std::collections::HashSet;
use std::fmt::Write as _;

/// Which simulator format.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SimFormat {
    /// URDF (`scene.urdf`).
    Urdf,
    /// MuJoCo's MJCF (`scene.xml`).
    Mjcf,
}

impl SimFormat {
    /// `urdf` or `mjcf` (case-insensitive).
    pub fn parse(s: &str) -> Option<Self> {
        match s.to_ascii_lowercase().as_str() {
            "urdf" => Some(Self::Urdf),
            "mjcf" => Some(Self::Mjcf),
            _ => None,
        }
    }

    /// The model file's name: `scene.urdf` or `scene.xml`.
    pub fn scene_file(self) -> &'static str {
        match self {
            Self::Urdf => "scene.urdf",
            Self::Mjcf => "scene.xml",
        }
    }
}

/// One file of an export, `path` relative to the export folder (`/`-separated).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SimFile {
    pub path: String,
    pub bytes: Vec<u8>,
}

/// The root node's rotation: OpenCV scene axes to glTF axes (180 degrees about x).
const GLTF_FROM_SCENE: Quat = Quat::from_xyzw(1.0, 0.0, 0.0, 0.0);

fn to_gltf(v: Vec3) -> Vec3 {
    Vec3::new(v.x, -v.y, -v.z)
}

/// A body, plane or visual: its pose in glTF world axes and its meshes in that frame.
struct Part {
    name: String,
    pos: Vec3,
    rot: Quat,
    rgba: [f32; 4],
    visual: Option<String>,
    collision: Collision,
}

enum Collision {
    /// No collider (a static visual).
    None,
    /// A static box: centre and rotation in the part's frame, full size.
    Box { center: Vec3, rot: Quat, size: Vec3 },
    /// A dynamic body: its hull mesh file, mass, centre of mass, inertia (body frame).
    Body { mesh: String, mass: f32, com: Vec3, inertia: Mat3, density: f32 },
}

/// `x y z` (`+ 0.0` turns -0 into 0).
fn xyz(v: Vec3) -> String {
    format!("{} {} {}", v.x + 0.0, v.y + 0.0, v.z + 0.0)
}

/// MJCF quaternion order: w x y z.
fn wxyz(q: Quat) -> String {
    let q = q.normalize();
    format!("{} {} {} {}", q.w + 0.0, q.x + 0.0, q.y + 0.0, q.z + 0.0)
}

/// URDF's fixed-axis roll, pitch, yaw: R = Rz(yaw) Ry(pitch) Rx(roll).
fn rpy(q: Quat) -> String {
    let (yaw, pitch, roll) = q.normalize().to_euler(EulerRot::ZYX);
    format!("{roll} {pitch} {yaw}")
}

/// Wavefront OBJ of `positions` (already in the part's frame) and triangle `indices`.
fn obj(what: &str, positions: impl Iterator<Item = Vec3>, indices: &[u32]) -> Vec<u8> {
    let mut s = format!("# ZeroScene {what}; metres, glTF axes of the part's frame\n");
    for p in positions {
        let _ = writeln!(s, "v {} {} {}", p.x, p.y, p.z);
    }
    for t in indices.chunks_exact(3) {
        let _ = writeln!(s, "f {} {} {}", t[0] + 1, t[1] + 1, t[2] + 1);
    }
    s.into_bytes()
}

/// XML-name-safe, unique names: `[A-Za-z0-9_]`, not starting with a digit.
fn unique_name(raw: &str, used: &mut HashSet<String>) -> String {
    let mut base: String = raw.chars().map(|c| if c.is_ascii_alphanumeric() || c == '_' { c } else { '_' }).collect();
    if base.is_empty() || base.starts_with(|c: char| c.is_ascii_digit()) {
        base.insert(0, 'n');
    }
    let mut name = base.clone();
    let mut k = 2;
    while !used.insert(name.clone()) {
        name = format!("{base}_{k}");
        k += 1;
    }
    name
}

fn visual_mesh(mesh: &Mesh) -> bool {
    !mesh.indices.is_empty() && mesh.positions.iter().all(|p| p.is_finite())
}

/// The scene's parts and mesh files (see the module doc).
fn parts(scene: &Scene, physics: &ScenePhysics) -> (Vec<Part>, Vec<SimFile>) {
    let mut used = HashSet::from(["world".to_owned()]);
    let mut parts = Vec::new();
    let mut files = Vec::new();
    for asset in &scene.assets {
        let name = unique_name(&asset.name, &mut used);
        let pose = asset.camera_from_object;
        let f = &asset.mesh.material.base_color_factor;
        let rgba = [f[0], f[1], f[2], f[3]].map(|x| if x.is_finite() { x.clamp(0.0, 1.0) } else { 1.0 });
        let body = physics.bodies.iter().find(|b| b.id == asset.id).filter(|b| {
            b.mass.mass.is_finite()
                && b.mass.mass > 0.0
                && b.collider.vertices.len() >= 4
                && asset.kind == AssetKind::Foreground
        });
        if let Some(b) = body {
            // Body frame: the node's pose without its scale (baked into the meshes).
            let pos = to_gltf(pose.translation);
            let rot = (GLTF_FROM_SCENE * pose.rotation).normalize();
            let s = pose.scale;
            let visual = visual_mesh(&asset.mesh).then(|| {
                let path = format!("meshes/{name}_visual.obj");
                files.push(SimFile {
                    path: path.clone(),
                    bytes: obj(&asset.name, asset.mesh.positions.iter().map(|p| *p * s), &asset.mesh.indices),
                });
                path
            });
            let mesh = format!("meshes/{name}_collision.obj");
            let hull = &b.collider;
            files.push(SimFile {
                path: mesh.clone(),
                bytes: obj("collision hull", hull.vertices.iter().map(|p| *p * s), &hull.mesh_indices()),
            });
            let r = Mat3::from_quat(pose.rotation);
            let com = pose.rotation.conjugate() * (b.mass.center_of_mass - pose.translation);
            let inertia = r.transpose() * b.mass.inertia * r;
            parts.push(Part {
                name,
                pos,
                rot,
                rgba,
                visual,
                collision: Collision::Body { mesh, mass: b.mass.mass, com, inertia, density: b.density_kg_m3 },
            });
            continue;
        }
        // Static: meshes in the world frame.
        let visual = visual_mesh(&asset.mesh).then(|| {
            let path = format!("meshes/{name}_visual.obj");
            let pts = asset.mesh.positions.iter().map(|p| to_gltf(pose.transform_point(*p)));
            files.push(SimFile { path: path.clone(), bytes: obj(&asset.name, pts, &asset.mesh.indices) });
            path
        });
        let collision = match physics.supports.iter().find(|s| s.id == asset.id) {
            Some(s) => {
                let bx = support_box(scene, s);
                Collision::Box {
                    center: to_gltf(bx.center),
                    rot: (GLTF_FROM_SCENE * bx.rotation).normalize(),
                    size: bx.size,
                }
            }
            None => Collision::None,
        };
        parts.push(Part { name, pos: Vec3::ZERO, rot: Quat::IDENTITY, rgba, visual, collision });
    }
    // Supports whose plane asset is not in the scene still collide.
    for s in physics.supports.iter().filter(|s| !scene.assets.iter().any(|a| a.id == s.id)) {
        let bx = support_box(scene, s);
        parts.push(Part {
            name: unique_name(&s.name, &mut used),
            pos: Vec3::ZERO,
            rot: Quat::IDENTITY,
            rgba: [0.6, 0.6, 0.6, 1.0],
            visual: None,
            collision: Collision::Box {
                center: to_gltf(bx.center),
                rot: (GLTF_FROM_SCENE * bx.rotation).normalize(),
                size: bx.size,
            },
        });
    }
    (parts, files)
}

fn gravity(physics: &ScenePhysics) -> Vec3 {
    to_gltf(physics.down.normalize_or(Vec3::Y)) * GRAVITY_M_S2
}

fn header(physics: &ScenePhysics) -> String {
    let g = gravity(physics);
    format!(
        "ZeroScene scene for simulation. Frame: the GLB's scene frame (glTF axes: x right, y up, -z the input \
         camera's view direction), metres, kg. Gravity {} m/s^2 along the scene's down direction (from {}).",
        xyz(g),
        physics.gravity_source.replace("--", "-")
    )
}

/// The MJCF model (MuJoCo 3).
fn mjcf(physics: &ScenePhysics, parts: &[Part]) -> String {
    let mut x = String::new();
    let _ = writeln!(x, "<mujoco model=\"zeroscene\">");
    let _ = writeln!(x, "  <!-- {} -->", header(physics));
    let _ = writeln!(x, "  <compiler angle=\"radian\" inertiafromgeom=\"auto\"/>");
    // `multiccd`: several contact points per convex pair instead of one. With one, a hull
    // resting on a support box rocks on a single point from step to step and turns (a cube
    // yawed on a table: 22 degrees in 2 s in MuJoCo 3.3.7; with the flag, 0).
    let _ = writeln!(
        x,
        "  <option timestep=\"0.002\" gravity=\"{}\" integrator=\"implicitfast\"><flag multiccd=\"enable\"/></option>",
        xyz(gravity(physics))
    );
    let _ = writeln!(x, "  <default>");
    // MuJoCo has one sliding friction coefficient: the static one (objects at rest).
    let _ = writeln!(x, "    <geom friction=\"{STATIC_FRICTION} 0.005 0.0001\"/>");
    let _ = writeln!(x, "    <default class=\"visual\">");
    let _ = writeln!(x, "      <geom type=\"mesh\" contype=\"0\" conaffinity=\"0\" group=\"2\" density=\"0\"/>");
    let _ = writeln!(x, "    </default>");
    let _ = writeln!(x, "  </default>");
    let _ = writeln!(x, "  <asset>");
    for p in parts {
        if let Some(v) = &p.visual {
            // Visual meshes may be open (one-view reliefs, planes): shell inertia never fails.
            let _ = writeln!(x, "    <mesh name=\"{}_visual\" file=\"{v}\" inertia=\"shell\"/>", p.name);
        }
        if let Collision::Body { mesh, .. } = &p.collision {
            let _ = writeln!(x, "    <mesh name=\"{}_collision\" file=\"{mesh}\"/>", p.name);
        }
    }
    let _ = writeln!(x, "  </asset>");
    let _ = writeln!(x, "  <worldbody>");
    let rgba = |c: [f32; 4]| format!("{} {} {} {}", c[0], c[1], c[2], c[3]);
    for p in parts.iter().filter(|p| !matches!(p.collision, Collision::Body { .. })) {
        if let Collision::Box { center, rot, size } = p.collision {
            let _ = writeln!(
                x,
                "    <geom name=\"{}_collision\" type=\"box\" pos=\"{}\" quat=\"{}\" size=\"{}\" rgba=\"{}\" group=\"3\"/>",
                p.name,
                xyz(center),
                wxyz(rot),
                xyz(size * 0.5),
                rgba(p.rgba)
            );
        }
        if p.visual.is_some() {
            let _ = writeln!(
                x,
                "    <geom name=\"{0}_visual\" class=\"visual\" mesh=\"{0}_visual\" rgba=\"{1}\"/>",
                p.name,
                rgba(p.rgba)
            );
        }
    }
    for p in parts {
        let Collision::Body { mass, com, inertia, density, .. } = &p.collision else { continue };
        let (d, q) = principal_inertia(*inertia);
        let d = d.max(Vec3::splat(d.max_element().max(1e-12) * 1e-6));
        let _ = writeln!(x, "    <body name=\"{}\" pos=\"{}\" quat=\"{}\">", p.name, xyz(p.pos), wxyz(p.rot));
        let _ = writeln!(x, "      <!-- density {density} kg/m^3 x convex hull volume -->");
        let _ = writeln!(x, "      <freejoint name=\"{}_free\"/>", p.name);
        let _ = writeln!(
            x,
            "      <inertial pos=\"{}\" quat=\"{}\" mass=\"{mass}\" diaginertia=\"{}\"/>",
            xyz(*com),
            wxyz(q),
            xyz(d)
        );
        let _ = writeln!(
            x,
            "      <geom name=\"{0}_collision\" type=\"mesh\" mesh=\"{0}_collision\" group=\"3\"/>",
            p.name
        );
        if p.visual.is_some() {
            let _ = writeln!(
                x,
                "      <geom name=\"{0}_visual\" class=\"visual\" mesh=\"{0}_visual\" rgba=\"{1}\"/>",
                p.name,
                rgba(p.rgba)
            );
        }
        let _ = writeln!(x, "    </body>");
    }
    let _ = writeln!(x, "  </worldbody>");
    let _ = writeln!(x, "</mujoco>");
    x
}

/// The URDF: a `world` link, static links (fixed joints) and one floating joint per body.
fn urdf(physics: &ScenePhysics, parts: &[Part]) -> String {
    let mut x = String::new();
    let _ = writeln!(x, "<?xml version=\"1.0\"?>");
    let _ = writeln!(x, "<!-- {} -->", header(physics));
    let _ = writeln!(
        x,
        "<!-- URDF has no gravity element: set gravity to {} m/s^2 in the simulator (not -z). Friction: static \
         {STATIC_FRICTION}, sliding {DYNAMIC_FRICTION}. Objects hang from the world link by floating joints. -->",
        xyz(gravity(physics))
    );
    let _ = writeln!(x, "<robot name=\"zeroscene\">");
    // MuJoCo's URDF reader: keep the meshes/ paths (it strips folders by default).
    let _ = writeln!(x, "  <mujoco><compiler strippath=\"false\" fusestatic=\"true\"/></mujoco>");
    let _ = writeln!(x, "  <link name=\"world\"/>");
    let material = |p: &Part| {
        format!(
            "<material name=\"{}_colour\"><color rgba=\"{} {} {} {}\"/></material>",
            p.name, p.rgba[0], p.rgba[1], p.rgba[2], p.rgba[3]
        )
    };
    for p in parts {
        let _ = writeln!(x, "  <link name=\"{}\">", p.name);
        if let Collision::Body { mass, com, inertia, .. } = &p.collision {
            let i = inertia;
            let _ = writeln!(x, "    <inertial>");
            let _ = writeln!(x, "      <origin xyz=\"{}\" rpy=\"0 0 0\"/>", xyz(*com));
            let _ = writeln!(x, "      <mass value=\"{mass}\"/>");
            let _ = writeln!(
                x,
                "      <inertia ixx=\"{}\" ixy=\"{}\" ixz=\"{}\" iyy=\"{}\" iyz=\"{}\" izz=\"{}\"/>",
                i.x_axis.x, i.y_axis.x, i.z_axis.x, i.y_axis.y, i.z_axis.y, i.z_axis.z
            );
            let _ = writeln!(x, "    </inertial>");
        }
        if let Some(v) = &p.visual {
            let _ = writeln!(x, "    <visual><geometry><mesh filename=\"{v}\"/></geometry>{}</visual>", material(p));
        }
        match &p.collision {
            Collision::Body { mesh, .. } => {
                let _ = writeln!(x, "    <collision><geometry><mesh filename=\"{mesh}\"/></geometry></collision>");
            }
            Collision::Box { center, rot, size } => {
                let _ = writeln!(
                    x,
                    "    <collision><origin xyz=\"{}\" rpy=\"{}\"/><geometry><box size=\"{}\"/></geometry></collision>",
                    xyz(*center),
                    rpy(*rot),
                    xyz(*size)
                );
            }
            Collision::None => {}
        }
        let _ = writeln!(x, "  </link>");
        let kind = if matches!(p.collision, Collision::Body { .. }) { "floating" } else { "fixed" };
        let _ = writeln!(
            x,
            "  <joint name=\"{0}_joint\" type=\"{kind}\"><parent link=\"world\"/><child link=\"{0}\"/><origin xyz=\"{1}\" rpy=\"{2}\"/></joint>",
            p.name,
            xyz(p.pos),
            rpy(p.rot)
        );
    }
    let _ = writeln!(x, "</robot>");
    x
}

/// The files of a simulator export of `scene` with its `physics`: the model first
/// ([`SimFormat::scene_file`]), then the meshes under `meshes/`.
pub fn export_simulator(scene: &Scene, physics: &ScenePhysics, format: SimFormat) -> Vec<SimFile> {
    let (parts, meshes) = parts(scene, physics);
    let model = match format {
        SimFormat::Mjcf => mjcf(physics, &parts),
        SimFormat::Urdf => urdf(physics, &parts),
    };
    let mut files = vec![SimFile { path: format.scene_file().to_owned(), bytes: model.into_bytes() }];
    files.extend(meshes);
    files
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use crate::physics::test_scenes::{table_physics, table_scene};

    fn text(files: &[SimFile], path: &str) -> String {
        String::from_utf8(files.iter().find(|f| f.path == path).unwrap().bytes.clone()).unwrap()
    }

    #[test]
    fn mjcf_has_free_bodies_static_boxes_and_gravity() {
        let scene = table_scene();
        let physics = table_physics(&scene);
        let files = export_simulator(&scene, &physics, SimFormat::Mjcf);
        assert_eq!(files[0].path, "scene.xml");
        let xml = text(&files, "scene.xml");
        assert_eq!(xml.matches("<freejoint").count(), 2, "{xml}");
        assert_eq!(xml.matches("type=\"box\"").count(), 1, "{xml}");
        // The table's up is -y in OpenCV: gravity is -y in glTF axes.
        let g: Vec<f32> = xml
            .split("gravity=\"")
            .nth(1)
            .unwrap()
            .split('"')
            .next()
            .unwrap()
            .split(' ')
            .map(|x| x.parse().unwrap())
            .collect();
        assert!((Vec3::from_slice(&g) - Vec3::new(0.0, -GRAVITY_M_S2, 0.0)).length() < 1e-3, "{g:?}");
        for name in ["cracker_box", "mug"] {
            assert!(xml.contains(&format!("<body name=\"{name}\"")), "{xml}");
            assert!(files.iter().any(|f| f.path == format!("meshes/{name}_collision.obj")));
            assert!(files.iter().any(|f| f.path == format!("meshes/{name}_visual.obj")));
        }
        // The mug (scale 0.5, side 0.2 -> 0.1 m) has its collision hull in metres, body frame.
        let hull = text(&files, "meshes/mug_collision.obj");
        let xs: Vec<f32> = hull
            .lines()
            .filter_map(|l| l.strip_prefix("v "))
            .map(|l| l.split(' ').next().unwrap().parse().unwrap())
            .collect();
        let extent =
            xs.iter().copied().fold(f32::NEG_INFINITY, f32::max) - xs.iter().copied().fold(f32::INFINITY, f32::min);
        assert!((extent - 0.1).abs() < 1e-5, "{extent}");
    }

    #[test]
    fn urdf_rpy_is_the_fixed_axis_convention() {
        let q = Quat::from_euler(EulerRot::ZYX, 0.3, -0.4, 1.2);
        let v: Vec<f32> = rpy(q).split(' ').map(|x| x.parse().unwrap()).collect();
        let (roll, pitch, yaw) = (v[0], v[1], v[2]);
        let r = Quat::from_rotation_z(yaw) * Quat::from_rotation_y(pitch) * Quat::from_rotation_x(roll);
        assert!(r.angle_between(q) < 1e-5);
        let scene = table_scene();
        let urdf =
            String::from_utf8(export_simulator(&scene, &table_physics(&scene), SimFormat::Urdf)[0].bytes.clone())
                .unwrap();
        assert_eq!(urdf.matches("type=\"floating\"").count(), 2, "{urdf}");
        assert_eq!(urdf.matches("type=\"fixed\"").count(), 1, "{urdf}");
        assert!(urdf.contains("<box size="), "{urdf}");
    }
}
