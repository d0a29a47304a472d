//! Scene GLB export: the one place the backend calls the glTF writer of `zeroscene-core`
//! (`gltf::export_glb`: one node per asset, PBR materials, embedded textures).

use zeroscene_core::scene::Scene;

/// Builds the GLB of a scene.
///
/// # Errors
/// The writer's message when an asset cannot be exported.
pub fn export_glb(scene: &Scene) -> Result<Vec<u8>, String> {
    zeroscene_core::formats::gltf::export_glb(scene).map_err(|e| e.to_string())
}
