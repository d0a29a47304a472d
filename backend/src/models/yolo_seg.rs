//! Instance segmentation through ONNX Runtime, YOLO-seg layout ([`YoloSegConfig`]): the
//! segment role with one mask per object (paper Sec. 3.1, where Grounded-SAM gives them), so the
//! instances stage takes the model's objects instead of splitting one salient mask.
//!
//! Decoding, as Ultralytics does it: letterbox the photo into the input (aspect kept, grey 114
//! padding), keep detections whose best class score reaches the threshold, suppress overlapping
//! boxes per class (greedy NMS), and per kept detection the mask = sigmoid(coefficients .
//! prototypes) sampled bilinearly at each photo pixel inside its box (mapped through the
//! letterbox into the prototype grid), above the mask threshold.

use std::hash::{Hash, Hasher};
use std::path::Path;
use std::sync::Mutex;

use image::{GrayImage, RgbImage};

use super::config::{OnnxConfig, YoloSegConfig};
use super::onnx::{OnnxImageModel, OrtRuntime, TensorF32};
use super::roles::{ModelError, SegmentedInstance, Segmenter};

/// Grey of the letterbox padding (Ultralytics' 114).
const PAD_GREY: u8 = 114;

/// How the photo sits in the model input: input = photo * scale + pad.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Letterbox {
    pub scale: f32,
    pub pad_x: f32,
    pub pad_y: f32,
}

impl Letterbox {
    /// The aspect-preserving fit of a `w` x `h` photo, centred in `input` = `[width, height]`.
    pub fn fit(w: u32, h: u32, input: [u32; 2]) -> Self {
        let scale = (input[0] as f32 / w.max(1) as f32).min(input[1] as f32 / h.max(1) as f32);
        let (nw, nh) = ((w as f32 * scale).round(), (h as f32 * scale).round());
        Self { scale, pad_x: ((input[0] as f32 - nw) * 0.5).floor(), pad_y: ((input[1] as f32 - nh) * 0.5).floor() }
    }
}

/// A YOLO-seg model behind an ONNX session.
pub struct OnnxYoloSeg {
    model: OnnxImageModel,
    config: YoloSegConfig,
    outputs: [String; 2],
    /// The last photo's instances (by a hash of its pixels): the pipeline asks for the mask and
    /// then for the instances of the same photo, and the model runs once. Only
    /// [`Segmenter::instances`] reads it; [`Segmenter::segment`] always runs the model (so
    /// `bench-segment` times inference).
    last: Mutex<Option<(u64, Vec<SegmentedInstance>)>>,
}

impl OnnxYoloSeg {
    /// Loads `config.path` (relative paths are relative to `data_dir`).
    ///
    /// # Errors
    /// [`ModelError`] when the model is missing or invalid or has fewer than two outputs.
    pub fn load(ort: &OrtRuntime, config: YoloSegConfig, data_dir: &Path) -> Result<Self, ModelError> {
        let model = OnnxImageModel::load(ort, Self::image_config(&config), data_dir)?;
        Self::new(model, config)
    }

    /// The image model's settings: values / 255, no mean.
    pub fn image_config(config: &YoloSegConfig) -> OnnxConfig {
        OnnxConfig {
            name: config.name.clone(),
            path: config.path.clone(),
            input_size: config.input_size,
            mean: [0.0; 3],
            std: [255.0; 3],
            layout: "NCHW".to_owned(),
            inputs: config.input.iter().cloned().collect(),
            output: None,
            output_mean: [0.0; 3],
            output_std: [255.0; 3],
        }
    }

    /// # Errors
    /// [`ModelError::Config`] when the graph has fewer than two outputs and none are named, or
    /// a threshold is outside (0, 1).
    pub fn new(model: OnnxImageModel, config: YoloSegConfig) -> Result<Self, ModelError> {
        for (what, v) in [("score_threshold", config.score_threshold), ("mask_threshold", config.mask_threshold)] {
            if v.is_nan() || v <= 0.0 || v >= 1.0 {
                return Err(ModelError::Config(format!("{what} must be in (0, 1), got {v}")));
            }
        }
        let outputs = match &config.outputs {
            Some(o) => o.clone(),
            None => match &model.output_names()?[..] {
                [a, b, ..] => [a.clone(), b.clone()],
                other => {
                    return Err(ModelError::Config(format!(
                        "a YOLO-seg model has two outputs (detections, prototypes); this one has {}",
                        other.len()
                    )))
                }
            },
        };
        Ok(Self { model, config, outputs, last: Mutex::new(None) })
    }

    /// The photo letterboxed into a [1, 3, H, W] tensor in 0..1.
    fn input_tensor(&self, image: &RgbImage) -> (TensorF32, Letterbox) {
        let input = self.config.input_size;
        let lb = Letterbox::fit(image.width(), image.height(), input);
        let (nw, nh) = (
            ((image.width() as f32 * lb.scale).round() as u32).clamp(1, input[0]),
            ((image.height() as f32 * lb.scale).round() as u32).clamp(1, input[1]),
        );
        let resized = image::imageops::resize(image, nw, nh, image::imageops::FilterType::Triangle);
        let mut canvas = RgbImage::from_pixel(input[0], input[1], image::Rgb([PAD_GREY; 3]));
        image::imageops::replace(&mut canvas, &resized, i64::from(lb.pad_x as u32), i64::from(lb.pad_y as u32));
        (self.model.image_tensor(&canvas), lb)
    }

    fn detect(&self, image: &RgbImage, cached: bool) -> Result<Vec<SegmentedInstance>, ModelError> {
        let key = {
            let mut h = std::collections::hash_map::DefaultHasher::new();
            image.dimensions().hash(&mut h);
            image.as_raw().hash(&mut h);
            h.finish()
        };
        let hit = || self.last.lock().ok()?.as_ref().filter(|(k, _)| *k == key).map(|(_, found)| found.clone());
        if let Some(found) = cached.then(hit).flatten() {
            return Ok(found);
        }
        let (tensor, lb) = self.input_tensor(image);
        let out = self.model.run_outputs(vec![tensor], &self.outputs)?;
        let [det, protos] = &out[..] else {
            return Err(ModelError::BadOutput("expected two outputs".to_owned()));
        };
        let found = decode(det, protos, lb, image.width(), image.height(), &self.config)?;
        if let Ok(mut last) = self.last.lock() {
            *last = Some((key, found.clone()));
        }
        Ok(found)
    }
}

impl Segmenter for OnnxYoloSeg {
    fn implementation(&self) -> String {
        self.model.name()
    }
    /// The union of the instances' masks.
    fn segment(&self, image: &RgbImage) -> Result<GrayImage, ModelError> {
        let mut mask = GrayImage::new(image.width(), image.height());
        for inst in self.detect(image, false)? {
            for (m, p) in mask.pixels_mut().zip(inst.mask.pixels()) {
                m.0[0] = m.0[0].max(p.0[0]);
            }
        }
        Ok(mask)
    }
    fn instances(&self, image: &RgbImage) -> Result<Option<Vec<SegmentedInstance>>, ModelError> {
        self.detect(image, true).map(Some)
    }
}

/// One detection before its mask.
#[derive(Debug, Clone, Copy)]
struct Detection {
    /// Box in input pixels: x0, y0, x1, y1.
    b: [f32; 4],
    class: usize,
    score: f32,
    /// Candidate index (its coefficients' column).
    j: usize,
}

fn iou(a: &[f32; 4], b: &[f32; 4]) -> f32 {
    let iw = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0);
    let ih = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    let inter = iw * ih;
    let area = |r: &[f32; 4]| (r[2] - r[0]).max(0.0) * (r[3] - r[1]).max(0.0);
    let union = area(a) + area(b) - inter;
    if union > 0.0 {
        inter / union
    } else {
        0.0
    }
}

/// Decodes the two outputs into instances at the photo's size (`width` x `height`), best first.
///
/// # Errors
/// [`ModelError::BadOutput`] when the shapes are not the YOLO-seg layout.
pub fn decode(
    det: &TensorF32,
    protos: &TensorF32,
    lb: Letterbox,
    width: u32,
    height: u32,
    config: &YoloSegConfig,
) -> Result<Vec<SegmentedInstance>, ModelError> {
    let bad = |what: String| ModelError::BadOutput(format!("YOLO-seg: {what}"));
    let [1, m, mh, mw] = protos.shape[..] else {
        return Err(bad(format!("prototypes should be [1, m, h, w], got {:?}", protos.shape)));
    };
    let [1, a, b] = det.shape[..] else {
        return Err(bad(format!("detections should be [1, C, N] or [1, N, C], got {:?}", det.shape)));
    };
    let (m, mh, mw) = (m as usize, mh as usize, mw as usize);
    if protos.data.len() != m * mh * mw || det.data.len() != (a * b) as usize || m == 0 {
        return Err(bad(format!("output sizes do not match their shapes {:?}, {:?}", det.shape, protos.shape)));
    }
    let (a, b) = (a as usize, b as usize);
    // Which axis holds the channels (4 + classes + m): the one that fits the class list, or
    // the smaller one (N candidates is in the thousands for real exports).
    let channels = if config.classes.is_empty() { a.min(b) } else { config.classes.len() + 4 + m };
    let channels_first = if a == channels {
        true
    } else if b == channels {
        false
    } else {
        return Err(bad(format!(
            "no axis of {:?} has 4 + {} classes + {m} coefficients",
            det.shape,
            config.classes.len()
        )));
    };
    if channels < 5 + m {
        return Err(bad(format!("{channels} channels leave no class score beside 4 box values and {m} coefficients")));
    }
    let n = if channels_first { b } else { a };
    let classes = channels - 4 - m;
    let at = |c: usize, j: usize| if channels_first { det.data[c * n + j] } else { det.data[j * channels + c] };

    let mut found: Vec<Detection> = (0..n)
        .filter_map(|j| {
            let (class, score) =
                (0..classes).map(|k| (k, at(4 + k, j))).max_by(|x, y| x.1.total_cmp(&y.1)).unwrap_or((0, 0.0));
            if score.is_nan() || score < config.score_threshold {
                return None;
            }
            if config.classes.get(class).is_some_and(|c| config.exclude.contains(c)) {
                return None;
            }
            let (cx, cy, w, h) = (at(0, j), at(1, j), at(2, j), at(3, j));
            Some(Detection { b: [cx - 0.5 * w, cy - 0.5 * h, cx + 0.5 * w, cy + 0.5 * h], class, score, j })
        })
        .collect();
    found.sort_by(|x, y| y.score.total_cmp(&x.score));
    let mut kept: Vec<Detection> = Vec::new();
    for d in found {
        if kept.len() >= config.max_instances {
            break;
        }
        if kept.iter().all(|k| k.class != d.class || iou(&k.b, &d.b) <= config.nms_iou) {
            kept.push(d);
        }
    }

    let [iw, ih] = config.input_size;
    let logit_threshold = (config.mask_threshold / (1.0 - config.mask_threshold)).ln();
    let plane = mh * mw;
    let mut out = Vec::with_capacity(kept.len());
    for d in kept {
        // Mask logits on the prototype grid.
        let mut logits = vec![0.0f32; plane];
        for k in 0..m {
            let c = at(4 + classes + k, d.j);
            if c == 0.0 {
                continue;
            }
            for (l, p) in logits.iter_mut().zip(&protos.data[k * plane..(k + 1) * plane]) {
                *l += c * p;
            }
        }
        let sample = |u: f32, v: f32| {
            // Bilinear at grid position (u, v) in cells, centres at +0.5.
            let (x, y) = ((u - 0.5).clamp(0.0, (mw - 1) as f32), (v - 0.5).clamp(0.0, (mh - 1) as f32));
            let (x0, y0) = (x.floor() as usize, y.floor() as usize);
            let (x1, y1) = ((x0 + 1).min(mw - 1), (y0 + 1).min(mh - 1));
            let (fx, fy) = (x - x0 as f32, y - y0 as f32);
            let g = |xx: usize, yy: usize| logits[yy * mw + xx];
            (g(x0, y0) * (1.0 - fx) + g(x1, y0) * fx) * (1.0 - fy) + (g(x0, y1) * (1.0 - fx) + g(x1, y1) * fx) * fy
        };
        // The box in photo pixels.
        let to_photo = |v: f32, pad: f32| (v - pad) / lb.scale;
        let (x0, y0) = (to_photo(d.b[0], lb.pad_x).floor().max(0.0), to_photo(d.b[1], lb.pad_y).floor().max(0.0));
        let (x1, y1) =
            (to_photo(d.b[2], lb.pad_x).ceil().min(width as f32), to_photo(d.b[3], lb.pad_y).ceil().min(height as f32));
        let mut mask = GrayImage::new(width, height);
        let mut any = false;
        for y in (y0 as u32)..(y1.max(y0) as u32) {
            for x in (x0 as u32)..(x1.max(x0) as u32) {
                let (u, v) = ((x as f32 + 0.5) * lb.scale + lb.pad_x, (y as f32 + 0.5) * lb.scale + lb.pad_y);
                if sample(u * mw as f32 / iw as f32, v * mh as f32 / ih as f32) > logit_threshold {
                    mask.put_pixel(x, y, image::Luma([255]));
                    any = true;
                }
            }
        }
        if any {
            let label = config.classes.get(d.class).cloned().unwrap_or_else(|| format!("class-{}", d.class));
            out.push(SegmentedInstance { mask, label, score: d.score });
        }
    }
    Ok(out)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn config(classes: &[&str]) -> YoloSegConfig {
        YoloSegConfig {
            name: None,
            path: "m.onnx".into(),
            input_size: [64, 64],
            classes: classes.iter().map(|s| (*s).to_owned()).collect(),
            exclude: Vec::new(),
            score_threshold: 0.25,
            nms_iou: 0.7,
            mask_threshold: 0.5,
            max_instances: 100,
            input: None,
            outputs: None,
        }
    }

    /// Detections (channels first) of `(cx, cy, w, h, scores, coefficients)` candidates and 2
    /// prototypes on a 16 x 16 grid: +1 on the left half, and +1 on the bottom half.
    fn outputs(cands: &[([f32; 4], [f32; 2], [f32; 2])], channels_first: bool) -> (TensorF32, TensorF32) {
        let c = 4 + 2 + 2;
        // Padded with empty candidates: real exports have thousands, more than channels.
        let n = cands.len() + 8;
        let mut data = vec![0.0; c * n];
        for (j, (b, s, k)) in cands.iter().enumerate() {
            let row: Vec<f32> = b.iter().chain(s).chain(k).copied().collect();
            for (ch, v) in row.into_iter().enumerate() {
                data[if channels_first { ch * n + j } else { j * c + ch }] = v;
            }
        }
        let shape = if channels_first { vec![1, c as i64, n as i64] } else { vec![1, n as i64, c as i64] };
        let mut p = vec![0.0; 2 * 256];
        for y in 0..16 {
            for x in 0..16 {
                p[y * 16 + x] = if x < 8 { 1.0 } else { -1.0 };
                p[256 + y * 16 + x] = if y >= 8 { 1.0 } else { -1.0 };
            }
        }
        (TensorF32 { shape, data }, TensorF32 { shape: vec![1, 2, 16, 16], data: p })
    }

    #[test]
    fn letterbox_keeps_the_aspect_and_centres() {
        let lb = Letterbox::fit(128, 64, [64, 64]);
        assert_eq!(lb, Letterbox { scale: 0.5, pad_x: 0.0, pad_y: 16.0 });
    }

    #[test]
    fn decodes_boxes_classes_masks_and_suppresses_duplicates() {
        // A 128 x 64 photo in a 64 x 64 input: scale 0.5, 16 rows of padding on top.
        let lb = Letterbox::fit(128, 64, [64, 64]);
        let cands = [
            // Left object (class 0): box over the left half of the photo, mask = left prototype.
            ([16.0, 32.0, 32.0, 32.0], [0.9, 0.1], [8.0, 0.0]),
            // A duplicate of it with a lower score: suppressed.
            ([17.0, 32.0, 30.0, 30.0], [0.8, 0.1], [8.0, 0.0]),
            // Right object (class 1): right half, mask = bottom prototype (its lower half).
            ([48.0, 32.0, 32.0, 32.0], [0.1, 0.6], [0.0, 8.0]),
            // Too weak.
            ([48.0, 32.0, 8.0, 8.0], [0.1, 0.2], [0.0, 8.0]),
        ];
        for channels_first in [true, false] {
            let (det, protos) = outputs(&cands, channels_first);
            let found = decode(&det, &protos, lb, 128, 64, &config(&["box", "cup"])).unwrap();
            assert_eq!(found.len(), 2, "channels first {channels_first}");
            let (left, right) = (&found[0], &found[1]);
            assert_eq!((left.label.as_str(), right.label.as_str()), ("box", "cup"));
            assert!((left.score - 0.9).abs() < 1e-6);
            let count = |m: &GrayImage, x0: u32, x1: u32, y0: u32, y1: u32| {
                (y0..y1)
                    .flat_map(|y| (x0..x1).map(move |x| (x, y)))
                    .filter(|&(x, y)| m.get_pixel(x, y).0[0] > 0)
                    .count()
            };
            // Left: the whole left half of the photo (box x 0..64, y 0..64), nothing right of it.
            assert_eq!(count(&left.mask, 0, 64, 0, 64), 64 * 64);
            assert_eq!(count(&left.mask, 64, 128, 0, 64), 0);
            // Right: the lower half of the right half.
            assert_eq!(count(&right.mask, 64, 128, 32, 64), 64 * 32);
            assert_eq!(count(&right.mask, 64, 128, 0, 32) + count(&right.mask, 0, 64, 0, 64), 0);
        }
        // An excluded class (background here) is dropped.
        let (det, protos) = outputs(&cands, true);
        let mut no_cups = config(&["box", "cup"]);
        no_cups.exclude = vec!["cup".to_owned()];
        let found = decode(&det, &protos, lb, 128, 64, &no_cups).unwrap();
        assert_eq!(found.iter().map(|f| f.label.as_str()).collect::<Vec<_>>(), ["box"]);
        // Without class names the smaller axis holds the channels and labels are indices.
        let (det, protos) = outputs(&cands, true);
        let found = decode(&det, &protos, lb, 128, 64, &config(&[])).unwrap();
        assert_eq!(found[1].label, "class-1");
        // Shapes outside the layout are errors, not panics.
        let bad = TensorF32 { shape: vec![1, 3, 3], data: vec![0.0; 9] };
        assert!(decode(&bad, &protos, lb, 128, 64, &config(&["a"])).is_err());
        let bad_protos = TensorF32 { shape: vec![1, 2, 16], data: vec![0.0; 32] };
        assert!(decode(&det, &bad_protos, lb, 128, 64, &config(&[])).is_err());
    }
}
