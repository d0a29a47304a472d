//! The app's components. They hold UI state only and talk to the GPU through [`crate::viewport`].

use leptos::html;
use leptos::prelude::*;

use crate::dom;
use crate::viewport::{self, ViewportOptions, ViewportStatus};

/// The page: title bar with the controls hint, the 3D viewport and its status line.
#[component]
pub fn App() -> impl IntoView {
    let canvas_ref = NodeRef::<html::Canvas>::new();
    let (status, set_status) = signal(ViewportStatus::Loading);
    dom::set_body_attribute("data-app-state", ViewportStatus::Loading.key());
    canvas_ref.on_load(move |canvas| {
        viewport::start(canvas, ViewportOptions::from_url(), move |s: ViewportStatus| {
            dom::set_body_attribute("data-app-state", s.key());
            set_status.set(s);
        });
    });
    let unavailable = move || matches!(status.get(), ViewportStatus::NoWebGpu(_) | ViewportStatus::Error(_));
    view! {
        <main class="app">
            <header class="bar">
                <h1>"ZeroScene"</h1>
                <span class="hint">"drag: orbit · wheel: zoom · shift-drag or right-drag: pan"</span>
                <StatusMessage status=status />
            </header>
            <div class="viewport-wrap">
                <canvas
                    id="viewport"
                    node_ref=canvas_ref
                    class=move || if unavailable() { "viewport hidden" } else { "viewport" }
                ></canvas>
            </div>
        </main>
    }
}

/// The viewport's status line; a prominent panel when WebGPU is missing or failed.
#[component]
fn StatusMessage(
    /// What the viewport reports.
    status: ReadSignal<ViewportStatus>,
) -> impl IntoView {
    let class = move || match status.get() {
        ViewportStatus::NoWebGpu(_) | ViewportStatus::Error(_) => "status status-problem",
        ViewportStatus::Loading => "status status-loading",
        ViewportStatus::Ready { .. } => "status status-ready",
    };
    view! {
        <div id="status-message" class=class role="status" data-state=move || status.get().key()>
            {move || status.get().message()}
        </div>
    }
}
