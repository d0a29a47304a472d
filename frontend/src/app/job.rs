//! The job's workflow: upload the photo, follow the job's events, load the resulting scene (or
//! a scene GLB opened from disk) into the viewport.

use leptos::prelude::*;

use super::shared::{set_scene_state, Job, StageRow};
use crate::api::{self, Upload};
use crate::dom;
use crate::edits;
use crate::viewport;
use zeroscene_api::events::{JobEvent, StatusEvent};
use zeroscene_api::{JobStatus, Progress};

pub(super) async fn run_job(upload: Upload, set_job: WriteSignal<Job>) {
    edits::set_server_scene(None);
    crate::physics_panel::clear_document();
    dom::set_body_attribute("data-scene-error", "");
    set_scene_state("uploading");
    set_job.set(Job { state: "uploading".to_owned(), ..Default::default() });
    let id = match api::create_scene(&upload).await {
        Ok(id) => id,
        Err(e) => {
            fail(set_job, None, &e.to_string());
            return;
        }
    };
    dom::set_body_attribute("data-scene-id", &id);
    set_job.update(|j| {
        j.id = Some(id.clone());
        j.state = "queued".to_owned();
    });
    set_scene_state("queued");
    let id2 = id.clone();
    let opened = api::open_events(&id, move |event| match event {
        JobEvent::Progress(Progress { stage, fraction, message, implementation }) => set_job.update(|j| {
            let stage = stage.name().to_owned();
            j.fraction = fraction;
            match j.stages.iter_mut().find(|s| s.stage == stage) {
                Some(row) => {
                    row.message = message;
                    row.implementation = implementation.or(row.implementation.take());
                }
                None => j.stages.push(StageRow { stage, message, implementation }),
            }
        }),
        JobEvent::Status(StatusEvent { status: Some(status), error, code, .. }) => match status.as_str() {
            "done" => {
                set_job.update(|j| {
                    j.state = "loading".to_owned();
                    j.fraction = 1.0;
                });
                set_scene_state("loading");
                let id = id2.clone();
                wasm_bindgen_futures::spawn_local(async move { load_result(&id, set_job).await });
            }
            "failed" | "cancelled" => {
                let message = match (error, code) {
                    (Some(e), Some(c)) => format!("{e} ({c})"),
                    (Some(e), None) => e,
                    _ => status.as_str().to_owned(),
                };
                if status == JobStatus::Cancelled {
                    set_job.update(|j| {
                        j.state = "cancelled".to_owned();
                        j.error = Some(message);
                    });
                    set_scene_state("cancelled");
                } else {
                    fail(set_job, Some(id2.clone()), &message);
                }
            }
            other => {
                set_job.update(|j| j.state = other.to_owned());
                set_scene_state(other);
            }
        },
        JobEvent::Status(_) | JobEvent::Resumed(_) | JobEvent::Edit(_) => {}
    });
    if let Err(e) = opened {
        fail(set_job, Some(id), &e.to_string());
    }
}

fn fail(set_job: WriteSignal<Job>, id: Option<String>, message: &str) {
    dom::set_body_attribute("data-scene-error", message);
    set_scene_state("failed");
    set_job.update(|j| {
        j.state = "failed".to_owned();
        j.error = Some(message.to_owned());
        j.id = id.or(j.id.take());
    });
}

/// Opens a scene GLB written by ZeroScene (e.g. one downloaded earlier) without the server.
pub(super) async fn open_glb(file: web_sys::File, set_job: WriteSignal<Job>) {
    edits::set_server_scene(None);
    crate::physics_panel::clear_document();
    set_job.set(Job { state: "loading".to_owned(), ..Default::default() });
    set_scene_state("loading");
    let buffer = match wasm_bindgen_futures::JsFuture::from(file.array_buffer()).await {
        Ok(b) => b,
        Err(e) => return fail(set_job, None, &format!("reading {}: {e:?}", file.name())),
    };
    let bytes = js_sys::Uint8Array::new(&buffer).to_vec();
    let scene = match zeroscene_core::formats::gltf::import_scene_glb(&bytes) {
        Ok(s) => s,
        Err(e) => return fail(set_job, None, &format!("{} is not a ZeroScene GLB: {e}", file.name())),
    };
    match viewport::load_scene(scene) {
        Ok(_) => {
            set_job.update(|j| j.state = "loaded".to_owned());
            set_scene_state("loaded");
        }
        Err(e) => fail(set_job, None, &e),
    }
}

async fn load_result(id: &str, set_job: WriteSignal<Job>) {
    let scene = match edits::fetch_scene(id).await {
        Ok(s) => s,
        Err(e) => return fail(set_job, Some(id.to_owned()), &e),
    };
    match viewport::load_scene(scene) {
        Ok(problems) => {
            edits::set_server_scene(Some(id.to_owned()));
            for p in &problems {
                dom::log(&format!("asset not shown: {p}"));
            }
            crate::physics_panel::refresh_document(id).await;
            set_job.update(|j| j.state = "loaded".to_owned());
            set_scene_state("loaded");
        }
        Err(e) => fail(set_job, Some(id.to_owned()), &e),
    }
}
