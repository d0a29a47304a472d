//! Scene exports: the one place the backend calls the glTF writer of `zeroscene-core`
//! (`gltf::export_glb_with_physics`: one node per asset, PBR materials, embedded textures, rigid
//! bodies and colliders through the Khronos physics extensions) and the simulator writers
//! (`physics::export_simulator`: MJCF or URDF with OBJ meshes, zipped for the HTTP route).

use zeroscene_api::pipeline::InstanceDoc;
use zeroscene_api::SceneDocument;
use zeroscene_core::physics::{export_simulator, measure, Provenance, ScenePhysics, SettleConfig, SimFile, SimFormat};
use zeroscene_core::scene::{Asset, Scene};

/// Relief meshes are lifted from one view (their hidden sides may yield); uploaded meshes and
/// the image-to-3D role's complete shapes are models (only their pose moves).
pub fn provenance_of(asset: &Asset, docs: &[InstanceDoc]) -> Provenance {
    match docs.iter().find(|d| d.object == asset.id) {
        Some(d) if d.mesh == "core:relief" => Provenance::Generated,
        _ => Provenance::Model,
    }
}

/// The label of the instance that became asset `id` (its density's key).
pub fn label_of(id: &str, docs: &[InstanceDoc]) -> Option<String> {
    docs.iter().find(|d| d.object == id).map(|d| d.label.clone())
}

/// Builds the GLB of a scene without physics (single objects, other callers).
///
/// # Errors
/// The writer's message when an asset cannot be exported.
pub fn export_glb(scene: &Scene) -> Result<Vec<u8>, String> {
    zeroscene_core::formats::gltf::export_glb(scene).map_err(|e| e.to_string())
}

/// Builds the GLB of a scene with its physics (the pipeline's, when it has it).
///
/// # Errors
/// The writer's message when an asset or a body cannot be exported.
pub fn export_glb_with_physics(scene: &Scene, physics: Option<&ScenePhysics>) -> Result<Vec<u8>, String> {
    zeroscene_core::formats::gltf::export_glb_with_physics(scene, physics).map_err(|e| e.to_string())
}

/// The physics of a scene as it stands, nothing moved (`settle::measure`): provenance from
/// `provenance(asset)`, densities from `label_of(asset id)`.
pub fn measured_physics(
    scene: &Scene,
    provenance: &dyn Fn(&Asset) -> Provenance,
    label_of: &dyn Fn(&str) -> Option<String>,
) -> ScenePhysics {
    let report = measure(scene, provenance, &SettleConfig::default());
    ScenePhysics::from_report(scene, &report, label_of)
}

/// The measured physics of a scene whose objects came from `docs`: provenance and labels from
/// those instances.
pub fn instances_physics(scene: &Scene, docs: &[InstanceDoc]) -> ScenePhysics {
    measured_physics(scene, &|a: &Asset| provenance_of(a, docs), &|id: &str| label_of(id, docs))
}

/// The measured physics of a stored document.
pub fn document_physics(doc: &SceneDocument) -> ScenePhysics {
    instances_physics(&doc.scene, &doc.instances)
}

/// The scene GLB of a stored document (edits re-export with this), physics included.
///
/// # Errors
/// As [`export_glb_with_physics`].
pub fn export_document_glb(doc: &SceneDocument) -> Result<Vec<u8>, String> {
    export_glb_with_physics(&doc.scene, Some(&document_physics(doc)))
}

/// The simulator files of a scene GLB: its physics extensions when present, else measured from
/// its scene (every object a model, default densities: a GLB alone has no instance labels).
///
/// # Errors
/// A file that is not a ZeroScene GLB.
pub fn simulator_files(glb: &[u8], format: SimFormat) -> Result<Vec<SimFile>, String> {
    use zeroscene_core::formats::gltf::{import_scene_glb, import_scene_physics};
    let scene = import_scene_glb(glb).map_err(|e| format!("reading the scene GLB: {e}"))?;
    let physics = match import_scene_physics(glb).map_err(|e| format!("reading the GLB's physics: {e}"))? {
        Some(p) => p,
        None => measured_physics(&scene, &|_| Provenance::Model, &|_| None),
    };
    Ok(export_simulator(&scene, &physics, format))
}

/// A zip archive (deflate) of `files`, each under `folder/`.
///
/// # Errors
/// The zip writer's message.
pub fn zip_files(folder: &str, files: &[SimFile]) -> Result<Vec<u8>, String> {
    use std::io::Write as _;
    let mut zip = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
    let options = zip::write::SimpleFileOptions::default().compression_method(zip::CompressionMethod::Deflated);
    for f in files {
        zip.start_file(format!("{folder}/{}", f.path), options).map_err(|e| e.to_string())?;
        zip.write_all(&f.bytes).map_err(|e| e.to_string())?;
    }
    Ok(zip.finish().map_err(|e| e.to_string())?.into_inner())
}
