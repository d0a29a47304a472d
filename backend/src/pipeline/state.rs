//! What the scene pipeline has produced so far ([`PipelineState`]): every stage reads its inputs from
//! it and writes its outputs into it, and the runner persists it after each stage (a
//! [`Checkpoints`] store), so a job interrupted by a restart resumes after its last completed
//! stage instead of from the photo.
//!
//! The checkpoint is CBOR (compact, self-describing: the core types' own serde forms, textures as
//! PNG); the photo and the mask are PNG, depth and points raw little-endian arrays.

use std::path::PathBuf;

use image::{GrayImage, RgbImage};
use serde::{Deserialize, Deserializer, Serialize, Serializer};
use zeroscene_core::geom::camera::PinholeCamera;
use zeroscene_core::geom::mesh::Rgba8Image;
use zeroscene_core::scene::instances::Instance;
use zeroscene_core::scene::Asset;

use super::pointcloud::PointCloud;
use super::scene_stages::{CompletedInstance, ObjectMesh};
use super::types::PipelineError;
use crate::input::DepthMap;
use zeroscene_api::pipeline::{InstanceDoc, Stage, StageReport};

/// Version of the checkpoint format; a checkpoint of another version is ignored (the job runs
/// from the start).
pub const CHECKPOINT_VERSION: u32 = 1;

/// The pipeline's data between stages. Fields are `None` (or empty) until the stage that makes
/// them has run; [`PipelineState::stages`] lists the stages completed, in order.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct PipelineState {
    pub version: u32,
    /// FNV-1a of the job's input bytes and options: a checkpoint of other input is not resumed.
    pub input_key: u64,
    pub stages: Vec<StageReport>,
    // decode
    pub photo: Option<PngRgb>,
    pub user_depth: Option<DepthMap>,
    pub embedded_depth: Option<DepthMap>,
    pub camera: Option<PinholeCamera>,
    pub camera_source: String,
    /// The photo's lines' estimate (no depth only).
    #[serde(default)]
    pub camera_estimate: Option<zeroscene_api::pipeline::CameraEstimateDoc>,
    // segment
    pub mask: Option<PngGray>,
    pub foreground_fraction: f32,
    // depth
    pub depth: Option<DepthMap>,
    pub depth_source: String,
    /// Up in the camera frame when the depth came from the geometric prior (its support's
    /// normal): the background planes are classified against it.
    #[serde(default)]
    pub gravity_up: Option<[f32; 3]>,
    /// Where the metric scale came from: `depth`, `known_length` or `camera_height_prior`.
    #[serde(default)]
    pub scale_source: String,
    /// The depth prior's support plane and far wall, in that order (normals towards the
    /// camera): relief backs stop at them, and boxes stand on the first.
    #[serde(default)]
    pub backstops: Vec<zeroscene_core::geom::plane::Plane>,
    // point_cloud
    pub cloud: Option<PointCloud>,
    pub foreground_points: usize,
    // instances
    pub instances: Vec<Instance>,
    pub completed: Vec<CompletedInstance>,
    pub instance_docs: Vec<InstanceDoc>,
    // meshes
    pub meshes: Vec<Option<ObjectMesh>>,
    // layout
    pub assets: Vec<Asset>,
    // background
    pub background_scale: Option<f32>,
    pub object_free: Option<Rgba8Image>,
    // physics
    pub physics: Option<zeroscene_api::pipeline::PhysicsDoc>,
    pub scene_physics: Option<zeroscene_core::physics::ScenePhysics>,
    // export
    pub glb: Option<Vec<u8>>,
}

impl PipelineState {
    /// A fresh state for the input with key `input_key`.
    pub fn new(input_key: u64) -> Self {
        Self { version: CHECKPOINT_VERSION, input_key, ..Default::default() }
    }

    pub fn has_run(&self, stage: Stage) -> bool {
        self.stages.iter().any(|s| s.stage == stage)
    }

    /// The last completed stage.
    pub fn last_stage(&self) -> Option<Stage> {
        self.stages.last().map(|s| s.stage)
    }

    /// The state's CBOR.
    ///
    /// # Errors
    /// [`PipelineError::Encode`] when serialising fails.
    pub fn encode(&self) -> Result<Vec<u8>, PipelineError> {
        let mut out = Vec::new();
        ciborium::into_writer(self, &mut out).map_err(|e| PipelineError::Encode(format!("checkpoint: {e}")))?;
        Ok(out)
    }

    /// A state from its CBOR (`None` when it cannot be read or has another version).
    pub fn decode(bytes: &[u8]) -> Option<Self> {
        ciborium::from_reader::<Self, _>(bytes).ok().filter(|s| s.version == CHECKPOINT_VERSION)
    }

    /// A field a completed stage made.
    ///
    /// # Errors
    /// [`PipelineError::Encode`] naming the field when it is missing (a checkpoint that lies).
    pub fn need<'a, T>(field: &'a Option<T>, name: &str) -> Result<&'a T, PipelineError> {
        field.as_ref().ok_or_else(|| PipelineError::Encode(format!("pipeline state has no {name}")))
    }
}

/// Where the runner keeps a job's state between stages.
pub trait Checkpoints: Send + Sync {
    /// The last state saved, if any.
    fn load(&self) -> Option<PipelineState>;
    /// Saves the state after a completed stage (atomically: a crash leaves the previous one).
    ///
    /// # Errors
    /// [`PipelineError::Encode`] when it cannot be written.
    fn save(&self, state: &PipelineState) -> Result<(), PipelineError>;
}

/// Checkpoints in one file (written to a temporary name, then renamed over the old one).
#[derive(Debug, Clone)]
pub struct FileCheckpoints {
    pub path: PathBuf,
}

impl Checkpoints for FileCheckpoints {
    fn load(&self) -> Option<PipelineState> {
        PipelineState::decode(&std::fs::read(&self.path).ok()?)
    }

    fn save(&self, state: &PipelineState) -> Result<(), PipelineError> {
        let bytes = state.encode()?;
        let tmp = self.path.with_extension("tmp");
        std::fs::write(&tmp, &bytes)
            .and_then(|()| std::fs::rename(&tmp, &self.path))
            .map_err(|e| PipelineError::Encode(format!("writing {}: {e}", self.path.display())))
    }
}

/// FNV-1a over byte slices (the input key of a checkpoint).
pub fn input_key(parts: &[&[u8]]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for part in parts {
        for b in part.iter().chain(&[0xff]) {
            h ^= u64::from(*b);
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
    }
    h
}

/// An RGB image kept as PNG in the checkpoint.
#[derive(Debug, Clone, PartialEq)]
pub struct PngRgb(pub RgbImage);

/// A grey image kept as PNG in the checkpoint.
#[derive(Debug, Clone, PartialEq)]
pub struct PngGray(pub GrayImage);

fn to_png<S: Serializer>(img: image::DynamicImage, s: S) -> Result<S::Ok, S::Error> {
    let png = crate::input::to_png(&img).map_err(serde::ser::Error::custom)?;
    s.serialize_bytes(&png)
}

fn from_png<'de, D: Deserializer<'de>>(d: D) -> Result<image::DynamicImage, D::Error> {
    let bytes: serde_bytes_like::Bytes = Deserialize::deserialize(d)?;
    image::load_from_memory_with_format(&bytes.0, image::ImageFormat::Png).map_err(serde::de::Error::custom)
}

impl Serialize for PngRgb {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        to_png(image::DynamicImage::ImageRgb8(self.0.clone()), s)
    }
}

impl<'de> Deserialize<'de> for PngRgb {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        Ok(Self(from_png(d)?.to_rgb8()))
    }
}

impl Serialize for PngGray {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        to_png(image::DynamicImage::ImageLuma8(self.0.clone()), s)
    }
}

impl<'de> Deserialize<'de> for PngGray {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        Ok(Self(from_png(d)?.to_luma8()))
    }
}

/// A byte string read from either a CBOR byte string or a sequence of numbers.
mod serde_bytes_like {
    use serde::de::{Deserialize, Deserializer, SeqAccess, Visitor};

    pub struct Bytes(pub Vec<u8>);

    impl<'de> Deserialize<'de> for Bytes {
        fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
            struct V;
            impl<'de> Visitor<'de> for V {
                type Value = Bytes;
                fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                    f.write_str("bytes")
                }
                fn visit_bytes<E: serde::de::Error>(self, v: &[u8]) -> Result<Bytes, E> {
                    Ok(Bytes(v.to_vec()))
                }
                fn visit_byte_buf<E: serde::de::Error>(self, v: Vec<u8>) -> Result<Bytes, E> {
                    Ok(Bytes(v))
                }
                fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Bytes, A::Error> {
                    let mut out = Vec::new();
                    while let Some(b) = seq.next_element::<u8>()? {
                        out.push(b);
                    }
                    Ok(Bytes(out))
                }
            }
            d.deserialize_bytes(V)
        }
    }
}
