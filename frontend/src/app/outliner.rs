//! The outliner: every asset of the scene with its visibility toggle; a click selects it. Each
//! foreground object shows what it rests on (the document's physics section: "rests on
//! table_0", or "free"), with a select of the scene's planes, the other objects and "nothing":
//! a change settles that object with that support ([`crate::physics_panel::start_settle`]).

use std::collections::BTreeMap;

use leptos::prelude::*;
use wasm_bindgen::JsCast;
use zeroscene_api::pipeline::PhysicsDoc;

use crate::viewport::{self, AssetRow, Command, SceneInfo};

/// What `object` rests on in the physics section: `None` when the section does not list it,
/// `Some(None)` when it rests on nothing.
fn rests_on(physics: Option<&PhysicsDoc>, object: &str) -> Option<Option<String>> {
    physics?.objects.iter().find(|o| o.id == object).map(|o| o.rests_on.clone())
}

/// The "rests on" label and select of a foreground object's row.
fn rests_on_view(
    id: String,
    info: ReadSignal<Option<SceneInfo>>,
    physics: RwSignal<Option<PhysicsDoc>>,
) -> impl IntoView {
    let current = {
        let id = id.clone();
        move || physics.with(|p| rests_on(p.as_ref(), &id))
    };
    let name_of = move |support: &str| {
        info.with(|i| i.as_ref().and_then(|i| i.assets.iter().find(|a| a.id == support).map(|a| a.name.clone())))
            .unwrap_or_else(|| support.to_owned())
    };
    let label = {
        let current = current.clone();
        move || match current() {
            Some(Some(s)) => format!("rests on {}", name_of(&s)),
            Some(None) => "free".to_owned(),
            None => String::new(),
        }
    };
    let choices = {
        let id = id.clone();
        move || -> Vec<AssetRow> {
            let mut rows: Vec<AssetRow> =
                info.get().map(|i| i.assets.into_iter().filter(|a| a.id != id).collect()).unwrap_or_default();
            // Planes first, then the objects.
            rows.sort_by_key(|a| a.kind != "background");
            rows
        }
    };
    let support_value = {
        let current = current.clone();
        move || current().flatten().unwrap_or_default()
    };
    let object = id.clone();
    let on_change = move |e: web_sys::Event| {
        let value = e
            .target()
            .and_then(|t| t.dyn_into::<web_sys::HtmlSelectElement>().ok())
            .map(|s| s.value())
            .unwrap_or_default();
        let support = Some(value).filter(|v| !v.is_empty());
        crate::physics_panel::start_settle(Some(vec![object.clone()]), BTreeMap::from([(object.clone(), support)]));
    };
    let has_physics = {
        let current = current.clone();
        move || current().is_some()
    };
    view! {
        <Show when=has_physics.clone()>
            <span class="rests-on" data-rests-on=support_value.clone()>{label.clone()}</span>
            <select class="rests-on-select" title="what it rests on (changing it settles the object)" on:change=on_change.clone()>
                <option value="" selected={ let v = support_value.clone(); move || v().is_empty() }>"nothing"</option>
                {
                    let support_value = support_value.clone();
                    let choices = choices.clone();
                    move || choices().into_iter().map(|a| {
                        let value = a.id.clone();
                        let support_value = support_value.clone();
                        view! {
                            <option value=a.id.clone() selected=move || support_value() == value>{a.name.clone()}</option>
                        }
                    }).collect_view()
                }
            </select>
        </Show>
    }
}

/// Every asset of the scene: visibility toggles and selection.
#[component]
pub(super) fn Outliner(
    /// The viewport's scene state.
    info: ReadSignal<Option<SceneInfo>>,
    /// The document's physics section (what rests on what).
    physics: RwSignal<Option<PhysicsDoc>>,
) -> impl IntoView {
    let rows = move || info.get().map(|i| i.assets).unwrap_or_default();
    let selected = move || info.get().and_then(|i| i.selected);
    view! {
        <Show when=move || info.get().is_some()>
            <section class="section" id="outliner">
                <h2>"Assets (" {move || rows().len()} ")"</h2>
                <Show when=move || rows().is_empty()>
                    <p class="hint">"The pipeline produced no assets for this photo (see the stages above)."</p>
                </Show>
                <ul class="assets">
                    <For each=rows key=|r| (r.id.clone(), r.visible) let:row>
                        {
                            let id = row.id.clone();
                            let id_sel = row.id.clone();
                            let id_vis = row.id.clone();
                            let visible = row.visible;
                            view! {
                                <li
                                    data-asset=id.clone()
                                    class={
                                        let id = id.clone();
                                        move || if selected().as_deref() == Some(id.as_str()) { "asset selected" } else { "asset" }
                                    }
                                    data-selected=move || (selected().as_deref() == Some(id.as_str())).to_string()
                                >
                                    <input
                                        type="checkbox"
                                        title="visible"
                                        prop:checked=visible
                                        on:change=move |e| {
                                            let on = e.target().and_then(|t| t.dyn_into::<web_sys::HtmlInputElement>().ok()).is_some_and(|i| i.checked());
                                            viewport::command(Command::SetVisible(id_vis.clone(), on));
                                        }
                                    />
                                    <button type="button" class="asset-name" on:click=move |_| viewport::command(Command::Select(Some(id_sel.clone())))>
                                        {row.name.clone()}
                                    </button>
                                    <span class="kind">{row.kind}</span>
                                    {(row.kind == "foreground").then(|| rests_on_view(row.id.clone(), info, physics))}
                                </li>
                            }
                        }
                    </For>
                </ul>
            </section>
        </Show>
    }
}
