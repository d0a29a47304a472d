//! The ZeroScene conventions inside glTF, shared by import and export: node and scene names,
//! the extras key, and the input camera's clip planes and OpenGL projection.

use crate::geom::camera::PinholeCamera;

/// Name of the root node that turns the OpenCV camera frame into glTF axes.
pub const ROOT_NODE_NAME: &str = "ZeroScene";
/// Name of the node that carries the input camera.
pub const CAMERA_NODE_NAME: &str = "input_camera";
/// Name of the glTF scene (not an asset or node name: three.js makes names unique across both).
pub const SCENE_NAME: &str = "scene";
/// Key under a node's / scene's `extras` that holds ZeroScene data.
pub const EXTRAS_KEY: &str = "zeroscene";
/// Near plane written into the exported perspective camera (metres).
pub const EXPORT_ZNEAR_M: f32 = 0.01;

/// Far plane of the projection written into the camera node's extras (metres).
pub const EXPORT_ZFAR_M: f32 = 1000.0;

/// The OpenGL projection (column-major, clip z in -1..1) of `cam` for a camera with glTF axes
/// (x right, y up, looking down -z), principal point included. OpenCV puts pixel i's centre at
/// u = i, OpenGL at window x = i + 0.5: pixel `(u, v)` maps to NDC `(2(u + 0.5)/w - 1,
/// 1 - 2(v + 0.5)/h)`, so both sample the same ray for every pixel.
pub fn opengl_projection(cam: &PinholeCamera, near: f32, far: f32) -> [f32; 16] {
    let (w, h) = (cam.width as f32, cam.height.max(1) as f32);
    let (a, b) = (-(far + near) / (far - near), -2.0 * far * near / (far - near));
    [
        2.0 * cam.fx / w,
        0.0,
        0.0,
        0.0,
        0.0,
        2.0 * cam.fy / h,
        0.0,
        0.0,
        1.0 - 2.0 * (cam.cx + 0.5) / w,
        2.0 * (cam.cy + 0.5) / h - 1.0,
        a,
        -1.0,
        0.0,
        0.0,
        b,
        0.0,
    ]
}
