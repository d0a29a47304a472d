//! Every WGSL file in `shaders/` is registered in `zeroscene_gpu::shaders` and validates with
//! naga; the uniform structs' WGSL sizes equal their `#[repr(C)]` twins; vertex inputs match
//! the Rust vertex buffer layouts.

#![allow(clippy::expect_used, clippy::unwrap_used)] // test code: a failed expectation is the failure report

use std::collections::BTreeSet;
use std::path::PathBuf;

use zeroscene_gpu::gpu_types::{CameraUniform, InstanceRaw, MaterialUniform, Vertex, TANGENT_LAYOUT};
use zeroscene_gpu::shaders::{self, ShaderEntry};

fn shaders_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shaders")
}

fn validate(entry: &ShaderEntry) -> naga::Module {
    let source = entry.composed();
    let module = naga::front::wgsl::parse_str(&source)
        .unwrap_or_else(|e| panic!("{}: {}", entry.file_name, e.emit_to_string(&source)));
    naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::default())
        .validate(&module)
        .unwrap_or_else(|e| panic!("{}: {}", entry.file_name, e.emit_to_string(&source)));
    module
}

#[test]
fn directory_and_registry_list_the_same_files() {
    let on_disk: BTreeSet<String> = std::fs::read_dir(shaders_dir())
        .expect("shaders/ is readable")
        .map(|e| e.expect("dir entry").file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".wgsl"))
        .collect();
    let registered: BTreeSet<String> = shaders::ALL.iter().map(|e| e.file_name.to_owned()).collect();
    assert_eq!(on_disk, registered, "shaders/ and shaders::ALL differ");
    // The embedded text is the file's current text.
    for entry in shaders::ALL {
        let text = std::fs::read_to_string(shaders_dir().join(entry.file_name)).expect("shader readable");
        assert_eq!(text, entry.source, "{} is stale in the registry", entry.file_name);
    }
}

#[test]
fn every_file_in_the_directory_validates() {
    for dir_entry in std::fs::read_dir(shaders_dir()).expect("shaders/ is readable") {
        let path = dir_entry.expect("dir entry").path();
        if path.extension().is_some_and(|e| e == "wgsl") {
            let name = path.file_name().expect("file name").to_string_lossy().into_owned();
            let entry = shaders::ALL
                .iter()
                .find(|e| e.file_name == name)
                .unwrap_or_else(|| panic!("{name} is not in the registry"));
            validate(entry);
        }
    }
}

#[test]
fn every_registered_shader_validates_and_pipelines_have_vs_main_fs_main() {
    for entry in shaders::ALL {
        let module = validate(entry);
        let names: BTreeSet<&str> = module.entry_points.iter().map(|e| e.name.as_str()).collect();
        if entry.is_pipeline {
            // A render pipeline (vs_main + fs_main), or compute kernels only (cs_* entries).
            let render = names.contains(shaders::VERTEX_ENTRY) && names.contains(shaders::FRAGMENT_ENTRY);
            let compute_only = !names.is_empty() && names.iter().all(|n| n.starts_with("cs_"));
            assert!(render || compute_only, "{}: {names:?}", entry.file_name);
        } else {
            assert!(names.is_empty(), "{} should hold only shared declarations", entry.file_name);
        }
    }
}

#[test]
fn uniform_struct_sizes_match_rust_twins() {
    let module = validate(&shaders::COMMON);
    let mut layouter = naga::proc::Layouter::default();
    layouter.update(module.to_ctx()).expect("layout");
    let size_of = |name: &str| {
        let (handle, _) = module
            .types
            .iter()
            .find(|(_, t)| t.name.as_deref() == Some(name))
            .unwrap_or_else(|| panic!("no struct {name}"));
        layouter[handle].size as usize
    };
    assert_eq!(size_of("Camera"), std::mem::size_of::<CameraUniform>());
    assert_eq!(size_of("Material"), std::mem::size_of::<MaterialUniform>());
}

#[test]
fn mesh_vertex_inputs_match_buffer_layouts() {
    let module = validate(&shaders::MESH);
    let vs = module.entry_points.iter().find(|e| e.name == shaders::VERTEX_ENTRY).expect("vs_main");
    let mut wgsl_inputs = Vec::new();
    for arg in &vs.function.arguments {
        if let naga::TypeInner::Struct { members, .. } = &module.types[arg.ty].inner {
            for m in members {
                if let Some(naga::Binding::Location { location, .. }) = m.binding {
                    let components = match module.types[m.ty].inner {
                        naga::TypeInner::Vector { size, scalar } => {
                            assert_eq!(scalar, naga::Scalar::F32);
                            size as u64
                        }
                        ref other => panic!("unexpected vertex input type {other:?}"),
                    };
                    wgsl_inputs.push((location, components));
                }
            }
        }
    }
    wgsl_inputs.sort_unstable();
    let mut rust_inputs: Vec<(u32, u64)> = Vertex::LAYOUT
        .attributes
        .iter()
        .chain(InstanceRaw::LAYOUT.attributes)
        .chain(TANGENT_LAYOUT.attributes)
        .map(|a| (a.shader_location, a.format.size() / 4))
        .collect();
    rust_inputs.sort_unstable();
    assert_eq!(wgsl_inputs, rust_inputs);
    // Attributes tile each buffer's stride exactly (no hidden padding).
    for layout in [Vertex::LAYOUT, InstanceRaw::LAYOUT, TANGENT_LAYOUT] {
        let total: u64 = layout.attributes.iter().map(|a| a.format.size()).sum();
        assert_eq!(total, layout.array_stride);
    }
}
