//! The camera the chosen photo's lines give (issue 15), shown before upload: its straight
//! segments coloured by vanishing point, the horizon, and the focal length and gravity that
//! the server will use (or the fixed prior when the lines are not confident), computed here
//! with the same core code (`zeroscene_core::single_view`). "Manual field of view" sends
//! intrinsics from a vertical field of view instead; two clicks on the photo and a length in
//! metres send a known length (the metric scale without depth, instead of the assumed camera
//! height).

use leptos::prelude::*;
use wasm_bindgen_futures::JsFuture;
use zeroscene_core::geom::mesh::Rgba8Image;
use zeroscene_core::single_view::vanishing::{estimate_camera, CameraEstimateConfig};

use crate::dom;

/// What the preview draws and says about one photo.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct CameraView {
    pub(super) url: String,
    pub(super) width: u32,
    pub(super) height: u32,
    /// Segments `x0 y0 x1 y1` and the vanishing point each belongs to.
    pub(super) segments: Vec<([f32; 4], Option<usize>)>,
    pub(super) horizon: Option<[f32; 4]>,
    pub(super) focal_px: Option<f32>,
    pub(super) focal_confidence: f32,
    pub(super) focal_used: bool,
    pub(super) pitch_deg: Option<f32>,
    pub(super) roll_deg: Option<f32>,
    pub(super) gravity_confidence: f32,
    pub(super) gravity_used: bool,
}

/// Decodes the photo (with its EXIF orientation, as the server does) and estimates its camera.
pub(super) async fn camera_view(file: web_sys::File) -> Result<CameraView, String> {
    use image::ImageDecoder;
    let buf = JsFuture::from(file.array_buffer()).await.map_err(|_| "the photo cannot be read".to_owned())?;
    let bytes = js_sys::Uint8Array::new(&buf).to_vec();
    let reader = image::ImageReader::new(std::io::Cursor::new(&bytes))
        .with_guessed_format()
        .map_err(|e| format!("not an image: {e}"))?;
    let mut decoder = reader.into_decoder().map_err(|e| format!("not an image: {e}"))?;
    let orientation = decoder.orientation().unwrap_or(image::metadata::Orientation::NoTransforms);
    let mut img = image::DynamicImage::from_decoder(decoder).map_err(|e| format!("not an image: {e}"))?;
    img.apply_orientation(orientation);
    let img = img.to_rgba8();
    let (width, height) = img.dimensions();
    let photo = Rgba8Image { width, height, pixels: img.pixels().map(|p| p.0).collect() };
    let config = CameraEstimateConfig::default();
    let est = estimate_camera(&photo, None, &config);
    let mut owner = vec![None; est.segments.len()];
    for (k, v) in est.vanishing_points.iter().enumerate() {
        for &i in &v.inliers {
            owner[i] = Some(k);
        }
    }
    let url = web_sys::Url::create_object_url_with_blob(&file).map_err(|_| "no object URL".to_owned())?;
    Ok(CameraView {
        url,
        width,
        height,
        segments: est.segments.iter().zip(owner).map(|(s, o)| ([s.p0.x, s.p0.y, s.p1.x, s.p1.y], o)).collect(),
        horizon: est.horizon_in_image().map(|(a, b)| [a.x, a.y, b.x, b.y]),
        focal_px: est.focal_px,
        focal_confidence: est.focal_confidence,
        focal_used: est.confident_focal(&config).is_some(),
        pitch_deg: est.pitch_down_deg,
        roll_deg: est.roll_deg,
        gravity_confidence: est.gravity_confidence,
        gravity_used: est.confident_up(&config).is_some(),
    })
}

/// Intrinsics `fx,fy,cx,cy` of a vertical field of view on a `w` x `h` photo.
pub(super) fn fov_intrinsics(fov_y_deg: f64, w: u32, h: u32) -> Option<String> {
    if !(fov_y_deg > 1.0 && fov_y_deg < 179.0) || w == 0 || h == 0 {
        return None;
    }
    let f = 0.5 * f64::from(h) / (0.5 * fov_y_deg).to_radians().tan();
    Some(format!("{f:.2},{f:.2},{:.2},{:.2}", 0.5 * f64::from(w), 0.5 * f64::from(h)))
}

/// Publishes the preview's numbers as body attributes (the browser tests read them).
pub(super) fn publish(view: &Result<CameraView, String>) {
    match view {
        Ok(v) => {
            dom::set_body_attribute("data-camera-segments", &v.segments.len().to_string());
            dom::set_body_attribute("data-camera-focal", &v.focal_px.map_or("none".to_owned(), |f| format!("{f:.1}")));
            dom::set_body_attribute("data-camera-focal-used", if v.focal_used { "1" } else { "0" });
            dom::set_body_attribute("data-camera-pitch", &v.pitch_deg.map_or("none".to_owned(), |p| format!("{p:.2}")));
            dom::set_body_attribute("data-camera-gravity-used", if v.gravity_used { "1" } else { "0" });
            dom::set_body_attribute("data-camera-horizon", if v.horizon.is_some() { "1" } else { "0" });
        }
        Err(e) => dom::set_body_attribute("data-camera-segments", &format!("error: {e}")),
    }
}

const COLOURS: [&str; 6] = ["#ff4d4d", "#4dff6a", "#5c8cff", "#ffd84d", "#ff4dff", "#4dffff"];

/// The photo with its segments and horizon, and what the server will use.
#[component]
pub(super) fn CameraPreview(
    /// The chosen photo's camera (None until a photo is chosen).
    view: ReadSignal<Option<Result<CameraView, String>>>,
    /// The known length's end points (photo pixels); a third click starts again.
    points: RwSignal<Vec<[f32; 2]>>,
) -> impl IntoView {
    move || match view.get() {
        None => view! { <p class="camera-note">"Choose a photo to see its camera."</p> }.into_any(),
        Some(Err(e)) => view! { <p class="camera-note" id="camera-error">{e}</p> }.into_any(),
        Some(Ok(v)) => {
            let box_ = format!("0 0 {} {}", v.width, v.height);
            let stroke = (v.width.max(v.height) as f32 / 300.0).max(1.0).to_string();
            let lines = v
                .segments
                .iter()
                .map(|(s, o)| {
                    let colour = o.map_or("#9aa0ad", |k| COLOURS[k % COLOURS.len()]);
                    view! { <line x1=s[0] y1=s[1] x2=s[2] y2=s[3] stroke=colour stroke-width=stroke.clone() /> }
                })
                .collect_view();
            let horizon = v.horizon.map(|h| {
                view! { <line id="camera-horizon" x1=h[0] y1=h[1] x2=h[2] y2=h[3] stroke="#ffffff" stroke-width=stroke.clone() stroke-dasharray="8 4" /> }
            });
            let focal = match (v.focal_px, v.focal_used) {
                (Some(f), true) => format!("focal {f:.0} px from the lines (confidence {:.2})", v.focal_confidence),
                (Some(f), false) => format!(
                    "focal not determined by the lines ({f:.0} px at confidence {:.2}): EXIF or 60° field of view",
                    v.focal_confidence
                ),
                (None, _) => "focal: no orthogonal vanishing points; EXIF or 60° field of view".to_owned(),
            };
            let gravity = match (v.pitch_deg, v.roll_deg, v.gravity_used) {
                (Some(p), Some(r), true) => {
                    format!("gravity: pitch {p:.0}° down, roll {r:.0}° (confidence {:.2})", v.gravity_confidence)
                }
                _ => "gravity: assumed 30° pitch, level (the lines are not confident)".to_owned(),
            };
            let (w, h) = (v.width as f32, v.height as f32);
            let on_click = move |e: web_sys::MouseEvent| {
                use wasm_bindgen::JsCast;
                let Some(el) = e.current_target().and_then(|t| t.dyn_into::<web_sys::Element>().ok()) else { return };
                let r = el.get_bounding_client_rect();
                if r.width() <= 0.0 || r.height() <= 0.0 {
                    return;
                }
                let x = ((f64::from(e.client_x()) - r.left()) / r.width()) as f32 * w;
                let y = ((f64::from(e.client_y()) - r.top()) / r.height()) as f32 * h;
                points.update(|p| {
                    if p.len() >= 2 {
                        p.clear();
                    }
                    p.push([x.clamp(0.0, w - 1.0), y.clamp(0.0, h - 1.0)]);
                });
                dom::set_body_attribute("data-known-points", &points.get_untracked().len().to_string());
            };
            let radius = (v.width.max(v.height) as f32 / 120.0).max(2.0);
            let marks = move || {
                let p = points.get();
                let dots = p
                    .iter()
                    .map(|q| view! { <circle class="known-point" cx=q[0] cy=q[1] r=radius fill="#ffcc00" /> })
                    .collect_view();
                let seg = (p.len() == 2).then(|| {
                    view! { <line id="known-line" x1=p[0][0] y1=p[0][1] x2=p[1][0] y2=p[1][1] stroke="#ffcc00" stroke-width=radius * 0.6 /> }
                });
                view! { {dots}{seg} }
            };
            view! {
                <figure id="camera-preview">
                    <div class="camera-photo">
                        <img src=v.url.clone() alt="chosen photo" />
                        <svg viewBox=box_ preserveAspectRatio="xMidYMid meet" on:click=on_click>{lines}{horizon}{marks}</svg>
                    </div>
                    <figcaption>
                        <span id="camera-focal">{focal}</span><br />
                        <span id="camera-gravity">{gravity}</span>
                    </figcaption>
                </figure>
            }
            .into_any()
        }
    }
}
