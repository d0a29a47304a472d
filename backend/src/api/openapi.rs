//! The OpenAPI 3.1 document served at `/api/openapi.json`: the paths (summaries, parameters,
//! status codes) are written here next to the routes; every body schema is generated from the
//! contract's types in `zeroscene-api` ([`zeroscene_api::schema::components`]).

use serde_json::{json, Value};

fn error_response(description: &str) -> Value {
    json!({ "description": description, "content": { "application/json": { "schema": { "$ref": "#/components/schemas/Error" } } } })
}

fn id_param() -> Value {
    json!({ "name": "id", "in": "path", "required": true, "description": "Opaque scene id (32 hex digits).", "schema": { "type": "string", "pattern": "^[0-9a-f]{32}$" } })
}

fn object_param() -> Value {
    json!({ "name": "object", "in": "path", "required": true, "description": "A scene asset id (`doc.scene.assets[].id`, e.g. object-1, plane-0).", "schema": { "type": "string" } })
}

fn edit_param() -> Value {
    json!({ "name": "edit", "in": "path", "required": true, "description": "Opaque edit id (32 hex digits).", "schema": { "type": "string", "pattern": "^[0-9a-f]{32}$" } })
}

fn queued() -> Value {
    json!({ "description": "Edit job queued", "content": { "application/json": { "schema": { "$ref": "#/components/schemas/Queued" } } } })
}

fn json_body(description: &str, schema: &str) -> Value {
    json!({ "description": description, "content": { "application/json": { "schema": { "$ref": format!("#/components/schemas/{schema}") } } } })
}

fn cancelled() -> Value {
    json_body("What was cancelled (false: it had ended already)", "Cancelled")
}

fn document_response() -> Value {
    json!({ "description": "The updated scene document", "content": { "application/json": { "schema": { "$ref": "#/components/schemas/DocumentResponse" } } } })
}

/// The scene-edit routes (kept apart: one `json!` for everything exceeds the macro recursion limit).
fn edit_paths() -> Vec<(&'static str, Value)> {
    vec![
        (
            "/api/scenes/{id}/objects/{object}/stages/{stage}",
            json!({ "parameters": [id_param(), object_param(), { "name": "stage", "in": "path", "required": true, "schema": { "type": "string" } }],
                "post": { "summary": "Re-run one stage for one foreground object as an edit job: `meshes` (re-lift its mesh, then layout), `layout` (layout only), `instances` (occlusion completion, meshes, layout).",
                    "responses": { "202": queued(), "404": error_response("Unknown scene, object or stage."), "409": error_response("Scene not ready."), "422": error_response("A stage that runs once per scene (decode, segment, depth, point_cloud, background, export), a background plane, or layout of an object without a mesh."), "503": error_response("The job queue is full.") } } }),
        ),
        (
            "/api/scenes/{id}/objects/{object}",
            json!({ "parameters": [id_param(), object_param()],
                "patch": { "summary": "Save a pose edited in the browser and/or rename (synchronous; scene.glb regenerated).",
                    "requestBody": { "required": true, "content": { "application/json": { "schema": { "$ref": "#/components/schemas/ObjectPatch" } } } },
                    "responses": { "200": document_response(), "400": error_response("Bad JSON, empty patch, bad pose or name."), "404": error_response("Unknown scene or object."), "409": error_response("Scene not ready.") } },
                "delete": { "summary": "Remove the asset (and its instance); its id is never reused. What was removed (asset, instance entry, instance mask) is kept on the server for `restore`.", "responses": { "200": document_response(), "404": error_response("Unknown scene or object."), "409": error_response("Scene not ready.") } } }),
        ),
        (
            "/api/scenes/{id}/objects/{object}/restore",
            json!({ "parameters": [id_param(), object_param()],
                "post": { "summary": "Undo a delete: the object comes back exactly as it was deleted (same id, pose, mesh, material, name; its instance entry and mask), scene.glb and points.ply's instance ids rewritten (synchronous). Restoring again is refused (409).",
                    "responses": { "200": document_response(), "404": error_response("Unknown scene (`unknown_scene`), or the object is not a deleted one (`not_deleted`)."), "409": error_response("Scene not ready (`not_ready`), or an object with that id is in the scene (`conflict`: not deleted, or restored already).") } } }),
        ),
        (
            "/api/scenes/{id}/objects/{object}/mesh",
            json!({ "parameters": [id_param(), object_param()],
                "put": { "summary": "The user's own mesh for a foreground instance; then its layout re-runs (edit job of kind mesh_upload).",
                    "requestBody": { "required": true, "content": { "multipart/form-data": { "schema": { "type": "object", "required": ["mesh"], "properties": { "mesh": { "type": "string", "format": "binary", "description": "GLB, glTF with embedded buffers, OBJ or PLY (sniffed from the content), at most the upload limit." } } } } } },
                    "responses": { "202": queued(), "400": error_response("Malformed multipart, missing or unknown field."), "404": error_response("Unknown scene or object."), "409": error_response("Scene not ready."), "413": error_response("Too large."), "415": error_response("Not a mesh format."), "422": error_response("The mesh cannot be read or has no triangles; a background plane.") } } }),
        ),
        (
            "/api/scenes/{id}/objects/{object}/texture",
            json!({ "parameters": [id_param(), object_param()],
                "post": { "summary": "Texture proposal from a prompt (paper Sec. 3.3), an edit job of kind texture; each generated view is announced by an edit event with its `file`. Applied only by accept. The multipart form adds the user's pictures of views (part `view-N`, N = view index, 0 = front): each is centre-cropped to the view, resized to the generation resolution and used as that view's image where the mesh is visible (event implementation and view `source` `user-image`); the other views are generated only where it does not reach.",
                    "requestBody": { "required": true, "content": {
                        "application/json": { "schema": { "$ref": "#/components/schemas/TextureParams" } },
                        "multipart/form-data": { "schema": { "type": "object", "required": ["params"], "properties": { "params": { "type": "string", "description": "The JSON body above, as text." } }, "patternProperties": { "^view-[0-9]{1,3}$": { "type": "string", "format": "binary", "description": "PNG or JPEG (content-sniffed), at most the upload limit and its pixel limits, for view N < views; each view at most once." } } } } } },
                    "responses": { "202": queued(), "400": error_response("Bad JSON, bad multipart, missing `params`, unknown part."), "404": error_response("Unknown scene or object."), "409": error_response("Scene not ready."), "413": error_response("A picture over the upload limit (too_large) or its pixel limits (too_many_pixels)."), "415": error_response("A picture that is not a PNG or JPEG."), "422": error_response("Empty or long prompt, views or texture_size out of range (bad_texture_params); a picture for a view outside the views requested or given twice (bad_view_index); an unreadable picture (corrupt_image).") } } }),
        ),
        (
            "/api/scenes/{id}/instances",
            json!({ "parameters": [id_param()],
                "post": { "summary": "Edit the instance masks, then complete, mesh and place the affected instances (edit job of kind add_instance, split_instance or merge_instances). New object ids never reuse old ones.",
                    "requestBody": { "required": true, "content": { "application/json": { "schema": { "$ref": "#/components/schemas/InstanceOp" } } } },
                    "responses": { "202": queued(), "400": error_response("Bad JSON or op, bad box, fewer than 2 points or a point outside the object, fewer than 2 objects."), "404": error_response("Unknown scene or object."), "409": error_response("Scene not ready."), "422": error_response("A background plane.") } } }),
        ),
        (
            "/api/scenes/{id}/settle",
            json!({ "parameters": [id_param()],
                "post": { "summary": "Settle the scene as it is now (physics, edit job of kind settle): every object named (all foreground objects when `objects` is null) is made to rest on its support without interpenetrating its neighbours; the others stay but still support and block. `supports` overrides what an object rests on (an asset id, or null: nothing). Model meshes only move; generated (relief) meshes slide along the camera rays and are cut where they enter their support or a neighbour. scene.glb gets the new poses and cut meshes, the document's `physics` section is rewritten; the edit's result is a SettleResult. Undo with `POST .../edits/{edit}/revert`.",
                    "requestBody": { "required": true, "content": { "application/json": { "schema": { "$ref": "#/components/schemas/SettleRequest" } } } },
                    "responses": { "202": queued(), "400": error_response("Bad JSON, an empty or repeated `objects` list."), "404": error_response("Unknown scene or object."), "409": error_response("Scene not ready."), "422": error_response("A background plane as an object to settle (not_foreground); a support that is not another asset of the scene (bad_support)."), "503": error_response("The job queue is full.") } } }),
        ),
        (
            "/api/scenes/{id}/edits/{edit}",
            json!({ "parameters": [id_param(), edit_param()],
                "get": { "summary": "One edit's row.", "responses": { "200": { "description": "OK", "content": { "application/json": { "schema": { "$ref": "#/components/schemas/EditRecord" } } } }, "404": error_response("Unknown scene or edit.") } },
                "delete": { "summary": "Cancel a queued or running edit.", "responses": { "200": cancelled(), "404": error_response("Unknown scene or edit.") } } }),
        ),
        (
            "/api/scenes/{id}/edits/{edit}/cancel",
            json!({ "parameters": [id_param(), edit_param()], "post": { "summary": "Cancel (same as DELETE).", "responses": { "200": cancelled(), "404": error_response("Unknown scene or edit.") } } }),
        ),
        (
            "/api/scenes/{id}/edits/{edit}/files/{name}",
            json!({ "parameters": [id_param(), edit_param(), { "name": "name", "in": "path", "required": true, "schema": { "type": "string", "pattern": "^[a-z0-9][a-z0-9_-]{0,63}\\.(png|json|glb)$" } }],
                "get": { "summary": "A file of an edit, named in its result or its events (views, maps, mesh.glb).", "responses": { "200": { "description": "image/png, model/gltf-binary or application/json" }, "404": error_response("Unknown scene, edit or file.") } } }),
        ),
        (
            "/api/scenes/{id}/edits/{edit}/accept",
            json!({ "parameters": [id_param(), edit_param()],
                "post": { "summary": "Apply a proposed texture: the object's mesh and material become the proposed ones (base colour, metallic-roughness, normal textures); scene.glb regenerated.", "responses": { "200": document_response(), "404": error_response("Unknown scene or edit."), "409": error_response("Not a finished texture proposal, or not `proposed`.") } } }),
        ),
        (
            "/api/scenes/{id}/edits/{edit}/revert",
            json!({ "parameters": [id_param(), edit_param()],
                "post": { "summary": "Texture proposal accepted: restore the mesh from before. Proposed: discard it. A finished settle edit: its objects get their poses and meshes from before it, and the physics section too (once). scene.glb regenerated.", "responses": { "200": document_response(), "404": error_response("Unknown scene or edit."), "409": error_response("Not a texture proposal that is accepted or proposed, nor a finished settle edit not yet reverted.") } } }),
        ),
    ]
}

/// The whole document.
pub fn document() -> Value {
    let not_found = error_response("No scene with this id.");
    let mut doc = json!({
        "openapi": "3.1.0",
        "info": {
            "title": "ZeroScene API",
            "version": super::common::VERSION,
            "description": "Single photo to editable 3D scene. Errors are always JSON `{\"error\": message, \"code\": stable_code}`. When the server runs with `--token`, every route except /api/health and /api/openapi.json needs `Authorization: Bearer TOKEN` (or `?token=TOKEN`, for EventSource)."
        },
        "components": {
            "securitySchemes": { "bearer": { "type": "http", "scheme": "bearer" } },
            "schemas": {}
        },
        "security": [{ "bearer": [] }],
        "paths": {
            "/api/health": { "get": { "summary": "Health, build version and the implementation of every model role.", "security": [],
                "responses": { "200": json_body("OK", "Health") } } },
            "/api/openapi.json": { "get": { "summary": "This document.", "security": [], "responses": { "200": { "description": "OpenAPI 3.1", "content": { "application/json": { "schema": { "type": "object", "required": ["openapi", "paths", "components"] } } } } } } },
            "/api/models": { "get": { "summary": "Configured model roles.", "responses": { "200": json_body("OK", "ModelsReport"), "401": error_response("Missing or wrong token.") } } },
            "/api/scenes": { "post": {
                "summary": "Create a scene job from a photo (optionally a depth map with its scale, and intrinsics).",
                "requestBody": { "required": true, "content": { "multipart/form-data": { "schema": { "type": "object", "required": ["photo"], "properties": {
                    "photo": { "type": "string", "format": "binary", "description": "PNG or JPEG (sniffed from content). 8/16-bit grey, RGB, RGBA; CMYK JPEG; EXIF orientation applied." },
                    "depth": { "type": "string", "format": "binary", "description": "Single-channel 8/16-bit PNG, same size as the photo after orientation; 0 = no measurement." },
                    "depth_scale": { "type": "string", "description": "Metres per depth unit, e.g. 0.001. Required with depth." },
                    "intrinsics": { "type": "string", "description": "fx,fy,cx,cy in pixels. Default: the EXIF 35 mm focal length, else the focal length from the photo's vanishing points when confident, else a 60 degree vertical field of view; centred." },
                    "known_length": { "type": "string", "description": "x0,y0,x1,y1,metres: the distance between the surfaces seen at two photo pixels. Without depth it sets the scene's metric scale (else the assumed 1 m camera height); ignored with depth." },
                    "object_shape": { "type": "string", "enum": ["auto", "slab"], "description": "Volume of the objects meshed from the photo: auto (default: solid of revolution, box, point reflection or inflation, chosen per silhouette; the document's instances[].shape says which) or slab (the flat relief slab)." }
                } } } } },
                "responses": {
                    "201": json_body("Accepted", "Created"),
                    "400": error_response("Malformed multipart, missing or unknown field, bad intrinsics, depth scale or known length."),
                    "401": error_response("Missing or wrong token."),
                    "413": error_response("Upload or decoded pixel count too large."),
                    "415": error_response("Not a PNG or JPEG."),
                    "422": error_response("Corrupt image, or a depth map that does not fit the photo."),
                    "503": error_response("The job queue is full.")
                } } },
            "/api/scenes/{id}": {
                "parameters": [id_param()],
                "get": { "summary": "Status of a job, with its scene document when done.", "responses": { "200": { "description": "OK", "content": { "application/json": { "schema": { "$ref": "#/components/schemas/SceneStatus" } } } }, "404": not_found } },
                "delete": { "summary": "Cancel a queued or running job (a finished job is left as it is).", "responses": { "200": cancelled(), "404": not_found } }
            },
            "/api/scenes/{id}/cancel": { "parameters": [id_param()], "post": { "summary": "Cancel (same as DELETE).", "responses": { "200": cancelled(), "404": not_found } } },
            "/api/scenes/{id}/events": { "parameters": [id_param(), { "name": "after", "in": "query", "required": false, "description": "Only events with an id above this (also taken from a Last-Event-ID header).", "schema": { "type": "integer", "minimum": 0 } }], "get": {
                "summary": "Server-Sent Events: every stored event from the start, then live ones until the job ends. Event types: status ({status, error?}), progress (Progress), resumed, edit (EditEvent). Stays open while an edit of the scene is queued or running.",
                "responses": { "200": { "description": "text/event-stream; each event's data is a JobEvent (its `type` is the SSE event name, its SSE id the sequence number).", "content": { "text/event-stream": { "schema": { "type": "string" }, "x-event-data": { "$ref": "#/components/schemas/JobEvent" } } } }, "404": not_found } } },
            "/api/scenes/{id}/assets/{name}": { "parameters": [id_param(), { "name": "name", "in": "path", "required": true, "schema": { "type": "string", "enum": ["photo.png", "mask.png", "depth.png", "points.ply", "scene.glb"] } }],
                "get": { "summary": "A file of a finished job: photo (orientation applied), foreground mask, depth (16-bit PNG, millimetres), point cloud (binary PLY, OpenCV camera frame, metres, with a foreground label).",
                    "responses": { "200": { "description": "The file" }, "404": error_response("Unknown scene or asset name."), "409": error_response("The job is not done.") } } },
            "/api/scenes/{id}/scene.glb": { "parameters": [id_param()], "get": { "summary": "The scene as one GLB.", "responses": { "200": { "description": "model/gltf-binary" }, "404": not_found, "409": error_response("Scene not ready.") } } },
            "/api/scenes/{id}/export": { "parameters": [id_param(), { "name": "format", "in": "query", "required": true, "description": "`mjcf` (MuJoCo: scene.xml) or `urdf` (scene.urdf).", "schema": { "type": "string", "enum": ["urdf", "mjcf"] } }],
                "get": { "summary": "The scene for a simulator: a zip of one folder (`scene_mjcf/` or `scene_urdf/`) with the model file and its OBJ meshes (visual and convex collision hull per object, visual per plane; planes are static boxes), in the GLB's scene frame (glTF axes, metres) with gravity along the scene's down direction (MJCF `<option gravity>`, a comment in the URDF); masses from hull volume and a density per label.",
                    "responses": { "200": { "description": "application/zip (Content-Disposition: attachment)" }, "400": error_response("Missing or unknown format (`bad_format`)."), "404": not_found, "409": error_response("Scene not ready.") } } },
            "/api/scenes/{id}/objects/{object}/object.glb": { "parameters": [id_param(), { "name": "object", "in": "path", "required": true, "schema": { "type": "string" } }],
                "get": { "summary": "One object as GLB.", "responses": { "200": { "description": "model/gltf-binary" }, "404": error_response("Unknown scene or object."), "409": error_response("Scene not ready.") } } }
        }
    });
    if let Some(paths) = doc.get_mut("paths").and_then(Value::as_object_mut) {
        for (k, v) in edit_paths() {
            paths.insert(k.to_owned(), v);
        }
    }
    if let Some(schemas) = doc.pointer_mut("/components/schemas").and_then(Value::as_object_mut) {
        *schemas = zeroscene_api::schema::components();
    }
    doc
}
