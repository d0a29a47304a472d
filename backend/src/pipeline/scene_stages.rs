//! The photo -> scene stages of paper Sec. 3.1-3.2, built on the core algorithms:
//! instances ([`zeroscene_core::scene::instances`]), occlusion completion (the inpaint role),
//! per-object meshes (image-to-3D role, an uploaded mesh, or the core relief mesh), layout
//! ([`zeroscene_core::layout`]) and background planes ([`zeroscene_core::scene::planes`]).
//!
//! Every function here is pure computation on decoded rasters; [`super::run_with_options`]
//! orders them, reports progress and checks cancellation between them.

use std::sync::atomic::AtomicBool;

use glam::{Vec2, Vec3};
use image::{GrayImage, RgbImage};
use zeroscene_core::geom::camera::PinholeCamera;
use zeroscene_core::geom::depth::DepthImage;
use zeroscene_core::geom::image2d::{fill_invalid_depth_within, GrayF32Image, Mask};
use zeroscene_core::geom::mesh::{Mesh, Rgba8Image};
use zeroscene_core::geom::pointcloud::{statistical_outlier_filter, PointSet};
use zeroscene_core::geom::pose::Similarity;
use zeroscene_core::geom::sampling::sample_surface;
use zeroscene_core::layout::{
    optimize_layout, LayoutConfig, LayoutControl, LayoutProblem, LayoutProgress, Occlusion, RotationInit, ScaleInit,
};
use zeroscene_core::scene::depth_prior::contact_pixels;
use zeroscene_core::scene::instances::{extract_instances, union_mask, Instance, InstanceConfig};
use zeroscene_core::scene::planes::{
    apply_background_scale, background_layout_config, calibrate_background_scale, fit_background_planes,
    place_background_planes, BackgroundResult, ContactObservation, PlaneFitConfig, PlanePlacement,
};
use zeroscene_core::scene::relief::{relief_mesh, ReliefConfig};
use zeroscene_core::scene::{Asset, AssetKind};

use crate::input::DepthMap;
use crate::models::Models;

/// Band (pixels) around an instance in which nearer instances' pixels count as occluders of
/// it, i.e. the region amodal completion may add (ours: the paper completes with an inpainting
/// model and does not give a band).
pub const OCCLUSION_BAND_PX: u32 = 8;
/// An occluder pixel must be nearer than the instance's median depth by this much (metres).
pub const OCCLUDER_MIN_GAP_M: f32 = 0.01;
/// Padding of the crop that the inpaint role sees for one instance (pixels).
pub const COMPLETION_CROP_PAD_PX: u32 = 24;
/// Statistical outlier filter of the per-instance point clouds: neighbours and std ratio.
pub const OUTLIER_NEIGHBOURS: usize = 16;
pub const OUTLIER_STD_RATIO: f32 = 2.0;
/// Background points are taken outside the objects' mask dilated by this (pixels).
pub const BACKGROUND_MARGIN_PX: u32 = 6;
/// Fewest model samples kept by the visible-part filter of a relief's layout (else all are used).
pub const MIN_SEEN_MODEL_POINTS: usize = 64;
/// Surface samples of each object mesh given to the layout optimiser.
pub const LAYOUT_MODEL_SAMPLES: usize = 4096;

/// Errors of the scene stages (each carries the stage's own message).
#[derive(Debug, thiserror::Error)]
pub enum StageError {
    #[error("instances: {0}")]
    Instances(#[from] zeroscene_core::scene::instances::InstanceError),
    #[error("relief mesh for {object}: {reason}")]
    Relief { object: String, reason: String },
    #[error("image-to-3D mesh for {object}: {reason}")]
    Asset { object: String, reason: String },
    #[error("layout of {object}: {reason}")]
    Layout { object: String, reason: String },
    #[error("background: {0}")]
    Background(String),
    #[error(transparent)]
    Model(#[from] crate::models::ModelError),
    #[error("depth prior: {0}")]
    DepthPrior(#[from] zeroscene_core::scene::depth_prior::DepthPriorError),
}

/// Options of the scene stages (the server and the CLI expose the schedule override).
#[derive(Debug, Clone)]
pub struct SceneOptions {
    pub instances: InstanceConfig,
    pub relief: ReliefConfig,
    /// Layout config (paper Sec. 3.1/4.1 by default: 20 epochs x 2,000 iterations).
    pub layout: LayoutConfig,
    pub planes: PlaneFitConfig,
    /// Layout of the background planes with the loss of Eq. 1 (paper Sec. 3.2): one epoch of the
    /// paper's 2,000 iterations from the fitted pose ([`background_layout_config`]).
    pub background_layout: LayoutConfig,
    /// Geometric depth prior used when there is no depth and no depth model.
    pub depth_prior: zeroscene_core::scene::depth_prior::DepthPriorConfig,
    /// Focal length and gravity from the photo's lines when it has no depth (issue 15);
    /// `None`: the assumed field of view and pitch (`--camera assumed`).
    pub camera_estimate: Option<zeroscene_core::single_view::vanishing::CameraEstimateConfig>,
    /// User meshes per instance id (GLB/OBJ/PLY bytes + file name), used instead of the
    /// image-to-3D role.
    pub uploaded_meshes: Vec<(u32, Vec<u8>, String)>,
    /// The physics-aware correction after the background (objects rest on their supports,
    /// nothing interpenetrates; beyond the paper, whose layout only fits points). `None`: the
    /// stage only measures (the paper configuration, `--paper`).
    pub physics: Option<zeroscene_core::physics::SettleConfig>,
}

impl Default for SceneOptions {
    fn default() -> Self {
        Self {
            instances: InstanceConfig::default(),
            relief: ReliefConfig::default(),
            layout: LayoutConfig::user(),
            planes: PlaneFitConfig::default(),
            background_layout: background_layout_config(),
            depth_prior: Default::default(),
            camera_estimate: Some(Default::default()),
            uploaded_meshes: Vec::new(),
            physics: Some(zeroscene_core::physics::SettleConfig::default()),
        }
    }
}

pub fn to_rgba(photo: &RgbImage) -> Rgba8Image {
    let (w, h) = photo.dimensions();
    Rgba8Image { width: w, height: h, pixels: photo.pixels().map(|p| [p.0[0], p.0[1], p.0[2], 255]).collect() }
}

pub fn from_rgba(img: &Rgba8Image) -> RgbImage {
    RgbImage::from_fn(img.width, img.height, |x, y| {
        let p = img.get(x, y);
        image::Rgb([p[0], p[1], p[2]])
    })
}

pub fn mask_to_gray(mask: &Mask) -> GrayImage {
    GrayImage::from_fn(mask.width, mask.height, |x, y| image::Luma([if mask.get(x, y) { 255 } else { 0 }]))
}

pub fn depth_to_gray_f32(depth: &DepthMap) -> GrayF32Image {
    GrayF32Image { width: depth.width, height: depth.height, data: depth.depth_m.clone() }
}

fn valid(z: f32) -> bool {
    z.is_finite() && z > 0.0
}

fn median(mut v: Vec<f32>) -> Option<f32> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f32::total_cmp);
    Some(v[v.len() / 2])
}

/// Reference image area of [`InstanceConfig`]'s pixel thresholds (core tunes them for 640x480).
pub const INSTANCE_REFERENCE_PIXELS: f32 = 640.0 * 480.0;

/// `config` with its area thresholds scaled by the image area over
/// [`INSTANCE_REFERENCE_PIXELS`] (at least 16 pixels), so that small and large photos keep the
/// same minimum object size relative to the frame.
pub fn scaled_instance_config(config: &InstanceConfig, width: u32, height: u32) -> InstanceConfig {
    let f = (width as f32 * height as f32) / INSTANCE_REFERENCE_PIXELS;
    let scale = |v: usize| ((v as f32 * f).round() as usize).max(16);
    InstanceConfig {
        min_area_px: scale(config.min_area_px),
        min_fragment_px: scale(config.min_fragment_px),
        ..config.clone()
    }
}

/// Instances: the segment role's own (`model`: an instance-segmentation model's masks, as the
/// paper's Grounded-SAM gives them), else its soft mask split by the photo and depth
/// (saliency = mask / 255; core's `extract_instances`).
///
/// # Errors
/// [`StageError::Instances`] on size mismatches.
pub fn instances(
    model: Option<Vec<crate::models::SegmentedInstance>>,
    mask: &GrayImage,
    photo: &Rgba8Image,
    depth: Option<&GrayF32Image>,
    config: &InstanceConfig,
) -> Result<Vec<Instance>, StageError> {
    let config = &scaled_instance_config(config, mask.width(), mask.height());
    if let Some(found) = model {
        let masks = found
            .into_iter()
            .map(|s| {
                let data = s.mask.pixels().map(|p| p.0[0] > 127).collect();
                (
                    zeroscene_core::geom::image2d::Mask { width: s.mask.width(), height: s.mask.height(), data },
                    s.label,
                    s.score,
                )
            })
            .collect();
        return Ok(zeroscene_core::scene::instances::instances_from_masks(
            masks,
            mask.width(),
            mask.height(),
            config.min_area_px,
        )?);
    }
    let saliency = GrayF32Image {
        width: mask.width(),
        height: mask.height(),
        data: mask.pixels().map(|p| f32::from(p.0[0]) / 255.0).collect(),
    };
    Ok(extract_instances(&saliency, photo, depth, config)?.instances)
}

/// One instance after occlusion completion.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct CompletedInstance {
    /// Visible mask plus the completed (occluded) pixels.
    pub amodal_mask: Mask,
    /// Pixels that were completed.
    pub completed_px: usize,
    /// The photo with the completed pixels filled by the inpaint role.
    pub photo: Rgba8Image,
    /// Depth inside `amodal_mask` (holes filled from the instance's own depth), 0 outside.
    pub depth: GrayF32Image,
    /// Why the inpaint role could not complete it (then only the visible part is used).
    pub error: Option<String>,
}

/// Occlusion completion (paper Sec. 3.1): the pixels within [`OCCLUSION_BAND_PX`] of the
/// instance that belong to another instance nearer to the camera are the occluded part; the
/// inpaint role fills them on a padded crop (the rest of the photo is untouched) and the
/// instance's own depth is extended over them.
///
/// When the inpaint role fails, the instance keeps its visible part and `error` says why.
///
/// # Errors
/// None at present (kept fallible for the roles' sake).
pub fn complete_instance(
    index: usize,
    all: &[Instance],
    photo: &Rgba8Image,
    depth: &GrayF32Image,
    models: &Models,
) -> Result<CompletedInstance, StageError> {
    let inst = &all[index];
    let (w, h) = (photo.width, photo.height);
    let own: Vec<f32> =
        inst.mask.data.iter().zip(&depth.data).filter(|(m, d)| **m && valid(**d)).map(|(_, d)| *d).collect();
    let own_median = median(own);
    let band = inst.mask.dilate(OCCLUSION_BAND_PX);
    let mut hole = Mask::new(w, h);
    for (j, other) in all.iter().enumerate() {
        if j == index {
            continue;
        }
        for i in 0..hole.data.len() {
            if band.data[i] && other.mask.data[i] && !inst.mask.data[i] {
                let z = depth.data[i];
                let nearer = match own_median {
                    Some(m) => !valid(z) || z < m - OCCLUDER_MIN_GAP_M,
                    None => true,
                };
                if nearer {
                    hole.data[i] = true;
                }
            }
        }
    }
    let completed_px = hole.area();
    let amodal_mask = inst.mask.union(&hole);
    let mut out_photo = photo.clone();
    if completed_px > 0 {
        let bbox = amodal_mask.bounding_box().unwrap_or(inst.bbox).padded(COMPLETION_CROP_PAD_PX, w, h);
        let crop = RgbImage::from_fn(bbox.width(), bbox.height(), |x, y| {
            let p = photo.get(bbox.x0 + x, bbox.y0 + y);
            image::Rgb([p[0], p[1], p[2]])
        });
        let crop_hole = GrayImage::from_fn(bbox.width(), bbox.height(), |x, y| {
            image::Luma([if hole.get(bbox.x0 + x, bbox.y0 + y) { 255 } else { 0 }])
        });
        let filled =
            match models.inpaint.inpaint(&crop, &crop_hole, &format!("complete the occluded part of {}", inst.label)) {
                Ok(f) => f,
                // Nothing to copy from (e.g. the crop is all hole): no completion for this instance.
                Err(e) => {
                    let mut own = fill_invalid_depth_within(depth, &inst.mask);
                    place_depthless_instance(&mut own, &inst.mask, depth);
                    return Ok(CompletedInstance {
                        amodal_mask: inst.mask.clone(),
                        completed_px: 0,
                        photo: photo.clone(),
                        depth: own,
                        error: Some(e.to_string()),
                    });
                }
            };
        for y in 0..bbox.height() {
            for x in 0..bbox.width() {
                if hole.get(bbox.x0 + x, bbox.y0 + y) {
                    let p = filled.get_pixel(x, y).0;
                    out_photo.set(bbox.x0 + x, bbox.y0 + y, [p[0], p[1], p[2], 255]);
                }
            }
        }
    }
    // The occluded pixels' depth is the occluder's: drop it and fill from the instance's own.
    let mut own_depth = depth.clone();
    for (d, &m) in own_depth.data.iter_mut().zip(&hole.data) {
        if m {
            *d = 0.0;
        }
    }
    let mut depth = fill_invalid_depth_within(&own_depth, &amodal_mask);
    place_depthless_instance(&mut depth, &amodal_mask, &own_depth);
    Ok(CompletedInstance { amodal_mask, completed_px, photo: out_photo, depth, error: None })
}

/// Width (pixels) of the ring around a mask whose depth places an instance that has none.
pub const DEPTHLESS_RING_PX: u32 = 6;

/// An instance with no valid depth inside its mask (a sensor hole on a shiny or dark object)
/// would get no mesh and leave its pixels to the background: it is placed as a surface at the
/// median depth of the ring of [`DEPTHLESS_RING_PX`] around it (1 % nearer, so it stays in front
/// of what it stands on), which reproduces its mask from the input camera.
pub fn place_depthless_instance(depth: &mut GrayF32Image, mask: &Mask, scene_depth: &GrayF32Image) {
    if mask.data.iter().zip(&depth.data).any(|(m, d)| *m && valid(*d)) {
        return;
    }
    let ring = mask.dilate(DEPTHLESS_RING_PX);
    let around: Vec<f32> = ring
        .data
        .iter()
        .zip(&mask.data)
        .zip(&scene_depth.data)
        .filter(|((r, m), d)| **r && !**m && valid(**d))
        .map(|(_, d)| *d)
        .collect();
    let Some(z) = median(around) else { return };
    for (d, &m) in depth.data.iter_mut().zip(&mask.data) {
        if m {
            *d = 0.99 * z;
        }
    }
}

/// Back-projects the valid depth under `mask` and drops statistical outliers.
pub fn instance_points(mask: &Mask, depth: &GrayF32Image, camera: &PinholeCamera) -> Vec<Vec3> {
    let mut pts = Vec::new();
    for y in 0..mask.height {
        for x in 0..mask.width {
            let z = depth.get(x, y);
            if mask.get(x, y) && valid(z) {
                pts.push(camera.unproject(Vec2::new(x as f32, y as f32), z));
            }
        }
    }
    if pts.len() <= OUTLIER_NEIGHBOURS + 1 {
        return pts;
    }
    match statistical_outlier_filter(&pts, OUTLIER_NEIGHBOURS, OUTLIER_STD_RATIO) {
        Ok(keep) => keep.into_iter().map(|i| pts[i]).collect(),
        Err(_) => pts,
    }
}

/// Where an object's mesh came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum MeshSource {
    /// Core relief mesh: already in the camera frame (`camera_from_object` known).
    Relief,
    /// Image-to-3D role or an uploaded mesh: normalised, pose unknown.
    Generated,
}

/// One object's mesh before layout.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct ObjectMesh {
    pub mesh: Mesh,
    pub source: MeshSource,
    pub implementation: String,
    /// Initial pose (the relief's; identity for generated meshes).
    pub camera_from_object: Similarity,
    /// The relief's volume ([`zeroscene_core::scene::shapes::ShapeKind::as_str`], or `slab`);
    /// `None` for other meshes.
    #[serde(default)]
    pub shape: Option<String>,
}

/// Mesh of one completed instance: an uploaded mesh, else the image-to-3D role when it is
/// configured, else the core relief mesh.
///
/// # Errors
/// [`StageError`] when the chosen source fails.
pub fn object_mesh(
    inst: &Instance,
    done: &CompletedInstance,
    camera: &PinholeCamera,
    models: &Models,
    options: &SceneOptions,
) -> Result<ObjectMesh, StageError> {
    let object = format!("object-{}", inst.id);
    let load = |bytes: &[u8], name: &str, implementation: String| -> Result<ObjectMesh, StageError> {
        let asset = zeroscene_core::formats::load_asset(bytes, name, &zeroscene_core::formats::no_external_files)
            .map_err(|e| StageError::Asset { object: object.clone(), reason: e.to_string() })?;
        let mesh = asset.merged_mesh().ok_or_else(|| StageError::Asset {
            object: object.clone(),
            reason: "the asset has no triangle mesh".to_owned(),
        })?;
        Ok(ObjectMesh {
            mesh,
            source: MeshSource::Generated,
            implementation,
            camera_from_object: Similarity::default(),
            shape: None,
        })
    };
    if let Some((_, bytes, name)) = options.uploaded_meshes.iter().find(|(id, _, _)| *id == inst.id) {
        return load(bytes, name, "user:upload".to_owned());
    }
    let imp = models.image_to_3d.implementation();
    if imp != "embedded:unavailable" {
        let crop = inst.crop(&done.photo, 8);
        let crop = image::RgbaImage::from_fn(crop.width, crop.height, |x, y| image::Rgba(crop.get(x, y)));
        let glb = models.image_to_3d.generate(&crop, u64::from(inst.id))?;
        return load(&glb, "object.glb", imp);
    }
    let r = relief_mesh(&done.photo, &done.depth, &done.amodal_mask, camera, &options.relief)
        .map_err(|e| StageError::Relief { object, reason: e.to_string() })?;
    Ok(ObjectMesh {
        mesh: r.mesh,
        source: MeshSource::Relief,
        implementation: "core:relief".to_owned(),
        camera_from_object: r.camera_from_object,
        shape: Some(r.shape.map_or("slab", |(kind, _)| kind.as_str()).to_owned()),
    })
}

/// Layout of one object against its target points (paper Sec. 3.1 loss and schedule). A
/// relief mesh starts from its own camera-frame pose (one epoch from that rotation and scale:
/// the restarts of the paper exist to find an unknown rotation); a generated mesh gets the
/// full multi-start initialisation.
///
/// # Errors
/// [`StageError::Layout`] when the optimiser refuses the problem.
#[allow(clippy::too_many_arguments)]
pub fn layout_object(
    object: &str,
    mesh: &ObjectMesh,
    target: &[Vec3],
    camera: &PinholeCamera,
    scene_depth: &DepthImage,
    masks: LayoutMasks<'_>,
    config: &LayoutConfig,
    progress: &mut (dyn FnMut(LayoutProgress) + Send),
    cancel: &AtomicBool,
) -> Result<(Similarity, f32, bool), StageError> {
    let err = |reason: String| StageError::Layout { object: object.to_owned(), reason };
    let setup = layout_setup(object, mesh, target, camera, config)?;
    let cfg = &setup.config;
    let occlusion = layout_occlusion(cfg, mesh, camera, scene_depth, masks);
    let problem = LayoutProblem { model: &setup.model, target, camera: *camera, occlusion };
    let control = LayoutControl { progress: Some(progress), cancel: Some(cancel) };
    let r = optimize_layout(&problem, cfg, control).map_err(|e| err(e.to_string()))?;
    Ok((layout_pose(mesh, &r.camera_from_object), r.loss, r.cancelled))
}

/// An instance's masks for the layout: the amodal (completed) one and the visible one.
#[derive(Debug, Clone, Copy)]
pub struct LayoutMasks<'a> {
    pub amodal: &'a [bool],
    pub visible: &'a [bool],
    /// Pixels of no instance (where the support under an object is looked for); `None`: every
    /// pixel outside `visible`.
    pub background: Option<&'a [bool]>,
}

/// What the layout of `mesh` learns of the scene ([`Occlusion`]): the visibility-aware schedule
/// gets the amodal mask (its hidden part is not observed, so not counted); the users'
/// refinement of a generated or uploaded mesh (issue 19) gets the visible mask, whose depth
/// pixels are its target and whose outline is its silhouette, and the plane it stands on
/// (`support_plane`, for the refinement's contact term). A relief mesh is built on its mask in
/// place and refines without them, as before.
pub fn layout_occlusion<'a>(
    config: &LayoutConfig,
    mesh: &ObjectMesh,
    camera: &PinholeCamera,
    scene_depth: &'a DepthImage,
    masks: LayoutMasks<'a>,
) -> Option<Occlusion<'a>> {
    if config.visibility.enabled {
        Some(Occlusion { depth: scene_depth, instance_mask: masks.amodal, support: None })
    } else if config.refine.enabled && mesh.source == MeshSource::Generated {
        let support = (config.refine.support_weight > 0.0).then(|| {
            let outside: Vec<bool>;
            let background = match masks.background {
                Some(b) => b,
                None => {
                    outside = masks.visible.iter().map(|&m| !m).collect();
                    &outside
                }
            };
            zeroscene_core::layout::support_plane(scene_depth, camera, masks.visible, background)
        });
        Some(Occlusion { depth: scene_depth, instance_mask: masks.visible, support: support.flatten() })
    } else {
        None
    }
}

/// What the optimiser gets for one object: its model samples and its config (see
/// [`layout_setup`]). The GPU batch of the pipeline (`pipeline::gpu_stages`) runs the same.
#[derive(Debug, Clone)]
pub struct LayoutSetup {
    pub model: PointSet,
    pub config: LayoutConfig,
}

/// The model samples and the config of one object's layout ([`layout_object`] without the run).
///
/// # Errors
/// [`StageError::Layout`] when the mesh cannot be sampled.
pub fn layout_setup(
    object: &str,
    mesh: &ObjectMesh,
    target: &[Vec3],
    camera: &PinholeCamera,
    config: &LayoutConfig,
) -> Result<LayoutSetup, StageError> {
    let err = |reason: String| StageError::Layout { object: object.to_owned(), reason };
    let mut cfg = config.clone();
    let relief = mesh.source == MeshSource::Relief;
    // A relief mesh's target is the depth of its own front: the model is the part of the mesh
    // that faces the camera (a closed mesh's back and walls have no depth to match, and pulled
    // it into the front: the shrinking bias).
    let facing = if relief {
        zeroscene_core::geom::sampling::camera_facing_part(&mesh.mesh, &mesh.camera_from_object)
    } else {
        None
    };
    let samples = sample_surface(facing.as_ref().unwrap_or(&mesh.mesh), LAYOUT_MODEL_SAMPLES, config.seed)
        .map_err(|e| err(e.to_string()))?;
    // A relief mesh is already in place: its samples go in camera coordinates and the one epoch
    // starts from the identity (T = the asset's own frame, not the target centroid, which lies
    // on the visible front and would pull the closed mesh half its thickness towards the camera).
    let model = if relief {
        cfg.epochs = 1;
        cfg.rotation_init = RotationInit::Identity;
        cfg.scale_init = ScaleInit::Fixed(1.0);
        cfg.translation_init = zeroscene_core::layout::TranslationInit::AssetFrame;
        let posed: Vec<Vec3> = samples.points.iter().map(|&p| mesh.camera_from_object.transform_point(p)).collect();
        // Only what the photo shows of it: completed (occluded) parts have no depth points.
        let seen = zeroscene_core::geom::sampling::projected_mask(target, camera, 1);
        PointSet::new(zeroscene_core::geom::sampling::points_seen_in_mask(&posed, camera, &seen, MIN_SEEN_MODEL_POINTS))
    } else {
        PointSet::new(samples.points)
    };
    Ok(LayoutSetup { model, config: cfg })
}

/// The object's pose from the optimiser's result (a relief's samples were in camera
/// coordinates, so its result composes with the mesh's own pose).
pub fn layout_pose(mesh: &ObjectMesh, optimised: &Similarity) -> Similarity {
    if mesh.source == MeshSource::Relief {
        optimised.compose(&mesh.camera_from_object)
    } else {
        *optimised
    }
}

/// Input-view fidelity gate of a layout (photo-fidelity invariant): the silhouette of the
/// object alone from the input camera against its (amodal) mask, before and after. A relief
/// mesh's own pose reproduces its mask by construction, so the layout's pose is kept only when
/// its silhouette IoU is at least as good ([`FIDELITY_IOU_SLACK`]): the better of the two stays
/// (a relief the user moved away and re-placed with the layout goes back when the layout brings
/// it nearer its mask). A generated mesh has no pose of its own, so its layout pose is always
/// kept and its IoU reported.
///
/// `mode` [`GateMode::UserRerun`] (a user re-running the layout of an object, whose current pose
/// may be one they set by hand): the layout's pose is kept unless it would take a silhouette
/// that meets [`MIN_INPUT_VIEW_IOU`] below it.
pub fn gate_layout(
    mesh: &ObjectMesh,
    laid_out: Similarity,
    camera: &PinholeCamera,
    mask: &Mask,
    mode: GateMode,
) -> (Similarity, f32, bool) {
    let after = zeroscene_core::eval::fidelity::silhouette_iou(&mesh.mesh, laid_out, camera, mask);
    if mesh.source != MeshSource::Relief {
        return (laid_out, after, true);
    }
    let before = zeroscene_core::eval::fidelity::silhouette_iou(&mesh.mesh, mesh.camera_from_object, camera, mask);
    let keep = match mode {
        GateMode::Pipeline => after + FIDELITY_IOU_SLACK >= before,
        GateMode::UserRerun => {
            after + FIDELITY_IOU_SLACK >= before || before < MIN_INPUT_VIEW_IOU || after >= MIN_INPUT_VIEW_IOU
        }
    };
    if keep {
        (laid_out, after, true)
    } else {
        (mesh.camera_from_object, before, false)
    }
}

/// Which rule [`gate_layout`] applies.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GateMode {
    /// The scene job: the relief's own pose is the construction pose; keep the better.
    Pipeline,
    /// A user's re-run of one object's layout from its current pose.
    UserRerun,
}

/// IoU a pose may lose against the mask and still count as "not worse" (rasterisation noise).
pub const FIDELITY_IOU_SLACK: f32 = 0.002;
/// The photo-fidelity floor that the pipeline's scenes are held to (tests, `eval-photo`): an
/// object's silhouette from the input camera covers its mask with at least this IoU.
pub const MIN_INPUT_VIEW_IOU: f32 = 0.9;

/// `plane` moved by `pose` (a similarity of the camera frame).
pub fn posed_plane(
    plane: &zeroscene_core::geom::plane::Plane,
    pose: &Similarity,
) -> zeroscene_core::geom::plane::Plane {
    let n = (pose.rotation * plane.normal).normalize_or(plane.normal);
    let q = pose.transform_point(-plane.offset * plane.normal);
    zeroscene_core::geom::plane::Plane { normal: n, offset: -n.dot(q) }
}

/// Background result: assets plus what the document reports.
#[derive(Debug, Clone)]
pub struct BackgroundOutput {
    pub assets: Vec<Asset>,
    pub scale: f32,
    pub object_free: Rgba8Image,
    pub points_used: usize,
    /// What the layout loss did to each plane (same order as `assets`).
    pub placements: Vec<PlanePlacement>,
    /// Where the planes' placement ran: `core:cpu`, `gpu:<adapter>`, or the CPU with the reason
    /// the GPU could not run it.
    pub placement_device: String,
}

/// Where the background planes' placement runs besides the CPU reference: a GPU
/// ([`super::gpu_stages`] implements it for `zeroscene_gpu::context::GpuContext`).
pub trait PlanePlacementDevice {
    /// Places every plane of `result` with the layout loss against `points`: `Ok(Ok((placements,
    /// device)))` when it ran, `Ok(Err(reason))` when the CPU must run it instead.
    ///
    /// # Errors
    /// [`StageError::Background`] when it fails for good or is cancelled.
    fn place(
        &self,
        result: &mut BackgroundResult,
        points: &[Vec3],
        camera: &PinholeCamera,
        layout: &LayoutConfig,
        cancel: Option<&std::sync::atomic::AtomicBool>,
    ) -> Result<Result<(Vec<PlanePlacement>, String), String>, StageError>;
}

/// Background (paper Sec. 3.2): remove every instance with the inpaint role, back-project the
/// depth outside the removed region, fit and mesh planes textured from the object-free photo,
/// calibrate their scale against the foreground (contact pixels of each instance), place each
/// plane with the layout loss against the scene's own points, and emit one asset per plane
/// (floor, table, walls).
///
/// # Errors
/// [`StageError`] when inpainting fails or no plane is found.
#[allow(clippy::too_many_arguments)]
pub fn background(
    photo: &Rgba8Image,
    depth: &GrayF32Image,
    instances: &[Instance],
    camera: &PinholeCamera,
    models: &Models,
    config: &PlaneFitConfig,
    layout: &LayoutConfig,
    foreground: &[Asset],
    cancel: Option<&std::sync::atomic::AtomicBool>,
    gpu: Option<&dyn PlanePlacementDevice>,
) -> Result<BackgroundOutput, StageError> {
    let (w, h) = (photo.width, photo.height);
    let objects = union_mask(instances, w, h).dilate(BACKGROUND_MARGIN_PX);
    let object_free = if objects.area() > 0 {
        let filled = models
            .inpaint
            .inpaint(&from_rgba(photo), &mask_to_gray(&objects), "remove all objects, empty scene")
            .map_err(|e| StageError::Background(format!("removing the objects: {e}")))?;
        to_rgba(&filled)
    } else {
        photo.clone()
    };
    let mut points = Vec::new();
    for y in 0..h {
        for x in 0..w {
            let z = depth.get(x, y);
            if !objects.get(x, y) && valid(z) {
                points.push(camera.unproject(Vec2::new(x as f32, y as f32), z));
            }
        }
    }
    let mut result = fit_background_planes(&points, None, camera, Some(&object_free), config)
        .map_err(|e| StageError::Background(e.to_string()))?;
    let fitted: Vec<zeroscene_core::geom::plane::Plane> = result.planes.iter().map(|p| p.plane).collect();
    let contacts: Vec<ContactObservation> = instances
        .iter()
        .filter_map(|inst| {
            let px = contact_pixels(&inst.mask, 0.1);
            let d: Vec<f32> = px.iter().map(|p| depth.get(p.x as u32, p.y as u32)).filter(|z| valid(*z)).collect();
            median(d).map(|depth_m| ContactObservation { pixels: px, depth_m })
        })
        .collect();
    let scale = match calibrate_background_scale(&result, camera, &contacts) {
        Ok(c) if c.scale.is_finite() && c.scale > 0.0 => c.scale,
        _ => 1.0,
    };
    apply_background_scale(&mut result, scale).map_err(|e| StageError::Background(e.to_string()))?;
    // One GPU batch for every plane when there is a GPU (`pipeline::gpu_stages`), else the CPU.
    let on_gpu = match gpu {
        Some(g) => g.place(&mut result, &points, camera, layout, cancel)?,
        None => Err("core:cpu".to_owned()),
    };
    let (placements, placement_device) = match on_gpu {
        Ok(done) => done,
        Err(device) => (
            place_background_planes(&mut result, &points, camera, layout, None, cancel)
                .map_err(|e| StageError::Background(e.to_string()))?,
            device,
        ),
    };
    // Every pixel gets a background surface: the planes where they are (and continued behind and
    // under the objects), a backdrop at the scene's depth elsewhere, all cut along the input
    // camera's rays so the input view shows the object-free photo ([`cover_background`]).
    let placed: Vec<zeroscene_core::geom::plane::Plane> =
        result.planes.iter().map(|p| posed_plane(&p.plane, &p.camera_from_object)).collect();
    let names: Vec<&str> = result.planes.iter().map(|p| p.label.name()).collect();
    // Where the objects finally stand, seen from the input camera: the surfaces continued behind
    // them stay behind that.
    let items: Vec<zeroscene_core::geom::unlit::DrawItem<'_>> = foreground
        .iter()
        .enumerate()
        .map(|(i, a)| zeroscene_core::geom::unlit::DrawItem {
            mesh: &a.mesh,
            camera_from_object: a.camera_from_object,
            id: i as u32 + 1,
        })
        .collect();
    let rendered = zeroscene_core::geom::unlit::render_unlit(camera, &Similarity::default(), &items, [0; 4]);
    let object_depth = GrayF32Image { width: w, height: h, data: rendered.depth };
    let cover = zeroscene_core::scene::backdrop::cover_background(
        &fitted,
        &placed,
        scale,
        depth,
        &objects,
        &object_depth,
        camera,
        &object_free,
        &names,
        &zeroscene_core::scene::backdrop::CoverConfig::default(),
    );
    let mut assets = Vec::new();
    let mut kept_placements = Vec::new();
    for c in cover.meshes {
        let (id, name) = match c.plane {
            Some(i) => (format!("plane-{i}"), format!("background_{}_{i}", result.planes[i].label.name())),
            None => (format!("plane-{}", result.planes.len()), format!("background_backdrop_{}", result.planes.len())),
        };
        if let Some(i) = c.plane {
            kept_placements.push(placements[i]);
        }
        assets.push(Asset {
            id,
            name,
            kind: AssetKind::Background,
            label: None,
            mesh: c.mesh,
            camera_from_object: Similarity::default(),
        });
    }
    Ok(BackgroundOutput {
        assets,
        scale,
        object_free,
        points_used: result.points_used,
        placements: kept_placements,
        placement_device,
    })
}
