//! Edit jobs of a finished scene: what the routes accept, the edit's row and result, and the
//! texture proposal (paper Sec. 3.3).

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use zeroscene_core::geom::pose::Similarity;
use zeroscene_core::texturing::views::View;

use crate::status::JobStatus;

/// What an edit job does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum EditKind {
    /// Re-run layout for one object (its current mesh).
    Layout,
    /// Re-lift one object's mesh, then layout.
    Meshes,
    /// Redo one object's occlusion completion, then meshes and layout.
    Instances,
    /// Box-prompted segmentation of a missed instance.
    AddInstance,
    /// Split one instance, one seed click per piece.
    SplitInstance,
    /// Merge instances into the first.
    MergeInstances,
    /// The user's own mesh for an instance, then layout.
    MeshUpload,
    /// A texture proposal, applied only when accepted.
    Texture,
    /// Physics-aware correction of the current scene: objects rest on their supports without
    /// interpenetrating (`POST /api/scenes/{id}/settle`).
    Settle,
}

impl EditKind {
    pub const ALL: [EditKind; 9] = [
        EditKind::Layout,
        EditKind::Meshes,
        EditKind::Instances,
        EditKind::AddInstance,
        EditKind::SplitInstance,
        EditKind::MergeInstances,
        EditKind::MeshUpload,
        EditKind::Texture,
        EditKind::Settle,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            EditKind::Layout => "layout",
            EditKind::Meshes => "meshes",
            EditKind::Instances => "instances",
            EditKind::AddInstance => "add_instance",
            EditKind::SplitInstance => "split_instance",
            EditKind::MergeInstances => "merge_instances",
            EditKind::MeshUpload => "mesh_upload",
            EditKind::Texture => "texture",
            EditKind::Settle => "settle",
        }
    }

    pub fn parse(s: &str) -> Option<EditKind> {
        EditKind::ALL.into_iter().find(|k| k.as_str() == s)
    }
}

/// An edit job's row (`GET /api/scenes/{id}/edits/{edit}`, and `edits` of the scene).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct EditRecord {
    pub edit: String,
    pub kind: EditKind,
    pub status: JobStatus,
    pub error: Option<String>,
    pub code: Option<String>,
    pub result: Option<EditResult>,
    pub attempts: i64,
    pub created_ms: i64,
    pub updated_ms: i64,
}

/// What a finished edit produced.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(untagged)]
pub enum EditResult {
    /// A texture proposal.
    Texture(Box<TextureResult>),
    /// A settle edit: what moved or was cut, and the scene's new physics section. Before
    /// `Objects`, which would also accept its JSON (its only required field is `objects`).
    Settle(Box<SettleResult>),
    /// A stage or instance edit: the objects it changed.
    Objects(ObjectsResult),
}

impl EditResult {
    /// The texture proposal, if this is one.
    pub fn texture(&self) -> Option<&TextureResult> {
        match self {
            EditResult::Texture(t) => Some(t),
            EditResult::Objects(_) | EditResult::Settle(_) => None,
        }
    }

    /// The settle result, if this is one.
    pub fn settle(&self) -> Option<&SettleResult> {
        match self {
            EditResult::Settle(s) => Some(s),
            _ => None,
        }
    }

    /// Every file name the result mentions (the edit's files that may be served).
    pub fn files(&self) -> Vec<&str> {
        match self {
            EditResult::Objects(_) | EditResult::Settle(_) => Vec::new(),
            EditResult::Texture(t) => {
                let mut out = vec![
                    t.mesh.as_str(),
                    t.views_file.as_str(),
                    t.maps.base_color.as_str(),
                    t.maps.metallic_roughness.as_str(),
                    t.maps.normal.as_str(),
                ];
                for v in &t.views {
                    out.push(v.file.as_str());
                    if let Some(u) = &v.user_image {
                        out.push(u.as_str());
                    }
                }
                out
            }
        }
    }
}

/// The objects a stage or instance edit changed.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct ObjectsResult {
    /// Objects meshed or placed again.
    pub objects: Vec<String>,
    /// Objects that did not exist before (instance edits).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub new_objects: Option<Vec<String>>,
    /// Objects that are gone (a merge).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub removed_objects: Option<Vec<String>>,
}

/// The body of `POST /api/scenes/{id}/settle`: which objects to settle and the user's word on
/// what rests on what.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, JsonSchema, Default)]
#[serde(deny_unknown_fields)]
pub struct SettleRequest {
    /// Foreground asset ids to settle; `null` (or absent): all of them. The others stay where
    /// they are but still support and block.
    #[serde(default)]
    pub objects: Option<Vec<String>>,
    /// Overrides of the relation graph, by object id: the asset id of its support (a plane or
    /// another object), or `null`: it rests on nothing and is left where it is.
    #[serde(default, skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    pub supports: std::collections::BTreeMap<String, Option<String>>,
}

/// What a settle edit did (the result of an edit of kind `settle`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct SettleResult {
    /// Objects whose pose or mesh changed.
    pub objects: Vec<String>,
    /// Objects whose (generated) mesh was cut at its support or a neighbour.
    pub cut: Vec<String>,
    /// The scene's physics section after the edit (also the document's `physics`).
    pub physics: crate::pipeline::PhysicsDoc,
    /// Whether `POST .../edits/{edit}/revert` put the poses, meshes and physics section from
    /// before the edit back.
    #[serde(default)]
    pub reverted: bool,
}

/// Where a texture proposal stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum ProposalStatus {
    Proposed,
    Accepted,
    Reverted,
    Discarded,
}

impl ProposalStatus {
    pub fn as_str(self) -> &'static str {
        match self {
            ProposalStatus::Proposed => "proposed",
            ProposalStatus::Accepted => "accepted",
            ProposalStatus::Reverted => "reverted",
            ProposalStatus::Discarded => "discarded",
        }
    }
}

/// A texture proposal (paper Sec. 3.3): the views, the PBR maps and the retextured mesh.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct TextureResult {
    pub object: String,
    pub prompt: String,
    pub seed: u64,
    pub status: ProposalStatus,
    pub views: Vec<ViewInfo>,
    pub texture_size: u32,
    pub view_resolution: u32,
    pub super_resolution: Option<u32>,
    pub backproject: BackprojectInfo,
    pub maps: PbrMaps,
    /// The retextured mesh's GLB file.
    pub mesh: String,
    /// All views as one JSON file.
    pub views_file: String,
    pub metrics: TextureMetrics,
}

/// One view of a texture proposal: its camera ([`zeroscene_core::texturing`]'s view form), its
/// image file and where the image came from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct ViewInfo {
    /// Back-projection weight of the view (paper Sec. 3.3).
    pub weight: f32,
    /// Row-major 4x4: object frame to the view's OpenCV camera frame.
    pub camera_from_object: [[f32; 4]; 4],
    /// Row-major 4x4 inverse of `camera_from_object`.
    pub world_from_camera: [[f32; 4]; 4],
    /// The camera centre in the object frame.
    pub camera_position: [f32; 3],
    pub fov_y_deg: f32,
    pub fx: f32,
    pub fy: f32,
    pub cx: f32,
    pub cy: f32,
    pub width: u32,
    pub height: u32,
    pub near_m: f32,
    pub far_m: f32,
    /// The view's image (`view-NN.png`).
    pub file: String,
    pub index: usize,
    /// Pixels the generator painted in this view.
    pub generated_pixels: usize,
    /// `generator`, or `user-image` for a view the user gave a picture for.
    pub source: String,
    /// The user's stored picture of this view (`input-view-NN.png`), when given.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub user_image: Option<String>,
}

impl ViewInfo {
    /// View `index` of a proposal: its camera in core's form, its file `view-NN.png`, and, for a
    /// view the user gave a picture for, that picture's file.
    pub fn new(index: usize, view: &View, generated_pixels: usize, user_image: Option<String>) -> Self {
        let c = &view.camera;
        let rows = |m: &glam::Mat4| m.transpose().to_cols_array_2d();
        Self {
            weight: view.weight,
            camera_from_object: rows(&view.camera_from_object),
            world_from_camera: rows(&view.camera_from_object.inverse()),
            camera_position: view.camera_position_in_object.to_array(),
            fov_y_deg: c.fov_y_rad().to_degrees(),
            fx: c.fx,
            fy: c.fy,
            cx: c.cx,
            cy: c.cy,
            width: c.width,
            height: c.height,
            near_m: view.near_m,
            far_m: view.far_m,
            file: format!("view-{index:02}.png"),
            index,
            generated_pixels,
            source: if user_image.is_some() { USER_IMAGE_SOURCE.to_owned() } else { GENERATOR_SOURCE.to_owned() },
            user_image,
        }
    }

    /// The core view back (validated by [`zeroscene_core::texturing::views::view_from_json`]).
    ///
    /// # Errors
    /// A message when a number is not finite or a size is zero.
    pub fn to_view(&self) -> Result<View, String> {
        let v = serde_json::to_value(self).map_err(|e| e.to_string())?;
        zeroscene_core::texturing::views::view_from_json(&v).map_err(|e| e.to_string())
    }
}

/// [`ViewInfo::source`] of a view made by the generator.
pub const GENERATOR_SOURCE: &str = "generator";
/// [`ViewInfo::source`] of a view that came from the user's picture.
pub const USER_IMAGE_SOURCE: &str = "user-image";

/// The back-projection settings the proposal used (the page repeats them).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct BackprojectInfo {
    pub max_angle_deg: f32,
    pub depth_tolerance_px: f32,
}

/// File names of the PBR maps.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct PbrMaps {
    pub base_color: String,
    pub metallic_roughness: String,
    pub normal: String,
}

/// How the proposal was made and how well the views cover the texture.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct TextureMetrics {
    /// Fraction of the texels that some view sees.
    pub seen_fraction: f32,
    pub view_disagreement: f32,
    pub generated_pixels: usize,
    /// Views that came from the user's pictures.
    pub user_views: Vec<usize>,
    pub charts: usize,
    pub material: String,
    pub implementations: TextureImplementations,
    pub duration_ms: u64,
}

/// What ran for each part of a texture proposal.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct TextureImplementations {
    pub generator: Option<String>,
    pub delight: Option<String>,
    pub super_resolution: Option<String>,
    pub backproject: Option<String>,
}

/// The body of `POST /api/scenes/{id}/instances`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(tag = "op", rename_all = "snake_case", deny_unknown_fields)]
pub enum InstanceOp {
    /// Box-prompted segmentation: `[x0, y0, x1, y1]` photo pixels.
    Add {
        #[serde(rename = "box")]
        bbox: [f64; 4],
    },
    /// Split `object`, one seed click (photo pixels) per piece.
    Split { object: String, points: Vec<[f64; 2]> },
    /// Merge `objects` into the first.
    Merge { objects: Vec<String> },
}

/// The body of `PATCH /api/scenes/{id}/objects/{object}`: a pose edited in the browser and/or a
/// new name.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema, Default)]
#[serde(deny_unknown_fields)]
pub struct ObjectPatch {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(schema_with = "crate::schema::optional_similarity")]
    pub camera_from_object: Option<Similarity>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(length(max = 128))]
    pub name: Option<String>,
}

/// The JSON body of the texture route (or its multipart part `params`).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct TextureParams {
    /// May be empty only when every view has a picture (multipart).
    #[schemars(length(max = 1000))]
    pub prompt: String,
    #[serde(default)]
    pub seed: u64,
    /// The first N of the paper's 10 views (default 10).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub views: Option<usize>,
    /// Side of the output textures (default 2048).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub texture_size: Option<u32>,
}

/// `202` of every route that queues an edit job.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Queued {
    pub id: String,
    pub edit: String,
    pub status: JobStatus,
    /// The scene's last event id before this edit's first event: `GET
    /// /api/scenes/{id}/events?after=N` streams only what follows.
    pub events_after: i64,
}
