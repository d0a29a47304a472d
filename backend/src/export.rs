//! Scene GLB export. The glTF writer lives in `zeroscene-core` (`gltf_io`); this module is the
//! one place the backend calls it.

use zeroscene_core::scene::Scene;

/// Why GLB export is unavailable in this build, or `None` when it works.
pub fn unavailable_reason() -> Option<&'static str> {
    Some("the glTF writer (zeroscene_core::gltf_io) is not part of this build yet")
}

/// Builds the GLB of a scene.
///
/// # Errors
/// A message when export is unavailable or fails.
pub fn export_glb(_scene: &Scene) -> Result<Vec<u8>, String> {
    Err(unavailable_reason().unwrap_or("export failed").to_owned())
}
