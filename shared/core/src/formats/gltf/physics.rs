//! Rigid bodies and colliders in the scene GLB: Khronos `KHR_physics_rigid_bodies` with
//! `KHR_implicit_shapes` (drafts), plus what glTF physics has no field for in the scene's
//! `extras.zeroscene.physics`.
//!
//! Layout written by [`write`] (read back by [`import_scene_physics`]):
//!
//! - Root `extensions.KHR_physics_rigid_bodies.physicsMaterials`: one material (the friction
//!   and restitution constants of [`crate::physics::export`]) every collider uses.
//! - Each foreground object's node (its visual mesh, under the root node `ZeroScene`) gets
//!   `extensions.KHR_physics_rigid_bodies = { motion, collider }`. `motion`: `mass` (kg),
//!   `centerOfMass` in the node's own space (the mesh's frame, before the node's scale),
//!   `inertiaDiagonal` (kg m^2, of the body as it stands in the scene, node scale included) and
//!   `inertiaOrientation` (principal axes to node space). `collider.geometry = { node: H,
//!   convexHull: true }` where H is a node outside the scene hierarchy (named
//!   `<object>_collider`, no transform) whose mesh is the collider hull in the object's frame:
//!   the hull the physics correction measured (a generated object's is filled down to its
//!   support, so it is not the hull of the visual mesh), exact and small, and never rendered.
//! - Each support plane (floor, table, wall) gets a node `<plane>_collider` under the root node,
//!   posed at its [`crate::physics::support_box`], with a static collider (no `motion`) whose
//!   geometry is a `KHR_implicit_shapes` box.
//! - glTF physics has gravity along -Y of the glTF world; a photo's floor is seldom level with
//!   the camera, so the scene's gravity is written to `scenes[0].extras.zeroscene.physics`:
//!   `gravity_m_s2` (glTF axes, i.e. `(x, -y, -z)` of the OpenCV vector, times 9.81),
//!   `down` (unit, OpenCV scene frame), `gravity_source`, per body `{id, provenance,
//!   density_kg_m3, rests_on}` and per support plane `{id, name, normal, offset, horizontal,
//!   area_m2}` (scene frame).

use super::builder::Builder;
use super::import::Context;
use super::schema::EXTRAS_KEY;
use crate::formats::asset::{FormatError, GltfError};
use crate::geom::plane::Plane;
use crate::geom::pose::Similarity;
use crate::physics::export::{DYNAMIC_FRICTION, GRAVITY_M_S2, RESTITUTION, STATIC_FRICTION};
use crate::physics::{
    principal_inertia, support_box, BodyPhysics, ConvexHull, MassProperties, Provenance, ScenePhysics, SupportPlane,
};
use crate::scene::Scene;
use glam::{Mat3, Quat, Vec3};
use serde_json::{json, Value};

/// Root extension of the rigid bodies, motions and colliders.
pub const RIGID_BODIES_EXT: &str = "KHR_physics_rigid_bodies";
/// Root extension of the implicit shapes (the support boxes).
pub const IMPLICIT_SHAPES_EXT: &str = "KHR_implicit_shapes";

/// OpenCV scene axes to glTF axes (the root node's rotation).
fn to_gltf(v: Vec3) -> Vec3 {
    Vec3::new(v.x, -v.y, -v.z)
}

fn err(asset: &str, message: impl Into<String>) -> GltfError {
    GltfError::Export { asset: asset.to_owned(), message: message.into() }
}

/// Adds the physics of `physics` to the GLB being built (asset `i` of `scene` is node `i + 1`).
/// Returns the support-box nodes (to put under the root node) and the scene extras' `physics`.
pub(super) fn write(b: &mut Builder, scene: &Scene, physics: &ScenePhysics) -> Result<(Vec<usize>, Value), GltfError> {
    b.extensions.insert(
        RIGID_BODIES_EXT.to_owned(),
        json!({ "physicsMaterials": [{
            "staticFriction": STATIC_FRICTION, "dynamicFriction": DYNAMIC_FRICTION, "restitution": RESTITUTION,
        }] }),
    );
    let mut bodies_extras = Vec::new();
    for body in &physics.bodies {
        let Some(k) = scene.assets.iter().position(|a| a.id == body.id) else { continue };
        let asset = &scene.assets[k];
        let pose = asset.camera_from_object;
        let m = &body.mass;
        let (diag, axes) = principal_inertia(m.inertia);
        if !(m.mass.is_finite() && m.mass > 0.0 && m.center_of_mass.is_finite() && diag.is_finite()) {
            return Err(err(&asset.name, format!("mass properties are not finite and positive: {m:?}")));
        }
        if body.collider.vertices.len() < 4 || body.collider.triangles.is_empty() {
            return Err(err(&asset.name, "collider hull has no volume"));
        }
        // Zero means infinite in glTF physics: a needle's smallest moment stays positive.
        let floor = diag.max_element().max(1e-12) * 1e-6;
        let diag = diag.max(Vec3::splat(floor));
        let com_node = pose.inverse().transform_point(m.center_of_mass);
        let orientation = (pose.rotation.conjugate() * axes).normalize();
        // The hull's own mesh, on a node outside the scene hierarchy (never rendered).
        let positions = b.push_vec3(&body.collider.vertices, true);
        let indices: Vec<u32> = body.collider.mesh_indices();
        let ind = b.push_accessor(
            bytemuck::cast_slice(&indices),
            indices.len(),
            "SCALAR",
            super::builder::UNSIGNED_INT,
            super::builder::ELEMENT_ARRAY_BUFFER,
            None,
        );
        let collider_name = format!("{}_collider", asset.name);
        b.meshes.push(json!({
            "name": collider_name,
            "primitives": [{ "attributes": { "POSITION": positions }, "indices": ind, "mode": 4 }],
        }));
        b.nodes.push(json!({ "name": collider_name, "mesh": b.meshes.len() - 1 }));
        let hull_node = b.nodes.len() - 1;
        b.nodes[k + 1]["extensions"] = json!({ RIGID_BODIES_EXT: {
            "motion": {
                "mass": m.mass,
                "centerOfMass": com_node.to_array(),
                "inertiaDiagonal": diag.to_array(),
                "inertiaOrientation": orientation.to_array(),
            },
            "collider": { "geometry": { "node": hull_node, "convexHull": true }, "physicsMaterial": 0 },
        } });
        bodies_extras.push(json!({
            "id": body.id,
            "provenance": body.provenance,
            "density_kg_m3": body.density_kg_m3,
            "rests_on": body.rests_on,
        }));
    }
    let mut shapes = Vec::new();
    let mut support_nodes = Vec::new();
    let mut supports_extras = Vec::new();
    for s in &physics.supports {
        let bx = support_box(scene, s);
        if !(bx.center.is_finite() && bx.rotation.is_finite() && bx.size.is_finite() && bx.size.min_element() > 0.0) {
            return Err(err(&s.name, format!("support box is degenerate: {bx:?}")));
        }
        shapes.push(json!({ "type": "box", "box": { "size": bx.size.to_array() } }));
        b.nodes.push(json!({
            "name": format!("{}_collider", s.name),
            "translation": bx.center.to_array(),
            "rotation": bx.rotation.normalize().to_array(),
            "extensions": { RIGID_BODIES_EXT: {
                "collider": { "geometry": { "shape": shapes.len() - 1 }, "physicsMaterial": 0 },
            } },
        }));
        support_nodes.push(b.nodes.len() - 1);
        supports_extras.push(json!({
            "id": s.id, "name": s.name, "normal": s.plane.normal.to_array(), "offset": s.plane.offset,
            "horizontal": s.horizontal, "area_m2": s.area_m2,
        }));
    }
    if !shapes.is_empty() {
        b.extensions.insert(IMPLICIT_SHAPES_EXT.to_owned(), json!({ "shapes": shapes }));
    }
    let down = physics.down.normalize_or(Vec3::Y);
    let extras = json!({
        "gravity_m_s2": (to_gltf(down) * GRAVITY_M_S2).to_array(),
        "gravity_frame": "glTF world axes (the OpenCV scene vector as (x, -y, -z)); glTF physics' default is -Y",
        "down": down.to_array(),
        "gravity_source": physics.gravity_source,
        "bodies": bodies_extras,
        "supports": supports_extras,
    });
    Ok((support_nodes, extras))
}

fn invalid(message: impl Into<String>) -> FormatError {
    FormatError::Gltf(GltfError::Invalid(message.into()))
}

fn vec3(v: Option<&Value>) -> Option<Vec3> {
    let a: [f32; 3] = serde_json::from_value(v?.clone()).ok()?;
    Some(Vec3::from(a)).filter(|v| v.is_finite())
}

/// The JSON chunk of a GLB.
fn glb_json(bytes: &[u8]) -> Result<Value, FormatError> {
    let len = bytes.get(12..16).map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize);
    match (bytes.get(..4), bytes.get(16..20), len) {
        (Some(b"glTF"), Some(b"JSON"), Some(n)) => {
            let chunk = bytes.get(20..20 + n).ok_or_else(|| invalid("GLB JSON chunk runs past the file"))?;
            serde_json::from_slice(chunk).map_err(|e| invalid(format!("GLB JSON: {e}")))
        }
        _ => Err(invalid("not a GLB")),
    }
}

/// Reads back what [`super::export_glb_with_physics`] wrote: `None` when the file has no
/// ZeroScene physics (a plain [`super::export_glb`] or another tool's GLB).
///
/// # Errors
/// A file that is not a GLB, or physics that is malformed (named in the error).
pub fn import_scene_physics(bytes: &[u8]) -> Result<Option<ScenePhysics>, FormatError> {
    let root = glb_json(bytes)?;
    let scene_index = root.get("scene").and_then(Value::as_u64).unwrap_or(0) as usize;
    let Some(ex) = root.pointer(&format!("/scenes/{scene_index}/extras/{EXTRAS_KEY}/physics")) else {
        return Ok(None);
    };
    let gltf = gltf::Gltf::from_slice(bytes).map_err(|e| FormatError::Gltf(GltfError::Parse(e.to_string())))?;
    let ctx = Context::new(&gltf, &crate::formats::asset::no_external_files)?;
    let nodes = gltf.document.nodes().collect::<Vec<_>>();
    let down = vec3(ex.get("down")).ok_or_else(|| invalid("physics extras without a finite `down`"))?;
    let gravity_source = ex.get("gravity_source").and_then(Value::as_str).unwrap_or_default().to_owned();
    let json_nodes = root.get("nodes").and_then(Value::as_array).cloned().unwrap_or_default();
    let mut bodies = Vec::new();
    for be in ex.get("bodies").and_then(Value::as_array).into_iter().flatten() {
        let id = be.get("id").and_then(Value::as_str).ok_or_else(|| invalid("physics body without an id"))?;
        let bad = |what: &str| invalid(format!("physics body {id:?}: {what}"));
        let k = json_nodes
            .iter()
            .position(|n| n.pointer(&format!("/extras/{EXTRAS_KEY}/id")).and_then(Value::as_str) == Some(id))
            .ok_or_else(|| bad("no node"))?;
        let node = &json_nodes[k];
        let rb = node.pointer(&format!("/extensions/{RIGID_BODIES_EXT}")).ok_or_else(|| bad("no rigid body"))?;
        let motion = rb.get("motion").ok_or_else(|| bad("no motion"))?;
        let mass = motion.get("mass").and_then(Value::as_f64).ok_or_else(|| bad("no mass"))? as f32;
        let com_node = vec3(motion.get("centerOfMass")).ok_or_else(|| bad("no centerOfMass"))?;
        let diag = vec3(motion.get("inertiaDiagonal")).ok_or_else(|| bad("no inertiaDiagonal"))?;
        let q: [f32; 4] = motion
            .get("inertiaOrientation")
            .and_then(|v| serde_json::from_value(v.clone()).ok())
            .unwrap_or([0.0, 0.0, 0.0, 1.0]);
        let hull_index = rb.pointer("/collider/geometry/node").and_then(Value::as_u64).ok_or_else(|| bad("no hull"))?;
        let hull_node = nodes.get(hull_index as usize).ok_or_else(|| bad("hull node out of range"))?;
        let mesh = hull_node.mesh().ok_or_else(|| bad("hull node without a mesh"))?;
        let primitive = mesh.primitives().next().ok_or_else(|| bad("hull mesh without a primitive"))?;
        let Some((hull_mesh, false)) = ctx.primitive(&primitive)? else { return Err(bad("hull is not triangles")) };
        let triangles: Vec<[u32; 3]> = hull_mesh.indices.chunks_exact(3).map(|t| [t[0], t[1], t[2]]).collect();
        if triangles.iter().flatten().any(|&i| i as usize >= hull_mesh.positions.len()) {
            return Err(bad("hull index out of range"));
        }
        // The planes follow from the triangles (`transformed` recomputes them).
        let collider = ConvexHull { vertices: hull_mesh.positions, triangles, planes: Vec::new() }.transformed(|p| p);
        let (t, r, s) = nodes[k].transform().decomposed();
        let pose = Similarity::new(Quat::from_array(r).normalize(), Vec3::from(t), (s[0] + s[1] + s[2]) / 3.0);
        let axes = Mat3::from_quat(pose.rotation * Quat::from_array(q).normalize());
        let density = be.get("density_kg_m3").and_then(Value::as_f64).unwrap_or(0.0) as f32;
        let provenance: Provenance = be
            .get("provenance")
            .and_then(|v| serde_json::from_value(v.clone()).ok())
            .ok_or_else(|| bad("bad provenance"))?;
        bodies.push(BodyPhysics {
            id: id.to_owned(),
            name: nodes[k].name().unwrap_or(id).to_owned(),
            provenance,
            collider,
            density_kg_m3: density,
            mass: MassProperties {
                volume: if density > 0.0 { mass / density } else { 0.0 },
                mass,
                center_of_mass: pose.transform_point(com_node),
                inertia: axes * Mat3::from_diagonal(diag) * axes.transpose(),
            },
            rests_on: be.get("rests_on").and_then(Value::as_str).map(str::to_owned),
        });
    }
    let mut supports = Vec::new();
    for se in ex.get("supports").and_then(Value::as_array).into_iter().flatten() {
        let id = se.get("id").and_then(Value::as_str).ok_or_else(|| invalid("support without an id"))?;
        let normal = vec3(se.get("normal")).ok_or_else(|| invalid(format!("support {id:?} without a normal")))?;
        let offset = se.get("offset").and_then(Value::as_f64).unwrap_or(0.0) as f32;
        supports.push(SupportPlane {
            id: id.to_owned(),
            name: se.get("name").and_then(Value::as_str).unwrap_or(id).to_owned(),
            plane: Plane { normal, offset },
            horizontal: se.get("horizontal").and_then(Value::as_bool).unwrap_or(false),
            area_m2: se.get("area_m2").and_then(Value::as_f64).unwrap_or(0.0) as f32,
        });
    }
    Ok(Some(ScenePhysics { down, gravity_source, bodies, supports }))
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use crate::physics::test_scenes::{table_physics, table_scene};

    #[test]
    fn physics_round_trips_through_the_glb() {
        let scene = table_scene();
        let physics = table_physics(&scene);
        assert_eq!(physics.bodies.len(), 2);
        assert_eq!(physics.supports.len(), 1);
        let glb = super::super::export_glb_with_physics(&scene, Some(&physics)).unwrap();
        let back = import_scene_physics(&glb).unwrap().expect("physics");
        assert!((back.down - physics.down).length() < 1e-6);
        assert_eq!(back.gravity_source, physics.gravity_source);
        assert_eq!(back.supports, physics.supports);
        assert_eq!(back.bodies.len(), 2);
        for (a, b) in physics.bodies.iter().zip(&back.bodies) {
            assert_eq!((&a.id, &a.name, a.provenance, &a.rests_on), (&b.id, &b.name, b.provenance, &b.rests_on));
            assert_eq!(a.density_kg_m3, b.density_kg_m3);
            assert_eq!(a.collider.vertices, b.collider.vertices);
            assert_eq!(a.collider.triangles, b.collider.triangles);
            assert!((a.mass.mass - b.mass.mass).abs() < 1e-6 * a.mass.mass);
            assert!((a.mass.volume - b.mass.volume).abs() < 1e-5 * a.mass.volume);
            assert!((a.mass.center_of_mass - b.mass.center_of_mass).length() < 1e-5);
            let scale = a.mass.inertia.abs().to_cols_array().iter().fold(0.0f32, |m, x| m.max(*x));
            let diff = (a.mass.inertia - b.mass.inertia).abs().to_cols_array().iter().fold(0.0f32, |m, x| m.max(*x));
            assert!(diff < 1e-4 * scale, "{} vs {}", a.mass.inertia, b.mass.inertia);
        }
        // The scene itself reads back as before, the collider nodes are not assets.
        let scene_back = super::super::import_scene_glb(&glb).unwrap();
        assert_eq!(scene_back.assets.len(), scene.assets.len());
        // A plain export has none.
        assert!(import_scene_physics(&super::super::export_glb(&scene).unwrap()).unwrap().is_none());
    }

    #[test]
    fn glb_uses_the_khronos_physics_extensions() {
        let scene = table_scene();
        let physics = table_physics(&scene);
        let glb = super::super::export_glb_with_physics(&scene, Some(&physics)).unwrap();
        let root = glb_json(&glb).unwrap();
        let used: Vec<&str> = root["extensionsUsed"].as_array().unwrap().iter().map(|v| v.as_str().unwrap()).collect();
        assert!(used.contains(&RIGID_BODIES_EXT) && used.contains(&IMPLICIT_SHAPES_EXT), "{used:?}");
        assert!(root.get("extensionsRequired").is_none());
        assert_eq!(root["extensions"][IMPLICIT_SHAPES_EXT]["shapes"][0]["type"], "box");
        let rb = &root["nodes"][2]["extensions"][RIGID_BODIES_EXT];
        assert_eq!(root["nodes"][2]["name"], "cracker box");
        assert!(rb["motion"]["mass"].as_f64().unwrap() > 0.0);
        assert_eq!(rb["collider"]["geometry"]["convexHull"], true);
        let hull = rb["collider"]["geometry"]["node"].as_u64().unwrap() as usize;
        assert_eq!(root["nodes"][hull]["name"], "cracker box_collider");
        // Hull nodes are outside the scene hierarchy; the support box hangs under the root.
        let children: Vec<u64> =
            root["nodes"][0]["children"].as_array().unwrap().iter().filter_map(Value::as_u64).collect();
        assert!(!children.contains(&(hull as u64)));
        let support = *children.last().unwrap() as usize;
        assert_eq!(root["nodes"][support]["name"], "background_table_0_collider");
        assert!(root["nodes"][support]["extensions"][RIGID_BODIES_EXT].get("motion").is_none());
        // Gravity: the table's up is -y in OpenCV, i.e. +y in glTF: gravity is -y in glTF.
        let g = vec3(root.pointer("/scenes/0/extras/zeroscene/physics/gravity_m_s2")).unwrap();
        assert!((g - Vec3::new(0.0, -GRAVITY_M_S2, 0.0)).length() < 1e-3, "{g}");
    }
}
