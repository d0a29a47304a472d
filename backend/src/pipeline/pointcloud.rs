//! Depth map -> coloured point cloud through the core pinhole camera, and its PLY encoding.

use glam::{Vec2, Vec3};
use image::{GrayImage, RgbImage};
use zeroscene_core::geom::camera::PinholeCamera;

use crate::input::DepthMap;

/// Points in the OpenCV camera frame (metres) with colours and labels (1 = foreground mask),
/// and, once the instances are known, each point's instance id (0 = none).
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PointCloud {
    pub points: Vec<Vec3>,
    pub colors: Vec<[u8; 3]>,
    pub labels: Vec<u8>,
    /// The pixel `[x, y]` each point came from.
    pub pixels: Vec<[u32; 2]>,
    /// Instance id per point (the scene assets' `label`), empty until [`PointCloud::set_instances`].
    pub instances: Vec<u16>,
}

impl PointCloud {
    /// Sets each point's instance id from the instances' masks (`(id, mask)`; the first mask
    /// containing the point's pixel wins, 0 = none). Ids above 65,535 are stored as 0.
    pub fn set_instances(&mut self, instances: &[(u32, &zeroscene_core::geom::image2d::Mask)]) {
        self.instances = self
            .pixels
            .iter()
            .map(|&[x, y]| {
                instances
                    .iter()
                    .find(|(_, m)| m.get_or_false(i64::from(x), i64::from(y)))
                    .and_then(|(id, _)| u16::try_from(*id).ok())
                    .unwrap_or(0)
            })
            .collect();
    }
}

/// Back-projects every valid depth pixel (depth > 0 and finite) on a regular grid whose stride
/// keeps at most `max_points` points.
pub fn from_depth(
    photo: &RgbImage,
    depth: &DepthMap,
    mask: &GrayImage,
    camera: &PinholeCamera,
    max_points: usize,
) -> PointCloud {
    let (w, h) = (depth.width, depth.height);
    let pixels = (w as usize) * (h as usize);
    let stride = ((pixels as f64 / max_points.max(1) as f64).sqrt().ceil() as u32).max(1);
    let mut cloud = PointCloud::default();
    for y in (0..h).step_by(stride as usize) {
        for x in (0..w).step_by(stride as usize) {
            let z = depth.get(x, y);
            if !(z > 0.0 && z.is_finite()) {
                continue;
            }
            cloud.points.push(camera.unproject(Vec2::new(x as f32, y as f32), z));
            cloud.colors.push(photo.get_pixel(x, y).0);
            cloud.labels.push(u8::from(mask.get_pixel(x, y).0[0] > 127));
            cloud.pixels.push([x, y]);
        }
    }
    cloud
}

/// Binary little-endian PLY: `x y z` (float), `red green blue label` (uchar), and when the
/// instances are set `instance` (ushort: the scene asset's `label`, 0 = none).
pub fn to_ply(cloud: &PointCloud) -> Vec<u8> {
    let with_instances = cloud.instances.len() == cloud.points.len() && !cloud.points.is_empty();
    let header = format!(
        "ply\nformat binary_little_endian 1.0\ncomment frame: OpenCV camera (x right, y down, z forward), metres\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nproperty uchar label\n{}end_header\n",
        cloud.points.len(),
        if with_instances { "property ushort instance\n" } else { "" }
    );
    let mut out = header.into_bytes();
    out.reserve(cloud.points.len() * 18);
    for (i, ((p, c), l)) in cloud.points.iter().zip(&cloud.colors).zip(&cloud.labels).enumerate() {
        for v in [p.x, p.y, p.z] {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out.extend_from_slice(&[c[0], c[1], c[2], *l]);
        if with_instances {
            out.extend_from_slice(&cloud.instances[i].to_le_bytes());
        }
    }
    out
}

/// Reads back a PLY written by [`to_ply`] (with or without the `instance` property); each
/// point's pixel is recovered by projecting it through `camera` (the points were unprojected
/// from pixel centres of that camera).
///
/// # Errors
/// A message when the bytes are not this module's PLY layout.
pub fn from_ply(bytes: &[u8], camera: &PinholeCamera) -> Result<PointCloud, String> {
    let end = bytes.windows(11).position(|w| w == b"end_header\n").ok_or("no PLY header end")? + 11;
    let header = std::str::from_utf8(&bytes[..end]).map_err(|_| "PLY header is not UTF-8")?;
    if !header.starts_with("ply\nformat binary_little_endian 1.0\n") {
        return Err("not a binary little-endian PLY".to_owned());
    }
    let count: usize = header
        .lines()
        .find_map(|l| l.strip_prefix("element vertex "))
        .and_then(|n| n.trim().parse().ok())
        .ok_or("no vertex count")?;
    let props: Vec<&str> = header.lines().filter_map(|l| l.strip_prefix("property ")).collect();
    let with_instances = match props.as_slice() {
        ["float x", "float y", "float z", "uchar red", "uchar green", "uchar blue", "uchar label"] => false,
        ["float x", "float y", "float z", "uchar red", "uchar green", "uchar blue", "uchar label", "ushort instance"] => {
            true
        }
        _ => return Err(format!("unexpected PLY properties {props:?}")),
    };
    let stride = if with_instances { 18 } else { 16 };
    let body = &bytes[end..];
    if body.len() != count * stride {
        return Err(format!("PLY body has {} bytes for {count} points of {stride}", body.len()));
    }
    let mut cloud = PointCloud::default();
    for rec in body.chunks_exact(stride) {
        let f = |k: usize| f32::from_le_bytes([rec[4 * k], rec[4 * k + 1], rec[4 * k + 2], rec[4 * k + 3]]);
        let p = Vec3::new(f(0), f(1), f(2));
        let px =
            camera.project(p).map_or([u32::MAX; 2], |q| [q.x.round().max(0.0) as u32, q.y.round().max(0.0) as u32]);
        cloud.points.push(p);
        cloud.colors.push([rec[12], rec[13], rec[14]]);
        cloud.labels.push(rec[15]);
        cloud.pixels.push(px);
        if with_instances {
            cloud.instances.push(u16::from_le_bytes([rec[16], rec[17]]));
        }
    }
    Ok(cloud)
}

/// `points.ply` with every point's instance id recomputed from `instances` (after an instance
/// edit: add, split, merge), keeping points, colours and the foreground flag.
///
/// # Errors
/// As [`from_ply`].
pub fn relabel_ply(
    bytes: &[u8],
    camera: &PinholeCamera,
    instances: &[(u32, &zeroscene_core::geom::image2d::Mask)],
) -> Result<Vec<u8>, String> {
    let mut cloud = from_ply(bytes, camera)?;
    cloud.set_instances(instances);
    Ok(to_ply(&cloud))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mask_of(f: impl Fn(u32, u32) -> bool) -> zeroscene_core::geom::image2d::Mask {
        zeroscene_core::geom::image2d::Mask::from_vec(
            32,
            24,
            (0..24).flat_map(|y| (0..32).map(move |x| (x, y))).map(|(x, y)| f(x, y)).collect(),
        )
        .unwrap()
    }

    #[test]
    fn ply_round_trip_and_relabel() {
        let cam = PinholeCamera::new(100.0, 100.0, 16.0, 12.0, 32, 24);
        let depth =
            DepthMap { width: 32, height: 24, depth_m: (0..32 * 24).map(|i| 1.0 + (i % 7) as f32 * 0.1).collect() };
        let mask = GrayImage::from_fn(32, 24, |x, _| image::Luma([if x < 16 { 255 } else { 0 }]));
        let mut cloud = from_depth(
            &RgbImage::from_fn(32, 24, |x, y| image::Rgb([x as u8, y as u8, 7])),
            &depth,
            &mask,
            &cam,
            10_000,
        );
        let left = mask_of(|x, _| x < 16);
        cloud.set_instances(&[(3, &left)]);
        let back = from_ply(&to_ply(&cloud), &cam).unwrap();
        assert_eq!(back, cloud);
        // Split the left instance into top (id 3) and bottom (id 9) halves.
        let top = mask_of(|x, y| x < 16 && y < 12);
        let bottom = mask_of(|x, y| x < 16 && y >= 12);
        let relabelled =
            from_ply(&relabel_ply(&to_ply(&cloud), &cam, &[(3, &top), (9, &bottom)]).unwrap(), &cam).unwrap();
        for (px, id) in relabelled.pixels.iter().zip(&relabelled.instances) {
            let expected = if px[0] >= 16 {
                0
            } else if px[1] < 12 {
                3
            } else {
                9
            };
            assert_eq!(*id, expected, "pixel {px:?}");
        }
        assert_eq!(relabelled.points, cloud.points);
        // Old files without instances read too; garbage is an error.
        let mut plain = cloud.clone();
        plain.instances.clear();
        assert!(from_ply(&to_ply(&plain), &cam).unwrap().instances.is_empty());
        assert!(from_ply(b"ply\nformat ascii 1.0\nend_header\n", &cam).is_err());
        let mut cut = to_ply(&cloud);
        cut.truncate(cut.len() - 3);
        assert!(from_ply(&cut, &cam).is_err());
    }

    #[test]
    fn back_projection_recovers_a_plane() {
        let cam = PinholeCamera::new(100.0, 100.0, 16.0, 12.0, 32, 24);
        let depth = DepthMap { width: 32, height: 24, depth_m: vec![2.0; 32 * 24] };
        let mask = GrayImage::from_fn(32, 24, |x, _| image::Luma([if x < 16 { 255 } else { 0 }]));
        let cloud = from_depth(&RgbImage::new(32, 24), &depth, &mask, &cam, 10_000);
        assert_eq!(cloud.points.len(), 32 * 24);
        assert!(cloud.points.iter().all(|p| (p.z - 2.0).abs() < 1e-6));
        // Pixel (0, 0) is (0 - 16) / 100 * 2 = -0.32 m left.
        assert!((cloud.points[0].x + 0.32).abs() < 1e-6);
        assert_eq!(cloud.labels.iter().filter(|l| **l == 1).count(), 16 * 24);
        let ply = to_ply(&cloud);
        let header_end = ply.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
        assert_eq!(ply.len() - header_end, 32 * 24 * 16);
        let sub = from_depth(&RgbImage::new(32, 24), &depth, &mask, &cam, 100);
        assert!(sub.points.len() <= 100 && !sub.points.is_empty());
    }
}
