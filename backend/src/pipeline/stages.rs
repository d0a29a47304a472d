//! The scene pipeline as data: [`STAGES`] lists every stage with its name, the model role it
//! uses, what it reads from and writes into the [`PipelineState`], and the function that runs it.
//! [`super::run_stages`] is the one runner: it owns cancellation, timing, the progress events,
//! the stage reports and the checkpoint after each stage.

use std::time::Instant;

use image::GrayImage;
use zeroscene_core::geom::camera::PinholeCamera;
use zeroscene_core::scene::{Asset, AssetKind, Scene};

use super::state::{PipelineState, PngGray, PngRgb};
use super::types::{
    stage_span, CancelToken, PipelineError, PipelineInput, PipelineOptions, ProgressSink, ASSUMED_FOV_Y_DEG,
    MAX_POINT_CLOUD_POINTS,
};
use super::{gpu_stages, pointcloud, scene_stages};
use crate::input::{self, DepthMap, InputLimits};
use crate::models::Models;
use zeroscene_api::pipeline::{InstanceDoc, Progress, Stage, StageStatus};

/// What every stage may use besides the state.
pub struct StageCtx<'a> {
    pub input: &'a PipelineInput,
    pub options: &'a PipelineOptions,
    pub models: &'a Models,
    pub limits: &'a InputLimits,
    pub sink: &'a dyn ProgressSink,
    pub cancel: &'a CancelToken,
    pub stage: Stage,
}

impl StageCtx<'_> {
    /// A progress event at `local` (0..1) of the current stage.
    pub fn report(&self, local: f32, message: String, implementation: Option<String>) {
        let (a, b) = stage_span(self.stage);
        self.sink.report(Progress {
            stage: self.stage,
            fraction: a + (b - a) * local.clamp(0.0, 1.0),
            message,
            implementation,
        });
    }

    fn check(&self) -> Result<(), PipelineError> {
        if self.cancel.is_cancelled() {
            Err(PipelineError::Cancelled)
        } else {
            Ok(())
        }
    }
}

/// How a stage ended (the runner adds the stage and its duration).
#[derive(Debug, Clone, PartialEq)]
pub struct StageOutcome {
    pub status: StageStatus,
    pub implementation: Option<String>,
    pub message: String,
}

impl StageOutcome {
    fn done(implementation: Option<String>, message: String) -> Self {
        Self { status: StageStatus::Done, implementation, message }
    }
}

/// One stage of the pipeline, as data.
pub struct StageSpec {
    pub stage: Stage,
    /// The model role it calls, if any (`segment`, `depth`, `inpaint`, `image_to_3d`).
    pub role: Option<&'static str>,
    /// [`PipelineState`] fields it reads.
    pub inputs: &'static [&'static str],
    /// [`PipelineState`] fields it writes.
    pub outputs: &'static [&'static str],
    pub run: fn(&StageCtx<'_>, &mut PipelineState) -> Result<StageOutcome, PipelineError>,
}

impl std::fmt::Debug for StageSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("StageSpec")
            .field("stage", &self.stage)
            .field("role", &self.role)
            .field("inputs", &self.inputs)
            .field("outputs", &self.outputs)
            .finish()
    }
}

/// The pipeline, in order (the order of [`Stage::ALL`]).
pub const STAGES: [StageSpec; 10] = [
    StageSpec {
        stage: Stage::Decode,
        role: None,
        inputs: &["input"],
        outputs: &["photo", "user_depth", "embedded_depth", "camera"],
        run: decode,
    },
    StageSpec { stage: Stage::Segment, role: Some("segment"), inputs: &["photo"], outputs: &["mask"], run: segment },
    StageSpec {
        stage: Stage::Depth,
        role: Some("depth"),
        inputs: &["photo", "mask", "camera", "user_depth", "embedded_depth"],
        outputs: &["depth"],
        run: depth,
    },
    StageSpec {
        stage: Stage::PointCloud,
        role: None,
        inputs: &["photo", "depth", "mask", "camera"],
        outputs: &["cloud"],
        run: point_cloud,
    },
    StageSpec {
        stage: Stage::Instances,
        role: Some("inpaint"),
        inputs: &["photo", "depth", "mask", "cloud"],
        outputs: &["instances", "completed", "instance_docs", "cloud"],
        run: instances,
    },
    StageSpec {
        stage: Stage::Meshes,
        role: Some("image_to_3d"),
        inputs: &["instances", "completed", "camera"],
        outputs: &["meshes", "instance_docs"],
        run: meshes,
    },
    StageSpec {
        stage: Stage::Layout,
        role: None,
        inputs: &["instances", "completed", "meshes", "depth", "camera"],
        outputs: &["assets", "instance_docs"],
        run: layout,
    },
    StageSpec {
        stage: Stage::Background,
        role: Some("inpaint"),
        inputs: &["photo", "depth", "instances", "camera", "assets"],
        outputs: &["assets", "object_free"],
        run: background,
    },
    StageSpec {
        stage: Stage::Physics,
        role: None,
        inputs: &["assets", "instance_docs"],
        outputs: &["assets", "physics", "scene_physics"],
        run: physics,
    },
    StageSpec {
        stage: Stage::Export,
        role: None,
        inputs: &["assets", "camera", "scene_physics"],
        outputs: &["glb"],
        run: export,
    },
];

/// The spec of `stage`.
pub fn spec(stage: Stage) -> &'static StageSpec {
    &STAGES[stage.index()]
}

fn decode(ctx: &StageCtx<'_>, st: &mut PipelineState) -> Result<StageOutcome, PipelineError> {
    let input = ctx.input;
    ctx.report(0.0, "decoding the photo".to_owned(), None);
    let photo = input::decode_photo(&input.photo, ctx.limits)?;
    let (w, h) = photo.dimensions();
    let user_depth: Option<DepthMap> = match &input.depth {
        Some(bytes) => {
            let scale = input.depth_scale.ok_or(PipelineError::MissingDepthScale)?;
            Some(input::decode_depth(bytes, scale, w, h, ctx.limits)?)
        }
        None => None,
    };
    // Depth embedded in the photo (Google depth-map XMP), used when none was uploaded.
    let embedded_depth = if user_depth.is_none() { super::photo_meta::gdepth(&input.photo, w, h)? } else { None };
    let assumed = || {
        (
            PinholeCamera::from_fov_y(ASSUMED_FOV_Y_DEG.to_radians(), w, h),
            format!("assumed_fov_{}", ASSUMED_FOV_Y_DEG as u32),
        )
    };
    let exif = super::photo_meta::focal_length_35mm(&input.photo)
        .and_then(|f35| zeroscene_core::scene::depth_prior::intrinsics_from_35mm(f35, w, h).ok().map(|c| (f35, c)));
    // Without depth, the photo's straight lines give gravity, and the focal length when
    // nothing better is known (issue 15).
    let has_depth = user_depth.is_some() || embedded_depth.is_some();
    let estimate = match (&ctx.options.scene.camera_estimate, has_depth) {
        (Some(cfg), false) => {
            ctx.report(0.2, "camera from the photo's lines".to_owned(), Some("core:vanishing_points".to_owned()));
            let known = input.intrinsics.map(|k| k.camera(w, h).fy).or(exif.map(|(_, c)| c.fy));
            Some((
                zeroscene_core::single_view::vanishing::estimate_camera(&scene_stages::to_rgba(&photo), known, cfg),
                cfg,
            ))
        }
        _ => None,
    };
    let (camera, camera_source) =
        match (input.intrinsics, exif, estimate.as_ref().and_then(|(e, c)| e.confident_focal(c))) {
            (Some(k), _, _) => (k.camera(w, h), "user".to_owned()),
            (None, Some((f35, c)), _) => (c, format!("exif_35mm_{f35}")),
            (None, None, Some(f)) => {
                (PinholeCamera::new(f, f, 0.5 * w as f32, 0.5 * h as f32, w, h), "vanishing_points".to_owned())
            }
            (None, None, None) => assumed(),
        };
    st.camera_estimate =
        estimate.map(|(e, cfg)| camera_estimate_doc(&e, cfg, ctx.options.scene.depth_prior.pitch_down_deg));
    if let Some(e) = &st.camera_estimate {
        ctx.report(
            0.9,
            format!(
                "camera: {camera_source} (lines: focal {} at confidence {:.2}); gravity: {} (confidence {:.2})",
                e.focal_px.map_or("none".to_owned(), |f| format!("{f:.0} px")),
                e.focal_confidence,
                e.gravity_source,
                e.gravity_confidence
            ),
            Some("core:vanishing_points".to_owned()),
        );
    }
    let message = format!("{w}x{h} photo{}", if user_depth.is_some() { " with depth" } else { "" });
    let implementation = Some(format!("image-rs; camera: {camera_source}"));
    st.photo = Some(PngRgb(photo));
    st.user_depth = user_depth;
    st.embedded_depth = embedded_depth;
    st.camera = Some(camera);
    st.camera_source = camera_source;
    Ok(StageOutcome::done(implementation, message))
}

/// The document's view of a camera estimate; gravity is used above the config's confidence.
fn camera_estimate_doc(
    e: &zeroscene_core::single_view::vanishing::CameraEstimate,
    cfg: &zeroscene_core::single_view::vanishing::CameraEstimateConfig,
    assumed_pitch_deg: f32,
) -> zeroscene_api::pipeline::CameraEstimateDoc {
    use zeroscene_api::pipeline::{CameraEstimateDoc, VanishingPointDoc};
    let vanishing_points = e
        .vanishing_points
        .iter()
        .enumerate()
        .map(|(k, v)| VanishingPointDoc {
            homogeneous: v.homogeneous,
            segments: v.inliers.len(),
            role: if e.vertical == Some(k) {
                "vertical"
            } else if e.horizontal.contains(&k) {
                "horizontal"
            } else {
                "other"
            }
            .to_owned(),
        })
        .collect();
    let gravity_source = if e.confident_up(cfg).is_some() {
        "vanishing_points".to_owned()
    } else {
        format!("assumed_pitch_{}", assumed_pitch_deg.round() as i32)
    };
    CameraEstimateDoc {
        segments: e.segments.len(),
        vanishing_points,
        focal_px: e.focal_px,
        focal_confidence: e.focal_confidence,
        up_in_camera: e.up_in_camera,
        gravity_confidence: e.gravity_confidence,
        gravity_source,
        pitch_down_deg: e.pitch_down_deg,
        roll_deg: e.roll_deg,
        horizon: e.horizon,
    }
}

fn segment(ctx: &StageCtx<'_>, st: &mut PipelineState) -> Result<StageOutcome, PipelineError> {
    let photo = &PipelineState::need(&st.photo, "photo")?.0;
    let seg_impl = ctx.models.segment.implementation();
    ctx.report(0.0, "segmenting the foreground".to_owned(), Some(seg_impl.clone()));
    let mask: GrayImage = cancellable(ctx, || ctx.models.segment.segment(photo))?;
    let fg = mask.pixels().filter(|p| p.0[0] > 127).count();
    st.foreground_fraction = fg as f32 / (mask.width() as f32 * mask.height() as f32);
    let message = format!("{:.1}% of the pixels are foreground", 100.0 * st.foreground_fraction);
    st.mask = Some(PngGray(mask));
    Ok(StageOutcome::done(Some(seg_impl), message))
}

fn depth(ctx: &StageCtx<'_>, st: &mut PipelineState) -> Result<StageOutcome, PipelineError> {
    let photo = &PipelineState::need(&st.photo, "photo")?.0;
    let mask = &PipelineState::need(&st.mask, "mask")?.0;
    let camera = *PipelineState::need(&st.camera, "camera")?;
    let (w, h) = photo.dimensions();
    let (depth, source) = match (st.user_depth.clone(), st.embedded_depth.clone()) {
        (Some(d), _) => (d, "user".to_owned()),
        (None, Some(d)) => (d, "photo:gdepth".to_owned()),
        (None, None) if ctx.models.depth.implementation().starts_with("embedded:") => {
            // No depth model installed: core's geometric prior, which places each instance on
            // the support plane at its contact pixels (instances split without depth first).
            ctx.report(
                0.0,
                "no depth: geometric prior from the instances' contact points".to_owned(),
                Some("core:depth_prior".to_owned()),
            );
            let prelim = scene_stages::instances(
                model_instances(ctx, photo)?,
                mask,
                &scene_stages::to_rgba(photo),
                None,
                &ctx.options.scene.instances,
            )?;
            let masks: Vec<zeroscene_core::geom::image2d::Mask> = prelim.into_iter().map(|i| i.mask).collect();
            // Gravity from the photo's lines when they were confident enough.
            let up = st
                .camera_estimate
                .as_ref()
                .filter(|e| e.gravity_source == "vanishing_points")
                .and_then(|e| e.up_in_camera)
                .map(glam::Vec3::from);
            let prior = zeroscene_core::scene::depth_prior::depth_prior_with_up(
                &camera,
                &masks,
                &ctx.options.scene.depth_prior,
                up,
            )
            .map_err(scene_stages::StageError::from)?;
            // Metric scale: the user's known length, else the assumed camera height.
            let scale = match ctx.input.known_length {
                Some(k) => match zeroscene_core::scene::depth_prior::known_length_scale(
                    &camera,
                    &prior.depth,
                    glam::Vec2::from(k.a),
                    glam::Vec2::from(k.b),
                    k.metres,
                ) {
                    Some(s) => {
                        st.scale_source = "known_length".to_owned();
                        ctx.report(0.9, format!("metric scale from the known length: x{s:.3}"), None);
                        s
                    }
                    None => {
                        st.scale_source = "camera_height_prior".to_owned();
                        ctx.report(
                            0.9,
                            "the known length's pixels have no depth: assumed camera height".to_owned(),
                            None,
                        );
                        1.0
                    }
                },
                None => {
                    st.scale_source = "camera_height_prior".to_owned();
                    1.0
                }
            };
            let stacked = prior.rests_on.iter().filter(|r| r.is_some()).count();
            if stacked > 0 {
                ctx.report(0.95, format!("{stacked} objects stand on another object"), None);
            }
            st.gravity_up = Some(prior.up_in_camera.to_array());
            let support = zeroscene_core::geom::plane::Plane {
                normal: prior.support.normal,
                offset: prior.support.offset * scale,
            };
            st.backstops = vec![
                support,
                zeroscene_core::geom::plane::Plane { normal: glam::Vec3::NEG_Z, offset: prior.far_wall_m * scale },
            ];
            let depth_m = prior.depth.data.iter().map(|z| z * scale).collect();
            (DepthMap { width: w, height: h, depth_m }, "core:depth_prior".to_owned())
        }
        (None, None) => {
            let imp = ctx.models.depth.implementation();
            ctx.report(0.0, "estimating depth".to_owned(), Some(imp.clone()));
            (ctx.models.depth.estimate(photo, &camera)?, imp)
        }
    };
    let valid = depth.depth_m.iter().filter(|d| **d > 0.0 && d.is_finite()).count();
    st.depth = Some(depth);
    st.depth_source = source.clone();
    if st.scale_source.is_empty() {
        // Measured depth is metric; a known length is not used with it.
        st.scale_source = "depth".to_owned();
        if ctx.input.known_length.is_some() {
            ctx.report(0.95, "the depth is metric: the known length is not used".to_owned(), None);
        }
    }
    Ok(StageOutcome::done(Some(source), format!("{valid} pixels with depth")))
}

fn point_cloud(_ctx: &StageCtx<'_>, st: &mut PipelineState) -> Result<StageOutcome, PipelineError> {
    let cloud = pointcloud::from_depth(
        &PipelineState::need(&st.photo, "photo")?.0,
        PipelineState::need(&st.depth, "depth")?,
        &PipelineState::need(&st.mask, "mask")?.0,
        PipelineState::need(&st.camera, "camera")?,
        MAX_POINT_CLOUD_POINTS,
    );
    st.foreground_points = cloud.labels.iter().filter(|l| **l == 1).count();
    let message = format!("{} points, {} in the foreground", cloud.points.len(), st.foreground_points);
    st.cloud = Some(cloud);
    Ok(StageOutcome::done(Some("core:pinhole-unproject".to_owned()), message))
}

/// Runs a model call that a cancel stops while it runs (an ONNX inference in progress:
/// `RunOptions::terminate`).
fn cancellable<T>(
    ctx: &StageCtx<'_>,
    f: impl FnOnce() -> Result<T, crate::models::ModelError>,
) -> Result<T, PipelineError> {
    let cancel = ctx.cancel;
    crate::models::onnx::with_cancel(cancel.shared(), f).map_err(|e| {
        if cancel.is_cancelled() {
            PipelineError::Cancelled
        } else {
            e.into()
        }
    })
}

/// The segment role's instances, when it is an instance-segmentation model.
fn model_instances(
    ctx: &StageCtx<'_>,
    photo: &image::RgbImage,
) -> Result<Option<Vec<crate::models::SegmentedInstance>>, PipelineError> {
    cancellable(ctx, || ctx.models.segment.instances(photo))
}

/// Instances (paper Sec. 3.1): the segment role's instances, or its mask split into instances;
/// then occluded ones completed.
fn instances(ctx: &StageCtx<'_>, st: &mut PipelineState) -> Result<StageOutcome, PipelineError> {
    let photo = &PipelineState::need(&st.photo, "photo")?.0;
    let from_model = model_instances(ctx, photo)?;
    let (source, what) = match from_model {
        Some(_) => (ctx.models.segment.implementation(), "the segment model's instances"),
        None => ("core:instances".to_owned(), "splitting the foreground into instances"),
    };
    ctx.report(0.0, what.to_owned(), Some(source.clone()));
    let rgba = scene_stages::to_rgba(photo);
    let depth_f = scene_stages::depth_to_gray_f32(PipelineState::need(&st.depth, "depth")?);
    let instances = scene_stages::instances(
        from_model,
        &PipelineState::need(&st.mask, "mask")?.0,
        &rgba,
        Some(&depth_f),
        &ctx.options.scene.instances,
    )?;
    // points.ply carries each point's instance id (the asset's `label`): the browser's layout targets.
    if let Some(cloud) = st.cloud.as_mut() {
        cloud.set_instances(&instances.iter().map(|i| (i.id, &i.mask)).collect::<Vec<_>>());
    }
    let mut completed = Vec::with_capacity(instances.len());
    for i in 0..instances.len() {
        ctx.check()?;
        ctx.report(
            0.2 + 0.8 * i as f32 / instances.len() as f32,
            format!("completing occlusions of {} ({}/{})", instances[i].label, i + 1, instances.len()),
            Some(ctx.models.inpaint.implementation()),
        );
        completed.push(scene_stages::complete_instance(i, &instances, &rgba, &depth_f, ctx.models)?);
    }
    let completed_px: usize = completed.iter().map(|c| c.completed_px).sum();
    st.instance_docs = instances
        .iter()
        .zip(&completed)
        .map(|(inst, c)| InstanceDoc {
            id: inst.id,
            object: format!("object-{}", inst.id),
            label: inst.label.clone(),
            area_px: inst.area(),
            bbox: [inst.bbox.x0, inst.bbox.y0, inst.bbox.x1, inst.bbox.y1],
            completed_px: c.completed_px,
            completion_error: c.error.clone(),
            mesh: String::new(),
            layout_loss: None,
            input_view_iou: None,
            layout_pose_kept: None,
            shape: None,
        })
        .collect();
    let message = format!("{} instances, {completed_px} occluded pixels completed", instances.len());
    st.instances = instances;
    st.completed = completed;
    Ok(StageOutcome::done(Some(format!("{source}+{}", ctx.models.inpaint.implementation())), message))
}

/// Meshes: uploaded mesh, image-to-3D role, or the relief mesh.
fn meshes(ctx: &StageCtx<'_>, st: &mut PipelineState) -> Result<StageOutcome, PipelineError> {
    let camera = *PipelineState::need(&st.camera, "camera")?;
    let n = st.instances.len();
    let mut meshes = Vec::with_capacity(n);
    // Without depth, relief backs stop at the depth prior's support and far wall, and solids
    // of revolution turn about the prior's gravity.
    let prior = st.depth_source == "core:depth_prior";
    let scene_options = if st.backstops.is_empty() && st.gravity_up.is_none() && !prior {
        std::borrow::Cow::Borrowed(&ctx.options.scene)
    } else {
        let mut o = ctx.options.scene.clone();
        o.relief.backstops.extend(st.backstops.iter().copied());
        o.relief.up = o.relief.up.or(st.gravity_up.map(glam::Vec3::from));
        // The prior's front already has the silhouette's shape: no point reflection.
        o.relief.front_is_measured &= !prior;
        if prior {
            o.relief.support = o.relief.support.or(st.backstops.first().copied());
        }
        std::borrow::Cow::Owned(o)
    };
    for (i, (inst, c)) in st.instances.iter().zip(&st.completed).enumerate() {
        ctx.check()?;
        ctx.report(
            i as f32 / n.max(1) as f32,
            format!("meshing {} ({}/{n})", inst.label, i + 1),
            Some(ctx.models.image_to_3d.implementation()),
        );
        match scene_stages::object_mesh(inst, c, &camera, ctx.models, &scene_options) {
            Ok(m) => {
                st.instance_docs[i].mesh = m.implementation.clone();
                st.instance_docs[i].shape = m.shape.clone();
                meshes.push(Some(m));
            }
            // An instance without any depth cannot be lifted by the relief mesh: it is kept in
            // the document (and the mask) but gets no asset.
            Err(e @ scene_stages::StageError::Relief { .. }) => {
                st.instance_docs[i].mesh = format!("skipped: {e}");
                meshes.push(None);
            }
            Err(e) => return Err(e.into()),
        }
    }
    let skipped = meshes.iter().filter(|m| m.is_none()).count();
    let mut impls: Vec<String> = meshes.iter().flatten().map(|m| m.implementation.clone()).collect();
    impls.sort();
    impls.dedup();
    let implementation = if impls.is_empty() { None } else { Some(impls.join(",")) };
    let message = format!("{} meshes, {skipped} instances without depth skipped", meshes.len() - skipped);
    st.meshes = meshes;
    Ok(StageOutcome::done(implementation, message))
}

/// Layout (paper Sec. 3.1, Eq. 1): place every object mesh against its instance's points; on
/// the GPU in batches when there is one.
fn layout(ctx: &StageCtx<'_>, st: &mut PipelineState) -> Result<StageOutcome, PipelineError> {
    let camera = *PipelineState::need(&st.camera, "camera")?;
    let depth = PipelineState::need(&st.depth, "depth")?;
    let depth_f = scene_stages::depth_to_gray_f32(depth);
    let scene_depth = zeroscene_core::geom::depth::DepthImage {
        width: depth.width,
        height: depth.height,
        depth_m: depth.depth_m.clone(),
    };
    let (instances, completed, meshes) = (&st.instances, &st.completed, &st.meshes);
    let lc = &ctx.options.scene.layout;
    // A relief mesh runs one epoch from its own pose; a generated mesh the configured restarts.
    let mut layout_impl =
        format!("core:layout({} it/epoch; relief 1 epoch, generated {} epochs)", lc.iterations_per_epoch, lc.epochs);
    let n = instances.len();
    // Pixels of no instance: where the support under an object is looked for.
    let background: Vec<bool> = zeroscene_core::scene::instances::union_mask(instances, depth.width, depth.height)
        .data
        .iter()
        .map(|&m| !m)
        .collect();
    let targets: Vec<Vec<zeroscene_core::glam::Vec3>> = instances
        .iter()
        .zip(meshes)
        .map(
            |(inst, m)| {
                if m.is_some() {
                    scene_stages::instance_points(&inst.mask, &depth_f, &camera)
                } else {
                    Vec::new()
                }
            },
        )
        .collect();
    // With a GPU, every object in one batch per layout config; `gpu_poses[i]` is instance i's
    // (pose, loss). A config the GPU cannot run falls back to the CPU loop below.
    let mut gpu_poses: Vec<Option<(zeroscene_core::geom::pose::Similarity, f32)>> = vec![None; n];
    if let Some(gpu) = &ctx.options.gpu {
        let laid: Vec<usize> = (0..n).filter(|&i| meshes[i].is_some() && targets[i].len() >= 8).collect();
        let items: Vec<gpu_stages::GpuLayoutItem<'_>> = laid
            .iter()
            .filter_map(|&i| {
                meshes[i].as_ref().map(|m| gpu_stages::GpuLayoutItem {
                    object: format!("object-{}", instances[i].id),
                    mesh: m,
                    target: &targets[i],
                    occlusion: scene_stages::layout_occlusion(
                        lc,
                        m,
                        &camera,
                        &scene_depth,
                        scene_stages::LayoutMasks {
                            amodal: &completed[i].amodal_mask.data,
                            visible: &instances[i].mask.data,
                            background: Some(&background),
                        },
                    ),
                })
            })
            .collect();
        if !items.is_empty() {
            let gpu_impl = format!(
                "gpu:layout on {} ({} it/epoch; relief 1 epoch, generated {} epochs)",
                gpu.adapter_summary(),
                lc.iterations_per_epoch,
                lc.epochs
            );
            ctx.report(
                0.0,
                format!("{} objects in one GPU batch per layout config", items.len()),
                Some(gpu_impl.clone()),
            );
            let mut on_chunk = |c: gpu_stages::GpuChunk| {
                ctx.report(
                    c.fraction(),
                    format!(
                        "GPU batch {}/{} ({} objects x {} epochs): iteration {}/{}",
                        c.batch + 1,
                        c.batches,
                        c.objects,
                        c.epochs,
                        c.iterations_done,
                        c.iterations_per_epoch
                    ),
                    Some(gpu_impl.clone()),
                );
            };
            match gpu_stages::layout_objects_gpu(gpu, &items, &camera, lc, &mut on_chunk, ctx.cancel.flag())? {
                gpu_stages::GpuRun::Done(poses) => {
                    for (&i, p) in laid.iter().zip(poses) {
                        gpu_poses[i] = Some(p);
                    }
                    layout_impl = gpu_impl;
                }
                gpu_stages::GpuRun::Cancelled => return Err(PipelineError::Cancelled),
                gpu_stages::GpuRun::Fallback(why) => {
                    eprintln!("zeroscene: layout: {why}; running it on the CPU");
                    ctx.report(0.0, format!("{why}; running the layout on the CPU"), Some(layout_impl.clone()));
                    layout_impl = format!("{layout_impl}; GPU fallback: {why}");
                }
            }
        }
    }
    let mut assets: Vec<Asset> = Vec::new();
    for (i, ((inst, c), m)) in instances.iter().zip(completed).zip(meshes).enumerate() {
        ctx.check()?;
        let Some(m) = m else { continue };
        let object = format!("object-{}", inst.id);
        let target = &targets[i];
        let pose = if target.len() < 8 {
            ctx.report(
                i as f32 / n as f32,
                format!("{object}: too few depth points, keeping the mesh's own pose"),
                Some(layout_impl.clone()),
            );
            m.camera_from_object
        } else {
            let (pose, loss) = match gpu_poses[i] {
                Some(done) => done,
                None => {
                    let mut last = Instant::now();
                    let mut cb = |p: zeroscene_core::layout::LayoutProgress| {
                        if last.elapsed().as_millis() >= 200 {
                            last = Instant::now();
                            let local = (p.epochs_done as f32
                                + p.iteration as f32 / p.iterations_per_epoch.max(1) as f32)
                                / p.epochs.max(1) as f32;
                            ctx.report(
                                (i as f32 + local.min(1.0)) / n as f32,
                                format!("{object}: epoch {}/{}, loss {:.3e}", p.epoch + 1, p.epochs, p.loss),
                                Some(layout_impl.clone()),
                            );
                        }
                    };
                    let (pose, loss, cancelled) = scene_stages::layout_object(
                        &object,
                        m,
                        target,
                        &camera,
                        &scene_depth,
                        scene_stages::LayoutMasks {
                            amodal: &c.amodal_mask.data,
                            visible: &inst.mask.data,
                            background: Some(&background),
                        },
                        lc,
                        &mut cb,
                        ctx.cancel.flag(),
                    )?;
                    if cancelled {
                        return Err(PipelineError::Cancelled);
                    }
                    (pose, loss)
                }
            };
            let (pose, iou, kept) =
                scene_stages::gate_layout(m, pose, &camera, &c.amodal_mask, scene_stages::GateMode::Pipeline);
            st.instance_docs[i].layout_loss = Some(loss);
            st.instance_docs[i].input_view_iou = Some(iou);
            st.instance_docs[i].layout_pose_kept = Some(kept);
            pose
        };
        assets.push(Asset {
            id: object,
            name: format!("foreground_{}_{}", inst.label, inst.id),
            kind: AssetKind::Foreground,
            label: Some(inst.id),
            mesh: m.mesh.clone(),
            camera_from_object: pose,
        });
    }
    let message = format!("{} objects placed", assets.len());
    st.assets = assets;
    Ok(StageOutcome::done(Some(layout_impl), message))
}

/// Background planes (paper Sec. 3.2).
fn background(ctx: &StageCtx<'_>, st: &mut PipelineState) -> Result<StageOutcome, PipelineError> {
    let camera = *PipelineState::need(&st.camera, "camera")?;
    let rgba = scene_stages::to_rgba(&PipelineState::need(&st.photo, "photo")?.0);
    let depth_f = scene_stages::depth_to_gray_f32(PipelineState::need(&st.depth, "depth")?);
    let implementation = Some(format!("core:planes+{}", ctx.models.inpaint.implementation()));
    ctx.report(0.0, "removing the objects and fitting background planes".to_owned(), implementation.clone());
    let o = &ctx.options;
    // The depth prior's up (its support's normal) names floor, table and walls.
    let planes_config = zeroscene_core::scene::planes::PlaneFitConfig {
        up_hint: o.scene.planes.up_hint.or(st.gravity_up.map(glam::Vec3::from)),
        ..o.scene.planes.clone()
    };
    match scene_stages::background(
        &rgba,
        &depth_f,
        &st.instances,
        &camera,
        ctx.models,
        &planes_config,
        &o.scene.background_layout,
        &st.assets,
        Some(ctx.cancel.flag()),
        o.gpu.as_deref().map(|g| g as &dyn scene_stages::PlanePlacementDevice),
    ) {
        Ok(bg) => {
            let moved = bg.placements.iter().filter(|p| p.moved).count();
            let message = format!(
                "{} planes ({}), scale {:.3}, {} points, {moved} moved by the layout loss (placement: {})",
                bg.assets.len(),
                bg.assets.iter().map(|a| a.name.as_str()).collect::<Vec<_>>().join(", "),
                bg.scale,
                bg.points_used,
                bg.placement_device
            );
            st.background_scale = Some(bg.scale);
            st.object_free = Some(bg.object_free);
            st.assets.extend(bg.assets);
            Ok(StageOutcome::done(implementation, message))
        }
        Err(scene_stages::StageError::Background(reason)) => {
            Ok(StageOutcome { status: StageStatus::Skipped, implementation, message: reason })
        }
        Err(e) => Err(e.into()),
    }
}

/// Physics (beyond the paper): the relation graph and, unless the paper configuration is asked
/// for, the correction that makes every object rest on its support without interpenetrating
/// (`zeroscene_core::physics::settle`).
fn physics(ctx: &StageCtx<'_>, st: &mut PipelineState) -> Result<StageOutcome, PipelineError> {
    use crate::export::provenance_of;
    use zeroscene_core::physics::{measure, settle, ScenePhysics, SettleConfig};
    ctx.report(0.0, "resting the objects on their supports".to_owned(), Some("core:physics".to_owned()));
    let docs = st.instance_docs.clone();
    let provenance = |a: &Asset| provenance_of(a, &docs);
    let mut scene = Scene { camera: st.camera, assets: std::mem::take(&mut st.assets) };
    // `settle` keeps the input view (its gate puts back any object whose pixels changed).
    let (report, settled) = match &ctx.options.scene.physics {
        Some(config) => (settle(&mut scene, &provenance, None, config), true),
        None => (measure(&scene, &provenance, &SettleConfig::default()), false),
    };
    let label_of = |id: &str| crate::export::label_of(id, &docs);
    let sp = ScenePhysics::from_report(&scene, &report, &label_of);
    st.assets = scene.assets;
    let doc = physics_doc(&report, &sp, settled);
    let worst = |f: fn(&zeroscene_api::pipeline::ContactDoc) -> f32| {
        doc.objects.iter().map(|o| f(&o.after)).fold(0.0f32, f32::max) * 1000.0
    };
    let kept = report.bodies.iter().filter(|b| b.kept_for_view).count();
    let message = format!(
        "{} objects ({} on a support), gravity from {}{}{}; after: penetration {:.1} mm, gap {:.1} mm, overlap {:.1} mm",
        doc.objects.len(),
        doc.objects.iter().filter(|o| o.rests_on.is_some()).count(),
        doc.gravity_source,
        if settled { ", settled" } else { ", measured only (paper configuration)" },
        if kept > 0 { format!(" ({kept} kept as they were: settling them changed the input view)") } else { String::new() },
        worst(|c| c.support_penetration_m),
        worst(|c| c.floating_gap_m),
        worst(|c| c.max_pair_penetration_m),
    );
    st.physics = Some(doc);
    st.scene_physics = Some(sp);
    Ok(StageOutcome::done(Some("core:physics".to_owned()), message))
}

/// The document's physics section of a settle report.
pub fn physics_doc(
    report: &zeroscene_core::physics::SettleReport,
    sp: &zeroscene_core::physics::ScenePhysics,
    settled: bool,
) -> zeroscene_api::pipeline::PhysicsDoc {
    use zeroscene_api::pipeline::{ContactDoc, PairDoc, PhysicsDoc, PhysicsObjectDoc};
    let contact = |c: &zeroscene_core::physics::ContactMetrics| ContactDoc {
        support_penetration_m: c.support_penetration_m,
        floating_gap_m: c.floating_gap_m,
        max_pair_penetration_m: c.max_pair_penetration_m,
    };
    let ids: Vec<String> = report.bodies.iter().map(|b| b.id.clone()).collect();
    PhysicsDoc {
        gravity_down: report.graph.down.to_array(),
        gravity_source: report.graph.gravity_source.clone(),
        settled,
        objects: report
            .bodies
            .iter()
            .map(|b| PhysicsObjectDoc {
                id: b.id.clone(),
                name: b.name.clone(),
                provenance: match b.provenance {
                    zeroscene_core::physics::Provenance::Generated => "generated".to_owned(),
                    zeroscene_core::physics::Provenance::Model => "model".to_owned(),
                },
                rests_on: b.rests_on.clone(),
                before: contact(&b.before),
                after: contact(&b.after),
                moved_m: b.moved_m,
                scale_factor: b.scale_factor,
                cut: b.cut,
                kept_for_view: b.kept_for_view,
                mass_kg: sp.bodies.iter().find(|x| x.id == b.id).map(|x| x.mass.mass).unwrap_or(0.0),
            })
            .collect(),
        touching: report.graph.touching.iter().map(|&(i, j)| [ids[i].clone(), ids[j].clone()]).collect(),
        pairs: report
            .pairs
            .iter()
            .map(|p| PairDoc { a: p.a.clone(), b: p.b.clone(), before_m: p.before_m, after_m: p.after_m })
            .collect(),
    }
}

fn export(_ctx: &StageCtx<'_>, st: &mut PipelineState) -> Result<StageOutcome, PipelineError> {
    let scene = Scene { camera: st.camera, assets: st.assets.clone() };
    // The physics stage's bodies and supports (settled, or measured with --paper); a pipeline
    // run without that stage (older checkpoints) measures them here.
    let measured;
    let physics = match &st.scene_physics {
        Some(p) => p,
        None => {
            measured = crate::export::instances_physics(&scene, &st.instance_docs);
            &measured
        }
    };
    let glb = crate::export::export_glb_with_physics(&scene, Some(physics)).map_err(PipelineError::Encode)?;
    let message = format!(
        "{} assets, {} bodies, {} static supports, {} bytes",
        scene.assets.len(),
        physics.bodies.len(),
        physics.supports.len(),
        glb.len()
    );
    st.glb = Some(glb);
    Ok(StageOutcome::done(Some("core:gltf_io".to_owned()), message))
}
