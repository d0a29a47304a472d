//! The UI's listeners: the scene-change callback (selection, edits, visibility, with the body
//! attributes the tests read) and the edit callback.

use std::cell::RefCell;
use std::rc::Rc;

use super::state::Viewport;
use super::types::{SceneEdit, SceneInfo};
use crate::dom;

/// A registered callback (the UI's), told about each `T`.
type Listener<T> = RefCell<Option<Rc<dyn Fn(T)>>>;

thread_local! {
    static LISTENER: Listener<SceneInfo> = const { RefCell::new(None) };
    static EDIT_LISTENER: Listener<SceneEdit> = const { RefCell::new(None) };
}

/// Registers the callback told about each edit of the user (see [`SceneEdit`]).
pub fn on_edit(f: impl Fn(SceneEdit) + 'static) {
    EDIT_LISTENER.with(|l| *l.borrow_mut() = Some(Rc::new(f)));
}

/// Tells the edit listener (call with no viewport borrow held).
pub(super) fn emit_edits(edits: Vec<SceneEdit>) {
    if edits.is_empty() {
        return;
    }
    if let Some(f) = EDIT_LISTENER.with(|l| l.borrow().clone()) {
        for e in edits {
            f(e);
        }
    }
}

/// Registers the UI's callback for scene changes (selection, edits, visibility).
pub fn on_scene_change(f: impl Fn(SceneInfo) + 'static) {
    LISTENER.with(|l| *l.borrow_mut() = Some(Rc::new(f)));
}

pub(super) fn notify(v: &Viewport) {
    let Some(loaded) = &v.loaded else { return };
    let info = loaded.info();
    dom::set_body_attribute("data-asset-count", &info.assets.len().to_string());
    dom::set_body_attribute("data-selected-asset", info.selected.as_deref().unwrap_or(""));
    let pose = info
        .selected
        .as_ref()
        .and_then(|id| loaded.edit.scene.assets.iter().find(|a| &a.id == id))
        .map(|a| {
            let p = a.camera_from_object;
            let (x, y, z, w) = (p.rotation.x, p.rotation.y, p.rotation.z, p.rotation.w);
            format!("{},{},{},{x},{y},{z},{w},{}", p.translation.x, p.translation.y, p.translation.z, p.scale)
        })
        .unwrap_or_default();
    dom::set_body_attribute("data-selected-pose", &pose);
    dom::set_body_attribute("data-gizmo-mode", info.mode.name());
    dom::set_body_attribute("data-camera-view", if info.camera_view { "1" } else { "0" });
    if let Some(f) = LISTENER.with(|l| l.borrow().clone()) {
        f(info);
    }
}
