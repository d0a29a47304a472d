//! Small DOM helpers: the state attributes on `<body>`, URL switches, frames and the clock.

use wasm_bindgen::JsCast;

/// Sets `name="value"` on `<body>`; silently does nothing outside a document.
pub fn set_body_attribute(name: &str, value: &str) {
    if let Some(body) = web_sys::window().and_then(|w| w.document()).and_then(|d| d.body()) {
        // Setting a valid attribute name cannot fail; there is nothing to do if it did.
        let _ = body.set_attribute(name, value);
    }
}

/// Reads a query parameter of the page URL (`?name=value`).
pub fn query_param(name: &str) -> Option<String> {
    let search = web_sys::window()?.location().search().ok()?;
    web_sys::UrlSearchParams::new_with_str(&search).ok()?.get(name)
}

/// `true` when the query parameter is `1`, `true` or `yes`.
pub fn query_flag(name: &str) -> bool {
    query_param(name).is_some_and(|v| matches!(v.as_str(), "1" | "true" | "yes"))
}

/// Logs a line to the browser console.
pub fn log(message: &str) {
    web_sys::console::log_1(&message.into());
}

/// Resolves after `ms` milliseconds (a `setTimeout` promise; without a window, at once).
#[cfg(target_arch = "wasm32")]
pub async fn sleep_ms(ms: i32) {
    let promise = js_sys::Promise::new(&mut |resolve, _reject| {
        if let Some(w) = web_sys::window() {
            // Only fails without a window; then the promise resolves below.
            if w.set_timeout_with_callback_and_timeout_and_arguments_0(&resolve, ms).is_ok() {
                return;
            }
        }
        let _ = resolve.call0(&wasm_bindgen::JsValue::NULL);
    });
    // A timeout promise does not reject.
    let _ = wasm_bindgen_futures::JsFuture::from(promise).await;
}

/// Resolves on the next animation frame.
pub async fn next_frame() {
    let promise = js_sys::Promise::new(&mut |resolve, _reject| {
        if let Some(w) = web_sys::window() {
            // Without a window there is no frame to wait for; the promise then never resolves,
            // which cannot happen in a page.
            let _ = w.request_animation_frame(&resolve);
        }
    });
    // A requestAnimationFrame promise does not reject.
    let _ = wasm_bindgen_futures::JsFuture::from(promise).await;
}

/// Milliseconds since the page's time origin.
pub fn now_ms() -> f64 {
    web_sys::window()
        .and_then(|w| js_sys::Reflect::get(&w, &wasm_bindgen::JsValue::from_str("performance")).ok())
        .and_then(|p| js_sys::Reflect::get(&p, &wasm_bindgen::JsValue::from_str("now")).ok().map(|f| (p, f)))
        .and_then(|(p, f)| f.dyn_ref::<js_sys::Function>().and_then(|f| f.call0(&p).ok()))
        .and_then(|v| v.as_f64())
        .unwrap_or_else(js_sys::Date::now)
}
