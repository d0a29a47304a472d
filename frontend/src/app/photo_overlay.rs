//! The overlay on the photo for instance edits: drag a box around a missed object, or click
//! one point per piece of the selected object.

use leptos::prelude::*;
use wasm_bindgen::JsCast;

use super::shared::{InstanceMode, Job};
use crate::edits::{self, EditProgress, EditRequest};
use crate::viewport::SceneInfo;

/// Photo pixel under a pointer event on the overlay (the photo is shown `contain`-fitted).
fn photo_xy(e: &web_sys::PointerEvent, (w, h): (u32, u32)) -> Option<[f64; 2]> {
    let el = e.current_target()?.dyn_into::<web_sys::Element>().ok()?;
    let r = el.get_bounding_client_rect();
    let (w, h) = (f64::from(w), f64::from(h));
    let scale = (r.width() / w).min(r.height() / h);
    if scale <= 0.0 {
        return None;
    }
    let (ox, oy) = ((r.width() - w * scale) / 2.0, (r.height() - h * scale) / 2.0);
    let x = (f64::from(e.client_x()) - r.left() - ox) / scale;
    let y = (f64::from(e.client_y()) - r.top() - oy) / scale;
    Some([x.clamp(0.0, w), y.clamp(0.0, h)])
}

/// Over the viewport while an instance mode is on: drag a box (add) or click points (split) on
/// the photo; shown in photo pixels (an SVG with the photo's view box, fitted like the photo).
#[component]
pub(super) fn PhotoEditOverlay(
    /// The viewport's scene state.
    info: ReadSignal<Option<SceneInfo>>,
    /// The current job (the scene's server id).
    job: ReadSignal<Job>,
    /// The edit job's progress.
    progress: RwSignal<EditProgress>,
    /// What the pointer does.
    mode: RwSignal<InstanceMode>,
) -> impl IntoView {
    let size = move || info.get().and_then(|i| i.photo_size);
    let drag = RwSignal::new(None::<([f64; 2], [f64; 2])>);
    let points = RwSignal::new(Vec::<[f64; 2]>::new());
    // Leaving the mode forgets half-made input.
    Effect::new(move |_| {
        if mode.get() == InstanceMode::Off {
            drag.set(None);
            points.set(Vec::new());
        }
    });
    let down = move |e: web_sys::PointerEvent| {
        let Some(p) = size().and_then(|s| photo_xy(&e, s)) else { return };
        match mode.get_untracked() {
            InstanceMode::AddBox => drag.set(Some((p, p))),
            InstanceMode::Split => points.update(|v| v.push(p)),
            InstanceMode::Off => {}
        }
    };
    let moved = move |e: web_sys::PointerEvent| {
        if let (Some((a, _)), Some(p)) = (drag.get_untracked(), size().and_then(|s| photo_xy(&e, s))) {
            drag.set(Some((a, p)));
        }
    };
    let up = move |e: web_sys::PointerEvent| {
        let Some((a, _)) = drag.get_untracked() else { return };
        let b = size().and_then(|s| photo_xy(&e, s)).unwrap_or(a);
        drag.set(None);
        let r = [a[0].min(b[0]), a[1].min(b[1]), a[0].max(b[0]), a[1].max(b[1])];
        if r[2] - r[0] < 4.0 || r[3] - r[1] < 4.0 {
            return;
        }
        let Some(id) = job.get_untracked().id else { return };
        mode.set(InstanceMode::Off);
        wasm_bindgen_futures::spawn_local(edits::run_edit(id, EditRequest::AddBox(r.map(f64::round)), progress));
    };
    let apply_split = move |_| {
        let (Some(id), Some(object)) = (job.get_untracked().id, info.get_untracked().and_then(|i| i.selected)) else {
            return;
        };
        let pts = points.get_untracked();
        mode.set(InstanceMode::Off);
        wasm_bindgen_futures::spawn_local(edits::run_edit(
            id,
            EditRequest::Split { object, points: pts.iter().map(|p| p.map(f64::round)).collect() },
            progress,
        ));
    };
    let view_box = move || size().map(|(w, h)| format!("0 0 {w} {h}")).unwrap_or_default();
    let marks = move || points.get().into_iter().enumerate().collect::<Vec<(usize, [f64; 2])>>();
    view! {
        <Show when=move || mode.get() != InstanceMode::Off && size().is_some()>
            <div id="edit-overlay" class="edit-overlay" data-mode=move || if mode.get() == InstanceMode::AddBox { "add" } else { "split" }
                on:pointerdown=down on:pointermove=moved on:pointerup=up>
                <svg class="edit-marks" viewBox=view_box preserveAspectRatio="xMidYMid meet">
                    {move || drag.get().map(|(a, b)| view! {
                        <rect x=a[0].min(b[0]) y=a[1].min(b[1]) width=(a[0] - b[0]).abs() height=(a[1] - b[1]).abs() class="edit-box" />
                    })}
                    <For each=marks key=|(i, _)| *i let:pt>
                        <circle cx=pt.1[0] cy=pt.1[1] r="6" class="edit-point" />
                    </For>
                </svg>
                <div class="edit-hint" on:pointerdown=|e: web_sys::PointerEvent| e.stop_propagation()>
                    {move || if mode.get() == InstanceMode::AddBox {
                        "Drag a box around the missed object on the photo".to_owned()
                    } else {
                        format!("Click one point on each piece of the selected object ({} so far)", points.get().len())
                    }}
                    <Show when=move || mode.get() == InstanceMode::Split>
                        <button type="button" id="apply-split" disabled=move || points.get().len() < 2 on:click=apply_split>"Split"</button>
                    </Show>
                    <button type="button" id="cancel-instance-mode" on:click=move |_| mode.set(InstanceMode::Off)>"Cancel"</button>
                </div>
            </div>
        </Show>
    }
}
