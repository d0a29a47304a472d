//! wgpu compute and rendering shared by the browser app and native code.
