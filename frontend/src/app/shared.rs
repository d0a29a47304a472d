//! What the page's parts share: the job's state and stage rows, the instance-editing mode and
//! small input helpers (the parts and `mod.rs` use these; this module uses neither).

use leptos::html;
use leptos::prelude::*;

use crate::dom;

/// Progress of one pipeline stage as the server reported it.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct StageRow {
    pub(super) stage: String,
    pub(super) message: String,
    pub(super) implementation: Option<String>,
}

/// The job being processed.
#[derive(Debug, Clone, PartialEq, Default)]
pub(super) struct Job {
    pub(super) id: Option<String>,
    /// `none`, `uploading`, `queued`, `running`, `loading`, `loaded`, `failed`, `cancelled`.
    pub(super) state: String,
    pub(super) fraction: f32,
    pub(super) stages: Vec<StageRow>,
    pub(super) error: Option<String>,
}

pub(super) fn set_scene_state(state: &str) {
    dom::set_body_attribute("data-scene-state", state);
}

pub(super) fn first_file(input: &NodeRef<html::Input>) -> Option<web_sys::File> {
    input.get().and_then(|i| i.files()).and_then(|f| f.get(0))
}

pub(super) fn text_value(input: &NodeRef<html::Input>) -> Option<String> {
    input.get().map(|i| i.value()).filter(|v| !v.trim().is_empty())
}

/// What a pointer on the photo does.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum InstanceMode {
    Off,
    /// Drag a box around a missed object.
    AddBox,
    /// Click one point per piece of the selected object.
    Split,
}
