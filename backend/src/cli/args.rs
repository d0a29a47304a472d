//! Argument groups shared by several subcommands (flattened into each, so the flags are the
//! same everywhere).

use std::path::PathBuf;

use crate::models::Models;

/// The photo's optional depth map and intrinsics.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct PhotoInputArgs {
    /// Depth map (single-channel PNG, same size as the photo).
    #[arg(long)]
    pub depth: Option<PathBuf>,
    /// Metres per depth unit (e.g. 0.001 for millimetres).
    #[arg(long)]
    pub depth_scale: Option<String>,
    /// Intrinsics `fx,fy,cx,cy` in pixels.
    #[arg(long)]
    pub intrinsics: Option<String>,
    /// Without depth: `auto` estimates the focal length (unless intrinsics or EXIF give it)
    /// and gravity from the photo's straight lines; `assumed` keeps the fixed prior (60 degree
    /// vertical field of view, 30 degrees pitch, no roll).
    #[arg(long, default_value = "auto", value_parser = ["auto", "assumed"])]
    pub camera: String,
    /// Without depth: a length you know in the photo, `x0,y0,x1,y1,metres` (two pixels and the
    /// distance between the surfaces seen there); it sets the scene's metric scale instead of
    /// the assumed 1 m camera height.
    #[arg(long)]
    pub known_length: Option<String>,
    /// Objects' volume when meshed from the photo: `auto` chooses per silhouette a solid of
    /// revolution (symmetric about gravity's image), a box standing on the support, the front
    /// reflected through the centre (measured depth) or an inflated shape; `slab` keeps the flat
    /// relief slab with a mirrored back.
    #[arg(long, default_value = "auto", value_parser = crate::input::parse_object_shape)]
    pub object_shape: crate::input::ObjectShape,
}

impl PhotoInputArgs {
    /// Applies `--camera` to the pipeline options.
    pub fn apply(&self, options: &mut crate::pipeline::PipelineOptions) {
        if self.camera == "assumed" {
            options.scene.camera_estimate = None;
        }
        options.set_object_shape(self.object_shape);
    }

    /// The pipeline's input: `photo`'s bytes with these files and values.
    ///
    /// # Errors
    /// An unreadable file, or a depth scale or intrinsics that do not parse.
    pub fn read(&self, photo: &std::path::Path) -> anyhow::Result<crate::pipeline::PipelineInput> {
        use anyhow::Context;
        let read = |p: &std::path::Path| std::fs::read(p).with_context(|| format!("reading {}", p.display()));
        Ok(crate::pipeline::PipelineInput {
            photo: read(photo)?,
            depth: self.depth.as_deref().map(read).transpose()?,
            depth_scale: self.depth_scale.as_deref().map(crate::input::parse_depth_scale).transpose()?,
            intrinsics: self.intrinsics.as_deref().map(crate::input::parse_intrinsics).transpose()?,
            known_length: self.known_length.as_deref().map(crate::input::parse_known_length).transpose()?,
        })
    }
}

/// The layout schedule (default: the paper's, Sec. 4.1).
#[derive(Debug, Clone, Copy, Default, clap::Args)]
pub struct ScheduleArgs {
    /// Layout restarts per object (paper Sec. 4.1: 20). A relief mesh always uses one.
    #[arg(long)]
    pub layout_epochs: Option<usize>,
    /// Layout iterations per restart (paper Sec. 4.1: 2,000; the 2D term starts at 60 %).
    #[arg(long)]
    pub layout_iterations: Option<usize>,
}

/// Where the models and their configuration are.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct ModelArgs {
    /// Data folder (models, onnxruntime); default `ZEROSCENE_DATA_DIR` or `<workspace>/.data`.
    #[arg(long)]
    pub data_dir: Option<PathBuf>,
    /// The models configuration (TOML); default: the embedded roles.
    #[arg(long)]
    pub models: Option<PathBuf>,
}

impl ModelArgs {
    pub fn data_dir(&self) -> PathBuf {
        self.data_dir.clone().unwrap_or_else(super::default_data_dir)
    }

    /// Every role, built from the configuration.
    ///
    /// # Errors
    /// As [`super::load_models`].
    pub fn load(&self) -> anyhow::Result<Models> {
        super::load_models(self.models.as_deref(), &self.data_dir())
    }
}
