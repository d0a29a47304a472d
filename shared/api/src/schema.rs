//! JSON Schemas of the core value types the contract carries (they are serde types of
//! `zeroscene-core`, which does not depend on schemars), and the list of the contract's
//! component schemas for the OpenAPI document.

use schemars::generate::SchemaSettings;
use schemars::{json_schema, JsonSchema, Schema, SchemaGenerator};

/// Where the OpenAPI document keeps its component schemas.
pub const COMPONENTS_PATH: &str = "/components/schemas";

/// `zeroscene_core::geom::pose::Similarity`.
pub fn similarity(_: &mut SchemaGenerator) -> Schema {
    json_schema!({
        "type": "object",
        "description": "p_camera = translation + scale * rotation(p_object); OpenCV camera frame, metres.",
        "required": ["rotation", "translation", "scale"],
        "properties": {
            "rotation": { "type": "array", "items": { "type": "number" }, "minItems": 4, "maxItems": 4, "description": "unit quaternion [x, y, z, w]" },
            "translation": { "type": "array", "items": { "type": "number" }, "minItems": 3, "maxItems": 3 },
            "scale": { "type": "number" }
        }
    })
}

/// `Option<Similarity>`.
pub fn optional_similarity(g: &mut SchemaGenerator) -> Schema {
    let s = similarity(g);
    json_schema!({ "anyOf": [s, { "type": "null" }] })
}

/// `zeroscene_core::geom::camera::PinholeCamera`.
pub fn camera(_: &mut SchemaGenerator) -> Schema {
    json_schema!({
        "type": "object",
        "description": "OpenCV pinhole camera, pixels.",
        "required": ["fx", "fy", "cx", "cy", "width", "height"],
        "properties": {
            "fx": { "type": "number" }, "fy": { "type": "number" }, "cx": { "type": "number" }, "cy": { "type": "number" },
            "width": { "type": "integer", "minimum": 0 }, "height": { "type": "integer", "minimum": 0 }
        }
    })
}

/// `zeroscene_core::scene::Scene`: the camera and every asset with its mesh and pose.
pub fn scene(g: &mut SchemaGenerator) -> Schema {
    let cam = camera(g);
    let pose = similarity(g);
    json_schema!({
        "type": "object",
        "description": "The scene in the OpenCV frame of the input camera (metres).",
        "required": ["assets"],
        "properties": {
            "camera": { "anyOf": [cam, { "type": "null" }] },
            "assets": { "type": "array", "items": {
                "type": "object",
                "required": ["id", "name", "kind", "mesh", "camera_from_object"],
                "properties": {
                    "id": { "type": "string", "description": "Stable id within the scene (object-N, plane-N); never reused." },
                    "name": { "type": "string" },
                    "kind": { "enum": ["foreground", "background"] },
                    "label": { "type": ["integer", "null"], "minimum": 0 },
                    "mesh": { "type": "object", "description": "zeroscene_core::geom::mesh::Mesh: positions, normals, uvs, indices, material (textures as PNG base64)." },
                    "camera_from_object": pose
                }
            } }
        }
    })
}

/// The error code: one of [`crate::error::SERVER_ERROR_CODES`].
pub fn error_code(_: &mut SchemaGenerator) -> Schema {
    json_schema!({ "type": "string", "enum": crate::error::SERVER_ERROR_CODES })
}

/// The generator used for the OpenAPI components (JSON Schema 2020-12, as OpenAPI 3.1 uses;
/// references point into `#/components/schemas`).
pub fn generator() -> SchemaGenerator {
    SchemaGenerator::new(SchemaSettings::draft2020_12().with(|s| {
        s.definitions_path = COMPONENTS_PATH.into();
        s.meta_schema = None;
    }))
}

fn add<T: JsonSchema>(g: &mut SchemaGenerator) {
    let _ = g.subschema_for::<T>();
}

/// Every component schema of the contract, by name (the types' names, `ErrorBody` as `Error`).
pub fn components() -> serde_json::Map<String, serde_json::Value> {
    let mut g = generator();
    add::<crate::ErrorBody>(&mut g);
    add::<crate::Health>(&mut g);
    add::<crate::ModelsReport>(&mut g);
    add::<crate::Created>(&mut g);
    add::<crate::SceneStatus>(&mut g);
    add::<crate::Cancelled>(&mut g);
    add::<crate::DocumentResponse>(&mut g);
    add::<crate::JobEvent>(&mut g);
    add::<crate::EditRecord>(&mut g);
    add::<crate::Queued>(&mut g);
    add::<crate::InstanceOp>(&mut g);
    add::<crate::ObjectPatch>(&mut g);
    add::<crate::TextureParams>(&mut g);
    add::<crate::SettleRequest>(&mut g);
    g.take_definitions(true)
}
