//! Small DOM helpers: the state attributes on `<body>` and URL switches.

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
