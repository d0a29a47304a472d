//! GLB export (see the module docs of [`crate::formats::gltf`]).

use super::schema::{
    opengl_projection, CAMERA_NODE_NAME, EXPORT_ZFAR_M, EXPORT_ZNEAR_M, EXTRAS_KEY, ROOT_NODE_NAME, SCENE_NAME,
};
use crate::formats::asset::GltfError;
use crate::geom::pose::Similarity;
use crate::physics::ScenePhysics;
use crate::scene::{Asset, Scene};
use serde_json::json;

use super::builder::Builder;

/// Exports a whole scene as GLB (see the module docs for the layout and the frame), without
/// physics ([`export_glb_with_physics`] adds it).
///
/// # Errors
/// [`GltfError::Export`] for an invalid mesh, pose or material of an asset (named in the error).
pub fn export_glb(scene: &Scene) -> Result<Vec<u8>, GltfError> {
    export_glb_with_physics(scene, None)
}

/// [`export_glb`] plus, when `physics` is given, rigid bodies and colliders through
/// `KHR_physics_rigid_bodies` and `KHR_implicit_shapes` and the scene's gravity in the scene's
/// extras (see [`super::physics`]).
///
/// # Errors
/// As [`export_glb`]; [`GltfError::Export`] for a body whose mass properties are not finite.
pub fn export_glb_with_physics(scene: &Scene, physics: Option<&ScenePhysics>) -> Result<Vec<u8>, GltfError> {
    let mut b = Builder::default();
    b.nodes.push(json!({
        "name": ROOT_NODE_NAME,
        // 180 degrees about x: (x, y, z) in OpenCV camera axes -> (x, -y, -z) in glTF axes.
        "rotation": [1.0, 0.0, 0.0, 0.0],
    }));
    let mut children = Vec::new();
    for asset in &scene.assets {
        children.push(b.push_asset_node(asset, &asset.camera_from_object)?);
    }
    // Node i + 1 is asset i (node 0 is the root).
    let physics_extras = match physics {
        Some(p) => {
            let (support_nodes, extras) = super::physics::write(&mut b, scene, p)?;
            children.extend(support_nodes);
            Some(extras)
        }
        None => None,
    };
    if !children.is_empty() {
        b.nodes[0]["children"] = json!(children);
    }
    let mut scene_nodes = vec![0];
    let mut cameras = Vec::new();
    let mut extras = json!({ "frame": "root node ZeroScene maps the OpenCV input-camera frame (metres) to glTF axes" });
    if let Some(cam) = &scene.camera {
        let yfov = cam.fov_y_rad();
        let aspect = cam.width as f32 / cam.height.max(1) as f32;
        if yfov.is_finite() && yfov > 0.0 && aspect.is_finite() && aspect > 0.0 {
            cameras.push(json!({
                "name": CAMERA_NODE_NAME, "type": "perspective",
                "perspective": { "yfov": yfov, "aspectRatio": aspect, "znear": EXPORT_ZNEAR_M },
            }));
            // glTF's perspective camera has no principal point: the full intrinsics and the
            // OpenGL projection they give go in the node's extras (three.js:
            // `camera.projectionMatrix.fromArray(extras.zeroscene.projection_matrix)`).
            b.nodes.push(json!({ "name": CAMERA_NODE_NAME, "camera": 0, "extras": { EXTRAS_KEY: {
                "intrinsics": { "fx": cam.fx, "fy": cam.fy, "cx": cam.cx, "cy": cam.cy, "width": cam.width, "height": cam.height },
                "projection_matrix": opengl_projection(cam, EXPORT_ZNEAR_M, EXPORT_ZFAR_M),
                "projection_matrix_layout": "column-major, OpenGL clip space (z in -1..1), glTF camera axes",
            } } }));
            scene_nodes.push(b.nodes.len() - 1);
        }
        extras["camera"] = json!(cam);
    }
    if let Some(p) = physics_extras {
        extras["physics"] = p;
    }
    let scene_json = json!({ "name": SCENE_NAME, "nodes": scene_nodes, "extras": { EXTRAS_KEY: extras } });
    b.finish(scene_json, cameras)
}

/// Exports one asset as GLB in its own frame (the node has no transform; its pose in the scene
/// is kept in `extras.zeroscene.camera_from_object`, row-major).
///
/// # Errors
/// As [`export_glb`].
pub fn export_asset_glb(asset: &Asset) -> Result<Vec<u8>, GltfError> {
    let mut b = Builder::default();
    let node = b.push_asset_node(asset, &Similarity::IDENTITY)?;
    b.finish(json!({ "name": SCENE_NAME, "nodes": [node] }), Vec::new())
}
