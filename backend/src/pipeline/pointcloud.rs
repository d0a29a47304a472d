//! Depth map -> coloured point cloud through the core pinhole camera, and its PLY encoding.

use glam::{Vec2, Vec3};
use image::{GrayImage, RgbImage};
use zeroscene_core::camera::PinholeCamera;

use crate::input::DepthMap;

/// Points in the OpenCV camera frame (metres) with colours and labels (1 = foreground mask),
/// and, once the instances are known, each point's instance id (0 = none).
#[derive(Debug, Clone, Default, PartialEq)]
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
    pub fn set_instances(&mut self, instances: &[(u32, &zeroscene_core::image2d::Mask)]) {
        self.instances = self
            .pixels
            .iter()
            .map(|&[x, y]| instances.iter().find(|(_, m)| m.get(x, y)).and_then(|(id, _)| u16::try_from(*id).ok()).unwrap_or(0))
            .collect();
    }
}

/// Back-projects every valid depth pixel (depth > 0 and finite) on a regular grid whose stride
/// keeps at most `max_points` points.
pub fn from_depth(photo: &RgbImage, depth: &DepthMap, mask: &GrayImage, camera: &PinholeCamera, max_points: usize) -> PointCloud {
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

#[cfg(test)]
mod tests {
    use super::*;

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
