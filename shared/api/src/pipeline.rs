//! The scene pipeline as the API names it: stages, progress events, stage reports and the scene
//! document of a finished job (paper Sec. 3: instances and meshes 3.1, layout 3.1, background
//! planes 3.2).

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use zeroscene_core::geom::camera::PinholeCamera;
use zeroscene_core::scene::Scene;

/// Pipeline stages, in order. Their snake_case names are the API's `stage` strings.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Stage {
    /// Validate and decode the photo and the optional depth map (EXIF orientation applied).
    Decode,
    /// Foreground mask (ISNet, or the embedded fallback).
    Segment,
    /// Depth: the user's depth map, else the configured depth model, else the geometric prior.
    Depth,
    /// Back-project depth into a coloured point cloud and split it by the mask.
    PointCloud,
    /// Split into instances, complete occluded ones (paper Sec. 3.1).
    Instances,
    /// Image-to-3D per instance (paper Sec. 3.1).
    Meshes,
    /// Layout optimisation of every instance (paper Sec. 3.1, Eq. 1).
    Layout,
    /// Background planes (paper Sec. 3.2).
    Background,
    /// Physics-aware correction: objects rest on their supports, nothing interpenetrates
    /// (beyond the paper; off with `--paper`).
    Physics,
    /// The scene GLB.
    Export,
}

impl Stage {
    pub const ALL: [Stage; 10] = [
        Stage::Decode,
        Stage::Segment,
        Stage::Depth,
        Stage::PointCloud,
        Stage::Instances,
        Stage::Meshes,
        Stage::Layout,
        Stage::Background,
        Stage::Physics,
        Stage::Export,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Stage::Decode => "decode",
            Stage::Segment => "segment",
            Stage::Depth => "depth",
            Stage::PointCloud => "point_cloud",
            Stage::Instances => "instances",
            Stage::Meshes => "meshes",
            Stage::Layout => "layout",
            Stage::Background => "background",
            Stage::Physics => "physics",
            Stage::Export => "export",
        }
    }

    pub fn parse(name: &str) -> Option<Stage> {
        Stage::ALL.into_iter().find(|s| s.name() == name)
    }

    /// Position in [`Stage::ALL`].
    pub fn index(self) -> usize {
        Stage::ALL.iter().position(|s| *s == self).unwrap_or(0)
    }
}

/// One progress event of a scene job (SSE event `progress`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Progress {
    pub stage: Stage,
    /// Overall fraction of the job, 0..1, non-decreasing.
    #[schemars(range(min = 0.0, max = 1.0))]
    pub fraction: f32,
    pub message: String,
    /// Which implementation ran (e.g. `onnx:isnet`), when the stage uses a model role.
    pub implementation: Option<String>,
}

/// Status of one stage in the scene document.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum StageStatus {
    Done,
    NotAvailable,
    /// The stage ran but found nothing to do or failed softly (message says why).
    Skipped,
}

/// What one stage did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct StageReport {
    pub stage: Stage,
    pub status: StageStatus,
    pub implementation: Option<String>,
    pub message: String,
    pub duration_ms: u64,
}

/// Names of the files a finished job has. The API serves exactly these (a fixed list: no
/// client-controlled path reaches the filesystem).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum AssetFile {
    /// The decoded photo (orientation applied), PNG.
    Photo,
    /// Foreground mask, grey PNG (255 = foreground).
    Mask,
    /// Depth used, 16-bit PNG in millimetres.
    Depth,
    /// Point cloud, binary little-endian PLY (x y z in metres, OpenCV camera frame; r g b; label).
    PointCloud,
    /// The scene as one GLB.
    SceneGlb,
    /// The photo with every foreground instance removed (paper Sec. 3.2), PNG.
    ObjectFreePhoto,
}

impl AssetFile {
    pub const ALL: [AssetFile; 6] = [
        AssetFile::Photo,
        AssetFile::Mask,
        AssetFile::Depth,
        AssetFile::PointCloud,
        AssetFile::SceneGlb,
        AssetFile::ObjectFreePhoto,
    ];

    pub fn file_name(self) -> &'static str {
        match self {
            AssetFile::Photo => "photo.png",
            AssetFile::Mask => "mask.png",
            AssetFile::Depth => "depth.png",
            AssetFile::PointCloud => "points.ply",
            AssetFile::SceneGlb => "scene.glb",
            AssetFile::ObjectFreePhoto => "background.png",
        }
    }

    pub fn content_type(self) -> &'static str {
        match self {
            AssetFile::PointCloud => "application/octet-stream",
            AssetFile::SceneGlb => "model/gltf-binary",
            _ => "image/png",
        }
    }

    pub fn parse(name: &str) -> Option<AssetFile> {
        AssetFile::ALL.into_iter().find(|a| a.file_name() == name)
    }
}

/// What the scene document says about one instance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct InstanceDoc {
    pub id: u32,
    /// The scene asset id of its object.
    pub object: String,
    pub label: String,
    pub area_px: usize,
    /// `[x0, y0, x1, y1]`, max exclusive.
    pub bbox: [u32; 4],
    /// Occluded pixels filled by occlusion completion.
    pub completed_px: usize,
    /// Why occlusion completion was not possible, when it was not.
    pub completion_error: Option<String>,
    /// Implementation of its mesh.
    pub mesh: String,
    /// Final layout loss (squared Chamfer terms, paper Sec. 3.1).
    pub layout_loss: Option<f32>,
    /// IoU of the object's silhouette from the input camera with its mask, after the layout.
    #[serde(default)]
    pub input_view_iou: Option<f32>,
    /// Whether the layout's pose was kept (false: it would have made the input view worse, so
    /// the mesh's own pose stayed).
    #[serde(default)]
    pub layout_pose_kept: Option<bool>,
    /// The volume of a mesh made from the photo: `revolution` (a silhouette symmetric about
    /// gravity's image), `inflation`, `point_reflection` (measured depth, a centrally symmetric
    /// mask: the front reflected through the object's centre), `cuboid` (no depth: a box
    /// standing on the support fitted to the silhouette) or `slab` (volume from the silhouette
    /// turned off); `None` for generated and uploaded meshes.
    #[serde(default)]
    pub shape: Option<String>,
}

/// What the photo's straight lines said about its camera (core `single_view::vanishing`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct CameraEstimateDoc {
    /// Segments found and vanishing points (homogeneous pixels, with their segment counts).
    pub segments: usize,
    pub vanishing_points: Vec<VanishingPointDoc>,
    /// The estimated focal length (pixels) and its confidence 0..1, used when >= 0.5 and no
    /// intrinsics or EXIF focal length were given.
    pub focal_px: Option<f32>,
    pub focal_confidence: f32,
    /// Up (against gravity) in the OpenCV camera frame, its confidence, and where the depth
    /// prior's gravity came from: `vanishing_points` (confidence >= 0.1) or `assumed_pitch_<deg>`.
    pub up_in_camera: Option<[f32; 3]>,
    pub gravity_confidence: f32,
    pub gravity_source: String,
    pub pitch_down_deg: Option<f32>,
    pub roll_deg: Option<f32>,
    /// The horizon `a x + b y + c = 0` in pixels.
    pub horizon: Option<[f32; 3]>,
}

/// One vanishing point of [`CameraEstimateDoc`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct VanishingPointDoc {
    pub homogeneous: [f32; 3],
    pub segments: usize,
    /// `vertical`, `horizontal` or `other`.
    pub role: String,
}

/// The scene document of a finished job (`document` of `GET /api/scenes/{id}`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct SceneDocument {
    pub width: u32,
    pub height: u32,
    #[schemars(schema_with = "crate::schema::camera")]
    pub camera: PinholeCamera,
    /// `user` when the intrinsics were uploaded, `exif_35mm_<f>` from the EXIF 35 mm focal
    /// length, `vanishing_points` when the photo's lines gave a confident focal length, else
    /// `assumed_fov_60`.
    pub camera_source: String,
    /// Focal length, gravity and horizon estimated from the photo's straight lines, when the
    /// photo came without depth (issue 15; `None` with depth, or with `--camera assumed`).
    #[serde(default)]
    pub camera_estimate: Option<CameraEstimateDoc>,
    /// Where the metric scale came from: `depth` (uploaded, embedded or a depth model),
    /// `known_length` (the user's `known_length`) or `camera_height_prior` (the depth prior's
    /// assumed 1 m camera height).
    #[serde(default)]
    pub scale_source: String,
    /// `user` when a depth map was uploaded, `photo:gdepth` when it was embedded in the JPEG,
    /// `core:depth_prior` for the geometric prior, else the depth model's implementation.
    pub depth_source: String,
    /// Fraction of pixels in the foreground mask.
    pub foreground_fraction: f32,
    pub point_count: usize,
    pub foreground_point_count: usize,
    pub stages: Vec<StageReport>,
    /// Instances found (paper Sec. 3.1), one per foreground asset.
    #[serde(default)]
    pub instances: Vec<InstanceDoc>,
    /// Scale applied to the background planes (Sec. 3.2 calibration), when planes were found.
    #[serde(default)]
    pub background_scale: Option<f32>,
    /// Relations, contact metrics and the correction (stage `physics`), when it ran.
    #[serde(default)]
    pub physics: Option<PhysicsDoc>,
    /// Asset file names (fetch them at `/api/scenes/{id}/assets/{name}`).
    pub assets: Vec<String>,
    #[schemars(schema_with = "crate::schema::scene")]
    pub scene: Scene,
}

/// Contact state of one object (metres, all >= 0).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
pub struct ContactDoc {
    /// How deep its collider reaches below its support surface.
    pub support_penetration_m: f32,
    /// Gap between its mesh and its support surface (0 when it rests on nothing).
    pub floating_gap_m: f32,
    /// Deepest overlap with another object's collider.
    pub max_pair_penetration_m: f32,
}

/// One object of the relation graph.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct PhysicsObjectDoc {
    /// Scene asset id.
    pub id: String,
    pub name: String,
    /// `generated` (lifted from one view: its hidden sides may be cut) or `model` (a real
    /// shape: only its pose moves).
    pub provenance: String,
    /// Asset id of what it rests on (a plane or an object), when something was found.
    pub rests_on: Option<String>,
    pub before: ContactDoc,
    pub after: ContactDoc,
    /// Distance its centre moved (metres) and the factor its scale changed by.
    pub moved_m: f32,
    pub scale_factor: f32,
    /// Whether its mesh was cut at its support or a neighbour.
    pub cut: bool,
    /// The input-view gate kept it as the layout left it: correcting it changed what the photo
    /// shows (the pipeline's physics stage only).
    #[serde(default)]
    pub kept_for_view: bool,
    /// Mass from its collider's volume and the density for its label (kg).
    pub mass_kg: f32,
}

/// Two objects whose colliders overlapped (metres).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct PairDoc {
    pub a: String,
    pub b: String,
    pub before_m: f32,
    pub after_m: f32,
}

/// The scene's physics: gravity, the relation graph and what the correction did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct PhysicsDoc {
    /// Unit gravity in the scene's OpenCV camera frame.
    pub gravity_down: [f32; 3],
    /// `plane:<asset id>` (the largest floor or table) or `camera` (a level camera assumed).
    pub gravity_source: String,
    /// Whether the correction moved anything (false: measured only, e.g. `--paper`).
    pub settled: bool,
    pub objects: Vec<PhysicsObjectDoc>,
    /// Pairs that touch (asset ids).
    pub touching: Vec<[String; 2]>,
    pub pairs: Vec<PairDoc>,
}
