//! `zeroscene eval-instances DATASET...`: the pipeline's instances against ground-truth visible
//! masks ([`zeroscene_core::eval::metrics::instance_scores`]): recall at IoU 0.5 of the annotated
//! objects with more than 2,000 visible pixels, objects split into two or more instances, and
//! instances that merge objects.
//!
//! Data sets: a YCB-Video frame folder (`000001-gt.json`, label PNG; run with its depth and
//! intrinsics unless `--rgb-only`) and a BOP scene folder (`scene_gt.json`, `scene_camera.json`,
//! `models/obj_NNNNNN.ply`, `rgb/NNNNNN.png`; RGB only, as LM-O has no depth here), whose
//! visible masks are rendered from the ground-truth models and poses with core's z-buffer
//! rasteriser. The pipeline runs with the embedded defaults and a 1-iteration layout (the
//! instances do not depend on it).

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use serde::Serialize;
use zeroscene_core::eval::metrics::{instance_scores, InstanceScores};
use zeroscene_core::geom::image2d::Mask;
use zeroscene_core::geom::pose::Similarity;
use zeroscene_core::geom::raster::{render_depth, RasterObject};

use crate::input::{InputLimits, Intrinsics};
use crate::pipeline::{self, CancelToken, PipelineInput, PipelineOptions};

/// Objects with at most this many visible pixels are not scored.
pub const MIN_VISIBLE_PX: usize = 2000;
/// IoU at which an object counts as found.
pub const RECALL_IOU: f32 = 0.5;

#[derive(Debug, Clone, clap::Args)]
pub struct EvalInstancesArgs {
    /// Data set folders (YCB-Video frame or BOP scene).
    #[arg(required = true)]
    pub datasets: Vec<PathBuf>,
    /// Run the YCB-Video frame without its depth and intrinsics.
    #[arg(long)]
    pub rgb_only: bool,
    /// Write the report as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    #[arg(long)]
    pub data_dir: Option<PathBuf>,
    #[arg(long)]
    pub models: Option<PathBuf>,
}

/// One image's scores.
#[derive(Debug, Clone, Serialize)]
pub struct ImageInstances {
    pub image: String,
    pub with_depth: bool,
    pub scores: InstanceScores,
}

/// Ground truth of one image: its input and its objects' visible masks.
pub struct GroundTruthImage {
    pub name: String,
    pub input: PipelineInput,
    pub masks: Vec<(u32, Mask)>,
}

pub(super) fn floats(v: &serde_json::Value) -> Vec<f32> {
    v.as_array()
        .map(|a| {
            a.iter()
                .flat_map(|x| x.as_array().cloned().unwrap_or_else(|| vec![x.clone()]))
                .filter_map(|x| x.as_f64())
                .map(|x| x as f32)
                .collect()
        })
        .unwrap_or_default()
}

/// The YCB-Video frame of `dir` (labels from its label PNG).
///
/// # Errors
/// Missing or malformed files.
pub fn ycbv_frame(dir: &Path, rgb_only: bool) -> anyhow::Result<GroundTruthImage> {
    let gt: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("000001-gt.json"))?)
        .context("parsing 000001-gt.json")?;
    let k = floats(&gt["camera"]["K"]);
    if k.len() != 9 {
        bail!("gt: camera.K is not 3x3");
    }
    let mpu = gt["depth"]["meters_per_unit"].as_f64().context("gt: depth.meters_per_unit")? as f32;
    let (w, h, labels) =
        super::layout::read_integer_png(&dir.join(gt["label"]["file"].as_str().unwrap_or("000001-label.png")))?;
    let mut ids: Vec<u32> = labels.iter().copied().filter(|&l| l != 0).collect();
    ids.sort_unstable();
    ids.dedup();
    let masks = ids
        .iter()
        .map(|&id| (id, Mask { width: w, height: h, data: labels.iter().map(|&l| l == id).collect() }))
        .collect();
    let input = PipelineInput {
        photo: std::fs::read(dir.join(gt["color"].as_str().unwrap_or("000001-color.png")))?,
        depth: if rgb_only {
            None
        } else {
            Some(std::fs::read(dir.join(gt["depth"]["file"].as_str().unwrap_or("000001-depth.png")))?)
        },
        depth_scale: if rgb_only { None } else { Some(mpu) },
        intrinsics: if rgb_only { None } else { Some(Intrinsics { fx: k[0], fy: k[4], cx: k[2], cy: k[5] }) },
        known_length: None,
    };
    Ok(GroundTruthImage { name: format!("{}/000001", dir.display()), input, masks })
}

/// Every image of the BOP scene `dir` that has its RGB file, with visible masks rendered from
/// the models and poses (z-buffer over all annotated objects).
///
/// # Errors
/// Missing or malformed files.
pub fn bop_scene(dir: &Path) -> anyhow::Result<Vec<GroundTruthImage>> {
    let gt: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("scene_gt.json"))?).context("parsing scene_gt.json")?;
    let cams: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("scene_camera.json"))?)
        .context("parsing scene_camera.json")?;
    let mut out = Vec::new();
    let mut keys: Vec<&String> = gt.as_object().context("scene_gt.json: not an object")?.keys().collect();
    keys.sort_by_key(|k| k.parse::<u32>().unwrap_or(u32::MAX));
    let mut meshes: std::collections::HashMap<u64, zeroscene_core::geom::mesh::Mesh> = std::collections::HashMap::new();
    for key in keys {
        let rgb = dir.join("rgb").join(format!("{:06}.png", key.parse::<u32>().unwrap_or(0)));
        if !rgb.is_file() {
            continue;
        }
        let photo = std::fs::read(&rgb)?;
        let (w, h) = image::load_from_memory(&photo).map(|i| (i.width(), i.height()))?;
        let k = floats(&cams[key.as_str()]["cam_K"]);
        if k.len() != 9 {
            bail!("scene_camera.json: image {key} has no 3x3 cam_K");
        }
        let camera = zeroscene_core::geom::camera::PinholeCamera::new(k[0], k[4], k[2], k[5], w, h);
        let mut objects = Vec::new();
        for o in gt[key.as_str()].as_array().context("scene_gt: image entry")? {
            let id = o["obj_id"].as_u64().context("scene_gt: obj_id")?;
            if let std::collections::hash_map::Entry::Vacant(e) = meshes.entry(id) {
                let path = dir.join("models").join(format!("obj_{id:06}.ply"));
                let bytes = std::fs::read(&path).with_context(|| format!("reading {}", path.display()))?;
                let asset = zeroscene_core::formats::load_asset(
                    &bytes,
                    &path.to_string_lossy(),
                    &zeroscene_core::formats::no_external_files,
                )?;
                e.insert(asset.merged_mesh().context("model without triangles")?);
            }
            let r: [f32; 9] =
                floats(&o["cam_R_m2c"]).try_into().map_err(|_| anyhow::anyhow!("cam_R_m2c is not 3x3"))?;
            let t = floats(&o["cam_t_m2c"]);
            if t.len() != 3 {
                bail!("cam_t_m2c is not a 3-vector");
            }
            // Millimetres throughout: the camera is unit-free.
            objects.push((id as u32, Similarity::from_rotation_rows(r, glam::Vec3::new(t[0], t[1], t[2]), 1.0)));
        }
        let items: Vec<RasterObject<'_>> = objects
            .iter()
            .map(|(id, pose)| RasterObject { mesh: &meshes[&u64::from(*id)], camera_from_object: *pose, label: *id })
            .collect();
        let r = render_depth(&camera, &items);
        let masks = objects
            .iter()
            .map(|(id, _)| {
                (*id, Mask { width: w, height: h, data: r.labels.labels.iter().map(|&l| l == *id).collect() })
            })
            .collect();
        out.push(GroundTruthImage {
            name: format!("{}/{key}", dir.display()),
            input: PipelineInput { photo, depth: None, depth_scale: None, intrinsics: None, known_length: None },
            masks,
        });
    }
    Ok(out)
}

/// Runs the pipeline on one image and scores its instances.
///
/// # Errors
/// A failing pipeline.
pub fn score_image(image: &GroundTruthImage, models: &crate::models::Models) -> anyhow::Result<ImageInstances> {
    let options = PipelineOptions::default().with_layout_schedule(Some(1), Some(1));
    let out = pipeline::run_with_options(
        &image.input,
        &options,
        models,
        &InputLimits::default(),
        &|_: pipeline::Progress| {},
        &CancelToken::default(),
    )?;
    let predicted: Vec<(u32, &Mask)> = out.instance_masks.iter().map(|(i, m)| (*i, m)).collect();
    let truth: Vec<(u32, &Mask)> = image.masks.iter().map(|(i, m)| (*i, m)).collect();
    Ok(ImageInstances {
        image: image.name.clone(),
        with_depth: image.input.depth.is_some(),
        scores: instance_scores(&predicted, &truth, MIN_VISIBLE_PX, RECALL_IOU),
    })
}

/// # Errors
/// Unreadable data sets or pipeline failures.
pub fn run(args: EvalInstancesArgs) -> anyhow::Result<()> {
    let data_dir = args.data_dir.clone().unwrap_or_else(super::default_data_dir);
    let models = super::load_models(args.models.as_deref(), &data_dir)?;
    let mut images = Vec::new();
    for d in &args.datasets {
        if d.join("000001-gt.json").is_file() {
            images.push(ycbv_frame(d, args.rgb_only)?);
        } else if d.join("scene_gt.json").is_file() {
            images.extend(bop_scene(d)?);
        } else {
            bail!("{}: neither a YCB-Video frame (000001-gt.json) nor a BOP scene (scene_gt.json)", d.display());
        }
    }
    let mut results = Vec::new();
    println!("{:<40} {:>6} {:>9} {:>6} {:>6} {:>9}", "image", "depth", "recall", "split", "merges", "instances");
    for img in &images {
        let r = score_image(img, &models)?;
        let s = &r.scores;
        println!(
            "{:<40} {:>6} {:>4}/{:<4} {:>6} {:>6} {:>9}",
            r.image, r.with_depth, s.recalled, s.scored, s.split, s.merging_instances, s.predicted
        );
        for o in &s.objects {
            println!(
                "    object {:>3}: {:>6} px, best IoU {:.3} (instance {:?}), pieces {:?}",
                o.id, o.visible_px, o.best_iou, o.best_instance, o.pieces
            );
        }
        results.push(r);
    }
    if let Some(p) = &args.json {
        std::fs::write(p, serde_json::to_vec_pretty(&results)?).with_context(|| format!("writing {}", p.display()))?;
    }
    Ok(())
}
