//! The outliner: every asset of the scene with its visibility toggle; a click selects it.

use leptos::prelude::*;
use wasm_bindgen::JsCast;

use crate::viewport::{self, Command, SceneInfo};

/// Every asset of the scene: visibility toggles and selection.
#[component]
pub(super) fn Outliner(
    /// The viewport's scene state.
    info: ReadSignal<Option<SceneInfo>>,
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
                                </li>
                            }
                        }
                    </For>
                </ul>
            </section>
        </Show>
    }
}
