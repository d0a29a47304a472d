//! Geometry: cameras, poses, meshes, images and masks, point clouds, nearest neighbours,
//! Chamfer distances, surface sampling, convex hulls and CPU rasterisers. Everything else in the crate builds
//! on these modules; they depend on nothing outside `geom`.

pub mod camera;
pub mod chamfer;
pub mod depth;
pub mod hull;
pub mod image2d;
pub mod linalg;
pub mod mesh;
pub mod nn;
pub mod plane;
pub mod pointcloud;
pub mod pose;
pub mod raster;
pub mod sampling;
pub mod unlit;
