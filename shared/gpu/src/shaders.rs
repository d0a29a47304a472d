//! The one registry of WGSL shaders. Every file in `shaders/` is embedded here with
//! `include_str!`; a test (`tests/naga_validate.rs`) checks that the directory and this registry
//! list the same files and that every composed shader validates with naga.
//!
//! WGSL has no `#include`: a pipeline shader is composed as `common.wgsl` followed by its own
//! file ([`ShaderEntry::composed`]).

/// One WGSL file of `shaders/`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ShaderEntry {
    /// File name inside `shaders/`.
    pub file_name: &'static str,
    /// The file's text.
    pub source: &'static str,
    /// `true` for a pipeline shader (a render pipeline with `vs_main`/`fs_main`, or compute kernels
    /// `cs_*` only; gets `common.wgsl` prepended);
    /// `false` for the common struct file.
    pub is_pipeline: bool,
}

impl ShaderEntry {
    /// The source handed to the driver: `common.wgsl` + this file for pipelines, the file alone
    /// otherwise.
    pub fn composed(&self) -> String {
        if self.is_pipeline {
            format!("{}\n{}", COMMON.source, self.source)
        } else {
            self.source.to_owned()
        }
    }
}

/// Shared structs (`Camera`, `Material`).
pub const COMMON: ShaderEntry =
    ShaderEntry { file_name: "common.wgsl", source: include_str!("../../../shaders/common.wgsl"), is_pipeline: false };

/// The lit mesh pipeline (Lambert + GGX, directional light + sky/ground environment light).
pub const MESH: ShaderEntry =
    ShaderEntry { file_name: "mesh.wgsl", source: include_str!("../../../shaders/mesh.wgsl"), is_pipeline: true };

/// Geometry-condition maps (paper Sec. 3.3): render pass `vs_main`/`fs_main` (position + depth,
/// normal, UV per pixel) and compute entry `cs_edges` (depth edges).
pub const CONDITION: ShaderEntry = ShaderEntry {
    file_name: "condition.wgsl",
    source: include_str!("../../../shaders/condition.wgsl"),
    is_pipeline: true,
};

/// Texture back-projection (paper Sec. 3.3): UV-atlas render pass `vs_main`/`fs_main` and the
/// per-texel gather, compute entry `cs_backproject`.
pub const BACKPROJECT: ShaderEntry = ShaderEntry {
    file_name: "backproject.wgsl",
    source: include_str!("../../../shaders/backproject.wgsl"),
    is_pipeline: true,
};

/// Layout optimisation (paper Sec. 3.1): compute entries `cs_transform`, `cs_nearest`,
/// `cs_reduce_step` (no render pipeline).
pub const LAYOUT_CHAMFER: ShaderEntry = ShaderEntry {
    file_name: "layout_chamfer.wgsl",
    source: include_str!("../../../shaders/layout_chamfer.wgsl"),
    is_pipeline: true,
};

/// Coloured lines of the viewer (grid, axes, gizmo axis): `vs_main`/`fs_main`.
pub const LINES: ShaderEntry =
    ShaderEntry { file_name: "lines.wgsl", source: include_str!("../../../shaders/lines.wgsl"), is_pipeline: true };

/// GPU picking (id buffer): `vs_main`/`fs_main` writing each instance's pick id to R32Uint.
pub const PICK: ShaderEntry =
    ShaderEntry { file_name: "pick.wgsl", source: include_str!("../../../shaders/pick.wgsl"), is_pipeline: true };

/// Contact metrics of the physics-aware correction (issue 16): compute entries `cs_pair_axes`,
/// `cs_pair_reduce`, `cs_support_lows`.
pub const PHYSICS_CONTACT: ShaderEntry = ShaderEntry {
    file_name: "physics_contact.wgsl",
    source: include_str!("../../../shaders/physics_contact.wgsl"),
    is_pipeline: true,
};

/// Every registered shader.
pub const ALL: &[ShaderEntry] = &[COMMON, MESH, CONDITION, BACKPROJECT, LAYOUT_CHAMFER, LINES, PICK, PHYSICS_CONTACT];

/// Vertex entry point used by every pipeline.
pub const VERTEX_ENTRY: &str = "vs_main";
/// Fragment entry point used by every pipeline.
pub const FRAGMENT_ENTRY: &str = "fs_main";

/// Creates the wgpu module for a pipeline shader.
pub fn create_module(device: &wgpu::Device, entry: &ShaderEntry) -> wgpu::ShaderModule {
    device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some(entry.file_name),
        source: wgpu::ShaderSource::Wgsl(entry.composed().into()),
    })
}
