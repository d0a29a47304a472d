//! What each UI [`Command`] does to the viewport, and the [`SceneEdit`]s it reports.

use zeroscene_core::scene::edit;

use super::events::{emit_edits, notify};
use super::frame::request_frame;
use super::state::with_viewport;
use super::state::{frame_assets, Viewport};
use super::types::{Command, SceneEdit};
use crate::dom;

/// The [`SceneEdit`] that brings another copy of the scene to the state after `edit` was
/// applied (`undone = false`) or reverted (`true`).
fn scene_edit(edit: &edit::Edit, undone: bool) -> SceneEdit {
    match (edit, undone) {
        (edit::Edit::SetPose { id, after, .. }, false) => SceneEdit::Pose { id: id.clone(), pose: *after },
        (edit::Edit::SetPose { id, before, .. }, true) => SceneEdit::Pose { id: id.clone(), pose: *before },
        (edit::Edit::Delete { asset, .. }, false) => SceneEdit::Deleted { id: asset.id.clone() },
        (edit::Edit::Delete { asset, .. }, true) => SceneEdit::Restored { id: asset.id.clone() },
    }
}

pub(super) fn apply_command(v: &mut Viewport, c: Command) -> Vec<SceneEdit> {
    let mut edits = Vec::new();
    let Some(l) = v.loaded.as_mut() else { return edits };
    match c {
        Command::Select(id) => l.selected = id.filter(|id| l.meshes.contains_key(id)),
        Command::SetVisible(id, visible) => {
            if visible {
                l.hidden.remove(&id);
            } else {
                l.hidden.insert(id);
            }
        }
        Command::FrameSelected => {
            let selected = l.selected.clone();
            frame_assets(v, selected.as_deref());
        }
        Command::ToggleCameraView => l.camera_view = !l.camera_view && l.edit.scene.camera.is_some(),
        Command::SetMode(m) => l.mode = m,
        Command::SetAxis(a) => l.axis = a,
        Command::DeleteSelected => {
            if let Some(id) = l.selected.take() {
                match l.edit.delete(&id) {
                    Ok(()) => edits.push(SceneEdit::Deleted { id }),
                    Err(e) => dom::log(&format!("delete: {e}")),
                }
            }
        }
        Command::Undo => match l.edit.undo() {
            Ok(e) => edits.push(scene_edit(e, true)),
            Err(e) => dom::log(&e.to_string()),
        },
        Command::Redo => match l.edit.redo() {
            Ok(e) => edits.push(scene_edit(e, false)),
            Err(e) => dom::log(&e.to_string()),
        },
    }
    edits
}

/// Runs a UI command.
pub fn command(c: Command) {
    let edits = with_viewport(|shared| {
        let edits = {
            let mut v = shared.borrow_mut();
            let edits = apply_command(&mut v, c);
            notify(&v);
            edits
        };
        request_frame(shared);
        edits
    });
    emit_edits(edits.unwrap_or_default());
}
