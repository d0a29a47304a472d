//! The OpenAPI 3.1 document served at `/api/openapi.json`, written by hand next to the routes.

use serde_json::{json, Value};

fn error_response(description: &str) -> Value {
    json!({ "description": description, "content": { "application/json": { "schema": { "$ref": "#/components/schemas/Error" } } } })
}

fn id_param() -> Value {
    json!({ "name": "id", "in": "path", "required": true, "description": "Opaque scene id (32 hex digits).", "schema": { "type": "string", "pattern": "^[0-9a-f]{32}$" } })
}

/// The whole document.
pub fn document() -> Value {
    let not_found = error_response("No scene with this id.");
    json!({
        "openapi": "3.1.0",
        "info": {
            "title": "ZeroScene API",
            "version": super::VERSION,
            "description": "Single photo to editable 3D scene. Errors are always JSON `{\"error\": message, \"code\": stable_code}`. When the server runs with `--token`, every route except /api/health and /api/openapi.json needs `Authorization: Bearer TOKEN` (or `?token=TOKEN`, for EventSource)."
        },
        "components": {
            "securitySchemes": { "bearer": { "type": "http", "scheme": "bearer" } },
            "schemas": {
                "Error": { "type": "object", "required": ["error", "code"], "properties": {
                    "error": { "type": "string" },
                    "code": { "type": "string", "enum": ["too_large", "too_many_pixels", "unsupported_type", "corrupt_image", "bad_intrinsics", "bad_depth_scale", "depth_mismatch", "bad_depth", "bad_multipart", "missing_field", "unknown_field", "unknown_scene", "unknown_object", "unknown_asset", "unknown_stage", "not_ready", "not_implemented", "unauthorized", "queue_full", "model_unavailable", "remote_model_failed", "model_failed", "storage", "internal"] }
                } },
                "Role": { "type": "object", "properties": { "implementation": { "type": "string", "examples": ["onnx:isnet", "embedded:lanczos3", "http:hunyuan3d:sync"] }, "configured": { "type": "boolean" } } },
                "Models": { "type": "object", "additionalProperties": { "$ref": "#/components/schemas/Role" },
                    "description": "Keys: segment, depth, inpaint, image_to_3d, text_to_image, super_resolution, delight, pbr." },
                "Progress": { "type": "object", "properties": {
                    "type": { "const": "progress" },
                    "stage": { "type": "string", "enum": ["decode", "segment", "depth", "point_cloud", "instances", "meshes", "layout", "background", "export"] },
                    "fraction": { "type": "number", "minimum": 0, "maximum": 1 },
                    "message": { "type": "string" },
                    "implementation": { "type": ["string", "null"] }
                } },
                "SceneStatus": { "type": "object", "properties": {
                    "id": { "type": "string" },
                    "status": { "type": "string", "enum": ["queued", "running", "done", "failed", "cancelled"] },
                    "error": { "type": ["string", "null"] },
                    "code": { "type": ["string", "null"] },
                    "attempts": { "type": "integer" },
                    "progress": { "oneOf": [{ "$ref": "#/components/schemas/Progress" }, { "type": "null" }] },
                    "document": { "type": ["object", "null"], "description": "The scene document when status is done: image size, camera (OpenCV pinhole), camera_source, depth_source, stages (status done/not_available with the implementation that ran), assets (file names) and scene (core Scene)." }
                } }
            }
        },
        "security": [{ "bearer": [] }],
        "paths": {
            "/api/health": { "get": { "summary": "Health, build version and the implementation of every model role.", "security": [],
                "responses": { "200": { "description": "OK", "content": { "application/json": { "schema": { "type": "object", "properties": { "status": { "const": "ok" }, "version": { "type": "string" }, "models": { "$ref": "#/components/schemas/Models" }, "workers": { "type": "integer" }, "queued": { "type": "integer" } } } } } } } } },
            "/api/openapi.json": { "get": { "summary": "This document.", "security": [], "responses": { "200": { "description": "OpenAPI 3.1" } } } },
            "/api/models": { "get": { "summary": "Configured model roles.", "responses": { "200": { "description": "OK", "content": { "application/json": { "schema": { "type": "object", "properties": { "version": { "type": "string" }, "models": { "$ref": "#/components/schemas/Models" } } } } } }, "401": error_response("Missing or wrong token.") } } },
            "/api/scenes": { "post": {
                "summary": "Create a scene job from a photo (optionally a depth map with its scale, and intrinsics).",
                "requestBody": { "required": true, "content": { "multipart/form-data": { "schema": { "type": "object", "required": ["photo"], "properties": {
                    "photo": { "type": "string", "format": "binary", "description": "PNG or JPEG (sniffed from content). 8/16-bit grey, RGB, RGBA; CMYK JPEG; EXIF orientation applied." },
                    "depth": { "type": "string", "format": "binary", "description": "Single-channel 8/16-bit PNG, same size as the photo after orientation; 0 = no measurement." },
                    "depth_scale": { "type": "string", "description": "Metres per depth unit, e.g. 0.001. Required with depth." },
                    "intrinsics": { "type": "string", "description": "fx,fy,cx,cy in pixels. Default: 60 degree vertical field of view, centred." }
                } } } } },
                "responses": {
                    "201": { "description": "Accepted", "content": { "application/json": { "schema": { "type": "object", "properties": { "id": { "type": "string" }, "status": { "const": "queued" } } } } } },
                    "400": error_response("Malformed multipart, missing or unknown field, bad intrinsics or depth scale."),
                    "401": error_response("Missing or wrong token."),
                    "413": error_response("Upload or decoded pixel count too large."),
                    "415": error_response("Not a PNG or JPEG."),
                    "422": error_response("Corrupt image, or a depth map that does not fit the photo."),
                    "503": error_response("The job queue is full.")
                } } },
            "/api/scenes/{id}": {
                "parameters": [id_param()],
                "get": { "summary": "Status of a job, with its scene document when done.", "responses": { "200": { "description": "OK", "content": { "application/json": { "schema": { "$ref": "#/components/schemas/SceneStatus" } } } }, "404": not_found } },
                "delete": { "summary": "Cancel a queued or running job (a finished job is left as it is).", "responses": { "200": { "description": "OK" }, "404": not_found } }
            },
            "/api/scenes/{id}/cancel": { "parameters": [id_param()], "post": { "summary": "Cancel (same as DELETE).", "responses": { "200": { "description": "OK" }, "404": not_found } } },
            "/api/scenes/{id}/events": { "parameters": [id_param()], "get": {
                "summary": "Server-Sent Events: every stored event from the start, then live ones until the job ends. Event types: status ({status, error?}), progress (Progress), resumed.",
                "responses": { "200": { "description": "text/event-stream", "content": { "text/event-stream": { "schema": { "type": "string" } } } }, "404": not_found } } },
            "/api/scenes/{id}/assets/{name}": { "parameters": [id_param(), { "name": "name", "in": "path", "required": true, "schema": { "type": "string", "enum": ["photo.png", "mask.png", "depth.png", "points.ply", "scene.glb"] } }],
                "get": { "summary": "A file of a finished job: photo (orientation applied), foreground mask, depth (16-bit PNG, millimetres), point cloud (binary PLY, OpenCV camera frame, metres, with a foreground label).",
                    "responses": { "200": { "description": "The file" }, "404": error_response("Unknown scene or asset name."), "409": error_response("The job is not done.") } } },
            "/api/scenes/{id}/scene.glb": { "parameters": [id_param()], "get": { "summary": "The scene as one GLB.", "responses": { "200": { "description": "model/gltf-binary" }, "404": not_found, "409": error_response("Scene not ready.") } } },
            "/api/scenes/{id}/objects/{object}/object.glb": { "parameters": [id_param(), { "name": "object", "in": "path", "required": true, "schema": { "type": "string" } }],
                "get": { "summary": "One object as GLB.", "responses": { "200": { "description": "model/gltf-binary" }, "404": error_response("Unknown scene or object."), "409": error_response("Scene not ready.") } } },
            "/api/scenes/{id}/objects/{object}/stages/{stage}": { "parameters": [id_param(), { "name": "object", "in": "path", "required": true, "schema": { "type": "string" } }, { "name": "stage", "in": "path", "required": true, "schema": { "type": "string" } }],
                "post": { "summary": "Re-run one stage for one object.", "responses": { "200": { "description": "Re-run queued" }, "400": error_response("Unknown stage."), "404": error_response("Unknown scene or object."), "409": error_response("Scene not ready."), "501": error_response("The stage is not available in this build.") } } }
        }
    })
}
