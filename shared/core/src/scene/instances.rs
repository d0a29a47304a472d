//! Foreground instances from a salient-object mask (paper Sec. 3.1, "Instance segmentation";
//! the paper uses Grounding DINO + Grounded-SAM; the embedded default of the segment role is
//! ISNet's single saliency mask, split here into instances).
//!
//! ISNet gives one soft mask for all salient objects, so touching objects merge. The split:
//! 1. threshold the saliency ([`InstanceConfig::saliency_threshold`]);
//! 2. build the pixel graph of the foreground (8-neighbours) with edge weight = colour difference
//!    of the lightly smoothed photo (RGB, 0..255 scale) plus a depth term (relative depth jump
//!    times [`InstanceConfig::depth_weight`]); edges across a relative depth jump above
//!    [`InstanceConfig::depth_cut_rel`] are cut outright;
//! 3. graph-based segmentation (Felzenszwalb and Huttenlocher, IJCV 2004) restricted to the
//!    foreground, with threshold `k / |C|`;
//! 4. merge fragments below [`InstanceConfig::min_fragment_px`] into their most similar
//!    neighbour, drop instances below [`InstanceConfig::min_area_px`].
//!
//! User corrections: [`add_instance_from_box`] (box-prompted segmentation: the segment role run
//! on the box crop), [`split_instance`] (seeded minimax region growing from clicks, i.e. a
//! watershed on the same edge weights) and [`merge_instances`].

use crate::geom::image2d::{check_same_size, GrayF32Image, ImageError, Mask, PixelBox};
use crate::geom::mesh::Rgba8Image;
use glam::Vec2;
use serde::{Deserialize, Serialize};
use std::cmp::Reverse;
use std::collections::BinaryHeap;

/// Errors of instance extraction and editing.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InstanceError {
    #[error(transparent)]
    Image(#[from] ImageError),
    #[error("no instance with id {0}")]
    UnknownId(u32),
    #[error("need at least {needed} {what}, got {got}")]
    TooFew { what: &'static str, needed: usize, got: usize },
    #[error("click ({x}, {y}) is not inside instance {id}")]
    ClickOutside { x: f32, y: f32, id: u32 },
    #[error("the box {0:?} is empty or outside the image")]
    BadBox(PixelBox),
    #[error("the new instance has {area} pixels, fewer than the minimum {min}")]
    TooSmall { area: usize, min: usize },
}

/// Settings of [`extract_instances`]. The paper's segmenter (Grounded-SAM) needs none of these;
/// they are ours, for 640x480-ish photos.
#[derive(Debug, Clone, PartialEq)]
pub struct InstanceConfig {
    /// Saliency above this is foreground.
    pub saliency_threshold: f32,
    /// Instances smaller than this (pixels) are removed.
    pub min_area_px: usize,
    /// Fragments smaller than this are merged into a neighbour.
    pub min_fragment_px: usize,
    /// Felzenszwalb-Huttenlocher scale `k` (larger = bigger segments), in 0..255 colour units.
    pub felzenszwalb_k: f32,
    /// Gaussian smoothing of the photo before computing colour differences (pixels).
    pub smoothing_sigma_px: f32,
    /// Weight of the relative depth jump `|dz| / z` in an edge weight.
    pub depth_weight: f32,
    /// Relative depth jump between neighbours above which they are never in one instance.
    pub depth_cut_rel: f32,
    /// With depth, colour differences count this much (depth is the more reliable cue).
    pub colour_weight_with_depth: f32,
    /// Edge weight added where one of the two depths is missing.
    pub unknown_depth_weight: f32,
    /// With depth, adjacent segments are merged when at least this share of the measurable part
    /// of their common boundary (valid depth on both sides) is depth-continuous (jump below
    /// `depth_cut_rel`): colour edges inside one object (labels, rims) do not split it.
    pub merge_min_continuous_share: f32,
    /// Without depth, brightness differences count this much against chroma differences in an
    /// edge weight (shading changes across one object's faces; with depth: 1).
    pub luma_weight_without_depth: f32,
    /// A segment with almost no valid depth (under a tenth of its pixels: a sensor hole on a
    /// dark or slanted face) cannot be told apart by depth: it joins the neighbour it shares the
    /// longest boundary with when it has less than this share of that neighbour's area.
    pub depthless_fragment_max_share: f32,
}

impl Default for InstanceConfig {
    fn default() -> Self {
        Self {
            saliency_threshold: 0.5,
            min_area_px: 400,
            min_fragment_px: 600,
            felzenszwalb_k: 3000.0,
            smoothing_sigma_px: 0.8,
            depth_weight: 1000.0,
            depth_cut_rel: 0.03,
            colour_weight_with_depth: 0.5,
            unknown_depth_weight: 30.0,
            merge_min_continuous_share: 0.5,
            luma_weight_without_depth: 0.5,
            depthless_fragment_max_share: 0.25,
        }
    }
}

/// One foreground instance `{p_i, m_i}` of the paper: its mask, crop box and label.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Instance {
    /// Stable id (1-based; unique within one result).
    pub id: u32,
    /// Full-image mask.
    pub mask: Mask,
    /// Tight bounding box of the mask (the crop `p_i`).
    pub bbox: PixelBox,
    /// Display label ("object-<id>" unless a caller names it).
    pub label: String,
    /// Mean saliency inside the mask (1 for user-added instances without saliency).
    pub score: f32,
}

impl Instance {
    fn new(id: u32, mask: Mask, score: f32) -> Option<Self> {
        let bbox = mask.bounding_box()?;
        Some(Self { id, mask, bbox, label: format!("object-{id}"), score })
    }
    /// Pixel count.
    pub fn area(&self) -> usize {
        self.mask.area()
    }

    /// The crop `p_i` of the photo (the instance's box, grown by `margin_px`), with the pixels
    /// outside the mask made transparent (alpha 0), as image-to-3D services expect.
    pub fn crop(&self, photo: &Rgba8Image, margin_px: u32) -> Rgba8Image {
        let b = self.bbox.padded(margin_px, photo.width, photo.height);
        let mut out = crate::geom::image2d::crop(photo, b);
        if self.mask.size() == (photo.width, photo.height) {
            for y in 0..out.height {
                for x in 0..out.width {
                    if !self.mask.get(b.x0 + x, b.y0 + y) {
                        let mut p = out.get(x, y);
                        p[3] = 0;
                        out.set(x, y, p);
                    }
                }
            }
        }
        out
    }
}

/// Output of [`extract_instances`].
#[derive(Debug, Clone, PartialEq)]
pub struct InstancesResult {
    /// Instances, largest first, ids 1..=n.
    pub instances: Vec<Instance>,
    /// The thresholded foreground (before tiny components were removed).
    pub foreground: Mask,
}

/// Edge weights between neighbouring pixels from colour and (optional) depth.
struct EdgeCost<'a> {
    rgb: Vec<[f32; 3]>,
    depth: Option<&'a GrayF32Image>,
    width: usize,
    height: usize,
    config: &'a InstanceConfig,
}

/// Depth relation of two neighbouring pixels.
#[derive(Clone, Copy, PartialEq)]
enum DepthStep {
    /// Both valid; the relative jump.
    Valid(f32),
    /// One of the depths is missing (sensor holes cluster at depth discontinuities).
    Unknown,
    /// No depth map given.
    NoDepth,
}

impl EdgeCost<'_> {
    fn z(&self, x: i64, y: i64) -> Option<f32> {
        let d = self.depth?;
        if x < 0 || y < 0 || x >= self.width as i64 || y >= self.height as i64 {
            return None;
        }
        let z = d.data[y as usize * self.width + x as usize];
        (z.is_finite() && z > 0.0).then_some(z)
    }

    /// Relative depth jump between pixel `a` and its neighbour `b`, measured both between the
    /// two pixels and over a 3-pixel baseline (`a - d` to `b + d`), since real depth sensors
    /// smear discontinuities over a couple of pixels.
    fn depth_step(&self, a: usize, b: usize) -> DepthStep {
        if self.depth.is_none() {
            return DepthStep::NoDepth;
        }
        let (ax, ay) = ((a % self.width) as i64, (a / self.width) as i64);
        let (bx, by) = ((b % self.width) as i64, (b / self.width) as i64);
        let (dx, dy) = (bx - ax, by - ay);
        let (Some(za), Some(zb)) = (self.z(ax, ay), self.z(bx, by)) else { return DepthStep::Unknown };
        let mut rel = (za - zb).abs() / za.min(zb);
        if let (Some(zo), Some(zp)) = (self.z(ax - dx, ay - dy), self.z(bx + dx, by + dy)) {
            rel = rel.max((zo - zp).abs() / zo.min(zp));
        }
        DepthStep::Valid(rel)
    }

    /// `None` when the edge crosses a depth discontinuity.
    fn weight(&self, a: usize, b: usize) -> Option<f32> {
        let (p, q) = (self.rgb[a], self.rgb[b]);
        let d = [p[0] - q[0], p[1] - q[1], p[2] - q[2]];
        // Split the difference into its brightness part (along grey) and its chroma part; the
        // brightness part counts `luma_weight` times: the faces of one box differ in shading,
        // two objects more often in hue.
        let luma2 = (d[0] + d[1] + d[2]).powi(2) / 3.0;
        let chroma2 = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2] - luma2).max(0.0);
        let wl = if self.depth.is_some() { 1.0 } else { self.config.luma_weight_without_depth };
        let colour = (wl * wl * luma2 + chroma2).sqrt();
        match self.depth_step(a, b) {
            DepthStep::NoDepth => Some(colour),
            DepthStep::Unknown => {
                Some(self.config.colour_weight_with_depth * colour + self.config.unknown_depth_weight)
            }
            DepthStep::Valid(rel) if rel > self.config.depth_cut_rel => None,
            DepthStep::Valid(rel) => {
                Some(self.config.colour_weight_with_depth * colour + self.config.depth_weight * rel)
            }
        }
    }
}

fn smoothed_rgb(image: &Rgba8Image, sigma: f32) -> Vec<[f32; 3]> {
    let (w, h) = (image.width as usize, image.height as usize);
    let src: Vec<[f32; 3]> = image.pixels.iter().map(|p| [p[0] as f32, p[1] as f32, p[2] as f32]).collect();
    if sigma <= 0.0 {
        return src;
    }
    let r = (3.0 * sigma).ceil() as i64;
    let kernel: Vec<f32> = (-r..=r).map(|i| (-(i * i) as f32 / (2.0 * sigma * sigma)).exp()).collect();
    let ksum: f32 = kernel.iter().sum();
    let blur = |src: &[[f32; 3]], horizontal: bool| -> Vec<[f32; 3]> {
        let mut out = vec![[0.0; 3]; src.len()];
        for y in 0..h as i64 {
            for x in 0..w as i64 {
                let mut acc = [0.0f32; 3];
                for (k, &kv) in kernel.iter().enumerate() {
                    let o = k as i64 - r;
                    let (xx, yy) = if horizontal {
                        ((x + o).clamp(0, w as i64 - 1), y)
                    } else {
                        (x, (y + o).clamp(0, h as i64 - 1))
                    };
                    let s = src[yy as usize * w + xx as usize];
                    for c in 0..3 {
                        acc[c] += kv * s[c];
                    }
                }
                out[y as usize * w + x as usize] = acc.map(|v| v / ksum);
            }
        }
        out
    };
    let tmp = blur(&src, true);
    blur(&tmp, false)
}

struct DisjointSet {
    parent: Vec<u32>,
    size: Vec<u32>,
    internal: Vec<f32>,
}

impl DisjointSet {
    fn new(n: usize) -> Self {
        Self { parent: (0..n as u32).collect(), size: vec![1; n], internal: vec![0.0; n] }
    }
    fn find(&mut self, mut x: u32) -> u32 {
        while self.parent[x as usize] != x {
            let p = self.parent[x as usize];
            self.parent[x as usize] = self.parent[p as usize];
            x = p;
        }
        x
    }
    fn union(&mut self, a: u32, b: u32, w: f32) -> u32 {
        let (a, b) = if self.size[a as usize] < self.size[b as usize] { (b, a) } else { (a, b) };
        self.parent[b as usize] = a;
        self.size[a as usize] += self.size[b as usize];
        self.internal[a as usize] = self.internal[a as usize].max(self.internal[b as usize]).max(w);
        a
    }
}

/// Instances from an instance-segmentation model's masks (the paper's Sec. 3.1 path: one mask
/// per object, as Grounded-SAM or a YOLO-seg model gives them), each `(mask, label, score)` at
/// image size. Masks may overlap: each pixel goes to the highest-scoring mask that has it, so
/// the instances partition the foreground as [`extract_instances`]' do. Instances left with
/// fewer than `min_area_px` pixels are dropped; ids are 1.. in order of score; an empty label
/// becomes `object-<id>`.
///
/// # Errors
/// [`InstanceError::Image`] when a mask's size is not `(width, height)`.
pub fn instances_from_masks(
    masks: Vec<(Mask, String, f32)>,
    width: u32,
    height: u32,
    min_area_px: usize,
) -> Result<Vec<Instance>, InstanceError> {
    for (m, _, _) in &masks {
        check_same_size(m.size(), (width, height))?;
    }
    let mut order: Vec<usize> = (0..masks.len()).collect();
    order.sort_by(|&a, &b| masks[b].2.total_cmp(&masks[a].2));
    let mut taken = Mask::new(width, height);
    let mut out = Vec::new();
    for k in order {
        let (m, label, score) = &masks[k];
        let mut own = Mask::new(width, height);
        for (i, (&inside, seen)) in m.data.iter().zip(taken.data.iter_mut()).enumerate() {
            if inside && !*seen {
                own.data[i] = true;
                *seen = true;
            }
        }
        if own.area() < min_area_px.max(1) {
            continue;
        }
        let id = out.len() as u32 + 1;
        if let Some(mut inst) = Instance::new(id, own, *score) {
            if !label.is_empty() {
                inst.label = label.clone();
            }
            out.push(inst);
        }
    }
    Ok(out)
}

/// Splits a saliency mask into instances (see the module docs).
///
/// `saliency` is 0..1 at image size; `depth` (metres, 0 = unknown) is optional.
///
/// # Errors
/// [`InstanceError::Image`] when the sizes differ.
pub fn extract_instances(
    saliency: &GrayF32Image,
    photo: &Rgba8Image,
    depth: Option<&GrayF32Image>,
    config: &InstanceConfig,
) -> Result<InstancesResult, InstanceError> {
    check_same_size(saliency.size(), (photo.width, photo.height))?;
    if let Some(d) = depth {
        check_same_size(saliency.size(), d.size())?;
    }
    let (w, h) = (photo.width as usize, photo.height as usize);
    let foreground = saliency.threshold(config.saliency_threshold);
    let cost = EdgeCost { rgb: smoothed_rgb(photo, config.smoothing_sigma_px), depth, width: w, height: h, config };

    // Edges inside the foreground (8-neighbourhood, each pair once).
    let mut edges: Vec<(f32, u32, u32)> = Vec::new();
    for y in 0..h {
        for x in 0..w {
            let a = y * w + x;
            if !foreground.data[a] {
                continue;
            }
            for (dx, dy) in [(1i64, 0i64), (0, 1), (1, 1), (-1, 1)] {
                let (xx, yy) = (x as i64 + dx, y as i64 + dy);
                if xx < 0 || yy < 0 || xx >= w as i64 || yy >= h as i64 {
                    continue;
                }
                let b = yy as usize * cost.width + xx as usize;
                if foreground.data[b] {
                    if let Some(wt) = cost.weight(a, b) {
                        edges.push((wt, a as u32, b as u32));
                    }
                }
            }
        }
    }
    edges.sort_by(|a, b| a.0.total_cmp(&b.0));

    // Felzenszwalb-Huttenlocher: merge when w <= min(Int(C) + k/|C|).
    let mut ds = DisjointSet::new(w * h);
    for &(wt, a, b) in &edges {
        let (ra, rb) = (ds.find(a), ds.find(b));
        if ra == rb {
            continue;
        }
        let ta = ds.internal[ra as usize] + config.felzenszwalb_k / ds.size[ra as usize] as f32;
        let tb = ds.internal[rb as usize] + config.felzenszwalb_k / ds.size[rb as usize] as f32;
        if wt <= ta.min(tb) {
            ds.union(ra, rb, wt);
        }
    }
    // Small fragments join their cheapest neighbour.
    for &(wt, a, b) in &edges {
        let (ra, rb) = (ds.find(a), ds.find(b));
        if ra != rb
            && ((ds.size[ra as usize] as usize) < config.min_fragment_px
                || (ds.size[rb as usize] as usize) < config.min_fragment_px)
        {
            ds.union(ra, rb, wt);
        }
    }

    // With depth: merge adjacent segments along depth-continuous boundaries.
    if depth.is_some() {
        let mut boundary: std::collections::HashMap<(u32, u32), (u32, u32)> = std::collections::HashMap::new();
        for y in 0..h {
            for x in 0..w {
                let a = y * w + x;
                if !foreground.data[a] {
                    continue;
                }
                for (dx, dy) in [(1i64, 0i64), (0, 1)] {
                    let (xx, yy) = (x as i64 + dx, y as i64 + dy);
                    if xx >= w as i64 || yy >= h as i64 {
                        continue;
                    }
                    let b = yy as usize * w + xx as usize;
                    if !foreground.data[b] {
                        continue;
                    }
                    let (ra, rb) = (ds.find(a as u32), ds.find(b as u32));
                    if ra == rb {
                        continue;
                    }
                    let key = (ra.min(rb), ra.max(rb));
                    let e = boundary.entry(key).or_default();
                    // (continuous, discontinuous); boundaries with unknown depth do not vote.
                    match cost.depth_step(a, b) {
                        DepthStep::Valid(rel) if rel <= config.depth_cut_rel => e.0 += 1,
                        DepthStep::Valid(_) => e.1 += 1,
                        _ => {}
                    }
                }
            }
        }
        let mut pairs: Vec<((u32, u32), (u32, u32))> = boundary.into_iter().collect();
        pairs.sort_unstable();
        for ((ra, rb), (continuous, discontinuous)) in pairs {
            if continuous as f32 >= config.merge_min_continuous_share * (continuous + discontinuous) as f32
                && continuous >= 5
            {
                let (fa, fb) = (ds.find(ra), ds.find(rb));
                if fa != fb {
                    ds.union(fa, fb, 0.0);
                }
            }
        }
    }

    // With depth: a small segment without depth joins the neighbour it touches most.
    if let Some(d) = depth {
        merge_depthless_fragments(&mut ds, &foreground, d, w, h, config.depthless_fragment_max_share);
    }

    // Collect segments.
    let mut root_to_slot = std::collections::HashMap::new();
    let mut masks: Vec<Mask> = Vec::new();
    let mut sal_sum: Vec<f32> = Vec::new();
    for i in 0..w * h {
        if !foreground.data[i] {
            continue;
        }
        let r = ds.find(i as u32);
        let slot = *root_to_slot.entry(r).or_insert_with(|| {
            masks.push(Mask::new(photo.width, photo.height));
            sal_sum.push(0.0);
            masks.len() - 1
        });
        masks[slot].data[i] = true;
        sal_sum[slot] += saliency.data[i];
    }
    let mut instances: Vec<(Mask, f32)> = masks
        .into_iter()
        .zip(sal_sum)
        .filter_map(|(m, s)| {
            let a = m.area();
            (a >= config.min_area_px).then(|| (m, s / a as f32))
        })
        .collect();
    instances.sort_by_key(|(m, _)| Reverse(m.area()));
    let instances =
        instances.into_iter().enumerate().filter_map(|(k, (m, s))| Instance::new(k as u32 + 1, m, s)).collect();
    Ok(InstancesResult { instances, foreground })
}

/// Merges each segment with valid depth on under a tenth of its pixels into the neighbour with
/// the longest common boundary, when its area is below `max_share` of that neighbour's.
fn merge_depthless_fragments(
    ds: &mut DisjointSet,
    foreground: &Mask,
    depth: &GrayF32Image,
    w: usize,
    h: usize,
    max_share: f32,
) {
    loop {
        let mut valid: std::collections::HashMap<u32, (u32, u32)> = std::collections::HashMap::new();
        let mut boundary: std::collections::HashMap<(u32, u32), u32> = std::collections::HashMap::new();
        for y in 0..h {
            for x in 0..w {
                let a = y * w + x;
                if !foreground.data[a] {
                    continue;
                }
                let ra = ds.find(a as u32);
                let z = depth.data[a];
                let e = valid.entry(ra).or_default();
                e.1 += 1;
                if z.is_finite() && z > 0.0 {
                    e.0 += 1;
                }
                for (dx, dy) in [(1usize, 0usize), (0, 1)] {
                    let (xx, yy) = (x + dx, y + dy);
                    if xx >= w || yy >= h || !foreground.data[yy * w + xx] {
                        continue;
                    }
                    let rb = ds.find((yy * w + xx) as u32);
                    if ra != rb {
                        *boundary.entry((ra, rb)).or_default() += 1;
                        *boundary.entry((rb, ra)).or_default() += 1;
                    }
                }
            }
        }
        let mut best: std::collections::HashMap<u32, (u32, u32)> = std::collections::HashMap::new();
        for (&(a, b), &n) in &boundary {
            let e = best.entry(a).or_insert((b, 0));
            if n > e.1 || (n == e.1 && b < e.0) {
                *e = (b, n);
            }
        }
        let mut merged = false;
        let mut order: Vec<u32> = valid.keys().copied().collect();
        order.sort_unstable();
        for a in order {
            let (ok, total) = valid[&a];
            if 10 * ok >= total {
                continue;
            }
            let Some(&(b, _)) = best.get(&a) else { continue };
            let (ra, rb) = (ds.find(a), ds.find(b));
            if ra == rb {
                continue;
            }
            if (ds.size[ra as usize] as f32) < max_share * ds.size[rb as usize] as f32 {
                ds.union(ra, rb, 0.0);
                merged = true;
            }
        }
        if !merged {
            break;
        }
    }
}

/// Adds an instance from a user-drawn box (box-prompted segmentation).
///
/// `saliency_in_box` is the segment role's output on the box crop (box-sized, 0..1); it is
/// thresholded at `config.saliency_threshold` and its largest component kept. The new instance
/// takes its pixels from any existing instance (instances left below `min_area_px` are removed).
/// Returns the new id.
///
/// # Errors
/// [`InstanceError`] for an empty box, a crop of the wrong size, or a too small result.
pub fn add_instance_from_box(
    instances: &mut Vec<Instance>,
    image_size: (u32, u32),
    bbox: PixelBox,
    saliency_in_box: &GrayF32Image,
    config: &InstanceConfig,
) -> Result<u32, InstanceError> {
    let clamped = bbox.clamped(image_size.0, image_size.1);
    if clamped.is_empty() || clamped != bbox {
        return Err(InstanceError::BadBox(bbox));
    }
    check_same_size(saliency_in_box.size(), (bbox.width(), bbox.height()))?;
    let local = saliency_in_box.threshold(config.saliency_threshold).largest_component();
    let mut mask = Mask::new(image_size.0, image_size.1);
    let mut score = 0.0;
    for y in 0..bbox.height() {
        for x in 0..bbox.width() {
            if local.get(x, y) {
                mask.set(bbox.x0 + x, bbox.y0 + y, true);
                score += saliency_in_box.get(x, y);
            }
        }
    }
    let area = mask.area();
    if area < config.min_area_px.max(1) {
        return Err(InstanceError::TooSmall { area, min: config.min_area_px });
    }
    for inst in instances.iter_mut() {
        check_same_size(inst.mask.size(), image_size)?;
        for (m, &n) in inst.mask.data.iter_mut().zip(&mask.data) {
            *m = *m && !n;
        }
    }
    instances.retain(|i| i.area() >= config.min_area_px.max(1));
    for inst in instances.iter_mut() {
        if let Some(b) = inst.mask.bounding_box() {
            inst.bbox = b;
        }
    }
    let id = instances.iter().map(|i| i.id).max().unwrap_or(0) + 1;
    let inst = Instance::new(id, mask, score / area as f32)
        .ok_or(InstanceError::TooSmall { area, min: config.min_area_px })?;
    instances.push(inst);
    Ok(id)
}

/// Splits instance `id` into one instance per click: every pixel goes to the click it reaches
/// with the smallest largest edge weight (minimax path, a seeded watershed on colour + depth
/// differences). The first part keeps `id`; the others get new ids, returned in click order.
///
/// # Errors
/// [`InstanceError`] for an unknown id, fewer than two clicks, a click outside the instance, or
/// size mismatches.
pub fn split_instance(
    instances: &mut Vec<Instance>,
    id: u32,
    clicks: &[Vec2],
    photo: &Rgba8Image,
    depth: Option<&GrayF32Image>,
    config: &InstanceConfig,
) -> Result<Vec<u32>, InstanceError> {
    if clicks.len() < 2 {
        return Err(InstanceError::TooFew { what: "clicks", needed: 2, got: clicks.len() });
    }
    let pos = instances.iter().position(|i| i.id == id).ok_or(InstanceError::UnknownId(id))?;
    let mask = instances[pos].mask.clone();
    check_same_size(mask.size(), (photo.width, photo.height))?;
    if let Some(d) = depth {
        check_same_size(mask.size(), d.size())?;
    }
    let (w, h) = (mask.width as usize, mask.height as usize);
    let mut seeds = Vec::new();
    for c in clicks {
        let (x, y) = (c.x.round() as i64, c.y.round() as i64);
        if !mask.get_or_false(x, y) {
            return Err(InstanceError::ClickOutside { x: c.x, y: c.y, id });
        }
        seeds.push(y as usize * w + x as usize);
    }
    let cost = EdgeCost { rgb: smoothed_rgb(photo, config.smoothing_sigma_px), depth, width: w, height: h, config };
    // Minimax (bottleneck) Dijkstra from all seeds; depth-cut edges cost a large constant so
    // that every pixel is still reached.
    const CUT: f32 = 1e6;
    let mut best = vec![f32::INFINITY; w * h];
    let mut owner = vec![usize::MAX; w * h];
    let mut heap = BinaryHeap::new();
    for (k, &s) in seeds.iter().enumerate() {
        best[s] = 0.0;
        owner[s] = k;
        heap.push(Reverse((0u32, s, k)));
    }
    while let Some(Reverse((cbits, i, k))) = heap.pop() {
        let c = f32::from_bits(cbits);
        if c > best[i] || owner[i] != k {
            continue;
        }
        let (x, y) = ((i % w) as i64, (i / w) as i64);
        for (dx, dy) in crate::geom::image2d::NEIGHBOURS_8 {
            let (xx, yy) = (x + dx, y + dy);
            if !mask.get_or_false(xx, yy) {
                continue;
            }
            let j = yy as usize * w + xx as usize;
            let nc = c.max(cost.weight(i, j).unwrap_or(CUT));
            if nc < best[j] {
                best[j] = nc;
                owner[j] = k;
                heap.push(Reverse((nc.to_bits(), j, k)));
            }
        }
    }
    let score = instances[pos].score;
    let mut next_id = instances.iter().map(|i| i.id).max().unwrap_or(0) + 1;
    let mut ids = Vec::new();
    let mut parts = Vec::new();
    for k in 0..seeds.len() {
        let m = Mask { width: mask.width, height: mask.height, data: owner.iter().map(|&o| o == k).collect() };
        let new_id = if k == 0 {
            id
        } else {
            next_id += 1;
            next_id - 1
        };
        if let Some(inst) = Instance::new(new_id, m, score) {
            ids.push(new_id);
            parts.push(inst);
        }
    }
    instances.remove(pos);
    instances.extend(parts);
    Ok(ids)
}

/// Merges the instances `ids` into the first one (its id and label are kept). Returns that id.
///
/// # Errors
/// [`InstanceError`] for fewer than two ids or an unknown id.
pub fn merge_instances(instances: &mut Vec<Instance>, ids: &[u32]) -> Result<u32, InstanceError> {
    if ids.len() < 2 {
        return Err(InstanceError::TooFew { what: "instance ids", needed: 2, got: ids.len() });
    }
    for &id in ids {
        if !instances.iter().any(|i| i.id == id) {
            return Err(InstanceError::UnknownId(id));
        }
    }
    let keep = ids[0];
    let mut merged: Option<Mask> = None;
    let (mut score_sum, mut area_sum) = (0.0f32, 0usize);
    for inst in instances.iter().filter(|i| ids.contains(&i.id)) {
        let a = inst.area();
        score_sum += inst.score * a as f32;
        area_sum += a;
        merged = Some(match merged {
            None => inst.mask.clone(),
            Some(m) => {
                check_same_size(m.size(), inst.mask.size())?;
                m.union(&inst.mask)
            }
        });
    }
    instances.retain(|i| i.id == keep || !ids.contains(&i.id));
    if let (Some(inst), Some(m)) = (instances.iter_mut().find(|i| i.id == keep), merged) {
        if let Some(b) = m.bounding_box() {
            inst.bbox = b;
        }
        inst.mask = m;
        inst.score = if area_sum > 0 { score_sum / area_sum as f32 } else { inst.score };
    }
    Ok(keep)
}

/// The union of all instance masks (the objects to remove for the background, Sec. 3.2).
pub fn union_mask(instances: &[Instance], width: u32, height: u32) -> Mask {
    let mut m = Mask::new(width, height);
    for inst in instances {
        if inst.mask.size() == (width, height) {
            for (a, &b) in m.data.iter_mut().zip(&inst.mask.data) {
                *a |= b;
            }
        }
    }
    m
}
