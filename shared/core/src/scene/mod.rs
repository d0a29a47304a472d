//! The scene document: every asset with its pose, in the input camera's frame (this file), and
//! the stages that build it from a photo (paper Sec. 3.1-3.2), one child module each.

pub mod backdrop;
pub mod depth_prior;
pub mod edit;
pub mod inpaint;
pub mod instances;
pub mod planes;
pub mod relief;
pub mod shapes;

use crate::geom::camera::PinholeCamera;
use crate::geom::mesh::Mesh;
use crate::geom::pose::Similarity;
use serde::{Deserialize, Serialize};

/// Foreground object or background plane.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AssetKind {
    Foreground,
    Background,
}

/// One separable asset: a mesh in its own frame and units, and its pose in the camera frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Asset {
    /// Stable id within the scene (e.g. "object-1", "plane-0").
    pub id: String,
    /// Human-readable name, used as the glTF node name.
    pub name: String,
    pub kind: AssetKind,
    /// Instance label in the input label image, when the asset came from one.
    pub label: Option<u32>,
    pub mesh: Mesh,
    /// `camera_from_object`: maps asset-file points (own units) to OpenCV camera-frame metres.
    pub camera_from_object: Similarity,
}

impl Asset {
    /// An asset from its parts (fields in declaration order).
    pub fn new(
        id: impl Into<String>,
        name: impl Into<String>,
        kind: AssetKind,
        label: Option<u32>,
        mesh: Mesh,
        camera_from_object: Similarity,
    ) -> Self {
        Self { id: id.into(), name: name.into(), kind, label, mesh, camera_from_object }
    }
}

/// A whole scene in the OpenCV frame of the input camera (metres).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct Scene {
    pub camera: Option<PinholeCamera>,
    pub assets: Vec<Asset>,
}
