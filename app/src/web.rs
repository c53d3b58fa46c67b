//! The browser build: the viewer on the page's `<canvas id="hpano_canvas">` (eframe's web runner, WebGL2),
//! the sample walk fetched beside the page, files picked with File > Open or dropped on the page, and
//! downloads instead of files written beside the recording. The page is `web/index.html`; `scripts/web`
//! builds it, `hpano serve` serves it.
//!
//! For the browser test (`scripts/web_test.py`) and whoever watches the page, `<body>` carries
//! `data-first-frame-ms` (milliseconds from navigation start to the first drawn frame of a recording),
//! `data-fetched-ms` (to the end of fetching the first recording),
//! `data-recording` and `data-frame` (the recording and frame on screen), `data-panorama-rect` (`x,y,w,h` in CSS pixels of the panorama
//! panel), `data-longest-task-ms` and `data-longest-task` (the longest piece of background work run
//! between two frames, and what it was).

use std::cell::RefCell;

use wasm_bindgen::JsCast as _;
use wasm_bindgen::prelude::*;
use wasm_bindgen_futures::JsFuture;

use crate::view::loader::Source;
use crate::view::{Startup, ViewerApp};

/// The recording the page opens first, fetched relative to the page (`scripts/web` copies the sample walk
/// there); `?file=URL` picks another.
const SAMPLE_WALK: &str = "walk_clean.mcap";

/// The largest file the page reads: wasm32 has 4 GiB of memory, and the file is held whole (a copy in
/// JavaScript while it is handed over).
const MAX_FILE_BYTES: f64 = 1.5e9;

thread_local! {
    /// Recordings that arrived (fetched, picked) and wait for the app's next frame.
    static ARRIVED: RefCell<Vec<Source>> = const { RefCell::new(Vec::new()) };
    /// The app's context, to wake it when a recording arrives.
    static CONTEXT: RefCell<Option<egui::Context>> = const { RefCell::new(None) };
    /// The last frame reported on `<body>`.
    static REPORTED: RefCell<Option<(String, usize, Option<egui::Rect>)>> = const { RefCell::new(None) };
}

/// What went wrong talking to the browser.
#[derive(Debug)]
pub enum WebError {
    /// A browser API threw; its message.
    Js { message: String },
    /// The server answered with an HTTP error.
    Http { status: u16, status_text: String },
    /// The page lacks what the call needs.
    Missing { what: &'static str },
}

impl std::fmt::Display for WebError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            WebError::Js { message } => f.write_str(message),
            WebError::Http { status, status_text } => write!(f, "HTTP {status} {status_text}"),
            WebError::Missing { what } => write!(f, "no {what}"),
        }
    }
}

impl std::error::Error for WebError {}

fn document() -> Option<web_sys::Document> {
    web_sys::window()?.document()
}

/// Shows `text` in the page's status line (above the canvas), or hides the line when empty.
fn status(text: &str) {
    if let Some(element) = document().and_then(|d| d.get_element_by_id("status")) {
        element.set_text_content(Some(text));
        let _ = element.set_attribute("style", if text.is_empty() { "display:none" } else { "" });
    }
}

fn arrive(source: Source) {
    ARRIVED.with(|arrived| arrived.borrow_mut().push(source));
    CONTEXT.with(|ctx| {
        if let Some(ctx) = &*ctx.borrow() {
            ctx.request_repaint();
        }
    });
}

/// The recordings that arrived since the last call.
pub fn take_opened() -> Vec<Source> {
    ARRIVED.with(|arrived| std::mem::take(&mut *arrived.borrow_mut()))
}

/// Starts the viewer on the page's canvas and fetches the first recording.
pub fn start() {
    std::panic::set_hook(Box::new(|info| {
        web_sys::console::error_1(&format!("hpano: {info}").into());
        status(&format!("hpano stopped: {info}"));
    }));
    let Some(canvas) = document()
        .and_then(|d| d.get_element_by_id("hpano_canvas"))
        .and_then(|e| e.dyn_into::<web_sys::HtmlCanvasElement>().ok())
    else {
        web_sys::console::error_1(&"hpano: the page has no <canvas id=\"hpano_canvas\">".into());
        return;
    };
    let startup = Startup { cache_bytes: 512 << 20, workers: 1, ..Default::default() };
    wasm_bindgen_futures::spawn_local(async move {
        let started = eframe::WebRunner::new()
            .start(
                canvas,
                // As natively (see `view::run`): the panorama's own pixels, no dithering noise.
                eframe::WebOptions { dithering: false, ..Default::default() },
                Box::new(move |cc| {
                    CONTEXT.with(|ctx| *ctx.borrow_mut() = Some(cc.egui_ctx.clone()));
                    Ok(Box::new(ViewerApp::new(cc, startup)))
                }),
            )
            .await;
        if let Err(err) = started {
            status(&format!("the viewer could not start (WebGL2 needed): {err:?}"));
            return;
        }
        let url = query_file().unwrap_or_else(|| SAMPLE_WALK.to_owned());
        status(&format!("downloading {url}…"));
        match fetch(&url).await {
            Ok(bytes) => {
                status(&format!("opening {url} ({:.1} MB)…", bytes.len() as f64 / 1e6));
                if let Some(body) = document().and_then(|d| d.body()) {
                    let now = web_sys::window().and_then(|w| w.performance()).map_or(0.0, |p| p.now());
                    let _ = body.set_attribute("data-fetched-ms", &format!("{now:.0}"));
                }
                let name = url.rsplit('/').next().unwrap_or(&url).to_owned();
                arrive(Source::Bytes { name, bytes });
            }
            Err(err) => status(&format!("{url}: {err} (File > Open or drop an .mcap on the page)")),
        }
    });
}

/// `?file=URL` of the page's address.
fn query_file() -> Option<String> {
    let search = web_sys::window()?.location().search().ok()?;
    let params = web_sys::UrlSearchParams::new_with_str(&search).ok()?;
    params.get("file").filter(|f| !f.is_empty())
}

async fn fetch(url: &str) -> Result<Vec<u8>, WebError> {
    let window = web_sys::window().ok_or(WebError::Missing { what: "window" })?;
    let response = JsFuture::from(window.fetch_with_str(url)).await.map_err(js_error)?;
    let response: web_sys::Response = response.dyn_into().map_err(js_error)?;
    if !response.ok() {
        return Err(WebError::Http { status: response.status(), status_text: response.status_text() });
    }
    let buffer = JsFuture::from(response.array_buffer().map_err(js_error)?).await.map_err(js_error)?;
    Ok(js_sys::Uint8Array::new(&buffer).to_vec())
}

fn js_error(value: JsValue) -> WebError {
    WebError::Js { message: value.as_string().unwrap_or_else(|| format!("{value:?}")) }
}

/// File > Open: the browser's file picker; the chosen file's bytes are opened.
pub fn pick_file() {
    let Some(document) = document() else { return };
    let Some(input) =
        document.create_element("input").ok().and_then(|e| e.dyn_into::<web_sys::HtmlInputElement>().ok())
    else {
        return;
    };
    input.set_type("file");
    input.set_accept(".mcap");
    let picked = input.clone();
    let on_change = Closure::once_into_js(move || {
        let Some(file) = picked.files().and_then(|files| files.get(0)) else { return };
        let name = file.name();
        if file.size() > MAX_FILE_BYTES {
            status(&format!(
                "{name} is {:.1} GB: the browser build holds a recording in memory, up to {:.1} GB; \
                 open it in the desktop app (hpano view)",
                file.size() / 1e9,
                MAX_FILE_BYTES / 1e9
            ));
            return;
        }
        status(&format!("reading {name}…"));
        wasm_bindgen_futures::spawn_local(async move {
            match JsFuture::from(file.array_buffer()).await {
                Ok(buffer) => {
                    arrive(Source::Bytes { name, bytes: js_sys::Uint8Array::new(&buffer).to_vec() })
                }
                Err(err) => status(&format!("{name}: {}", js_error(err))),
            }
        });
    });
    input.set_onchange(Some(on_change.unchecked_ref()));
    input.click();
}

/// A file dropped on the page: read asynchronously (browsers read files only so), then opened.
pub fn read_dropped(file: egui::DroppedFileHandle) {
    let name = file.path().to_string_lossy().into_owned();
    status(&format!("reading {name}…"));
    wasm_bindgen_futures::spawn_local(async move {
        match file.bytes_async().await {
            Ok(bytes) => arrive(Source::Bytes { name, bytes }),
            Err(err) => status(&format!("{name}: {err}")),
        }
    });
}

/// Offers `bytes` as a download named `name`.
pub fn download(name: &str, bytes: &[u8], mime: &str) -> Result<(), WebError> {
    let document = document().ok_or(WebError::Missing { what: "document" })?;
    let parts = js_sys::Array::of1(&js_sys::Uint8Array::from(bytes));
    let options = web_sys::BlobPropertyBag::new();
    options.set_type(mime);
    let blob = web_sys::Blob::new_with_u8_array_sequence_and_options(&parts, &options).map_err(js_error)?;
    let url = web_sys::Url::create_object_url_with_blob(&blob).map_err(js_error)?;
    let anchor: web_sys::HtmlAnchorElement = document
        .create_element("a")
        .map_err(js_error)?
        .dyn_into()
        .map_err(|_| WebError::Missing { what: "<a> element" })?;
    anchor.set_href(&url);
    anchor.set_download(name);
    anchor.click();
    web_sys::Url::revoke_object_url(&url).map_err(js_error)
}

/// Reports the frame on screen on `<body>` (once per change); the first one hides the status line and
/// records the time from navigation start.
pub fn frame_shown(recording: &str, index: usize, panorama: Option<egui::Rect>) {
    if let Some(body) = document().and_then(|d| d.body()) {
        let (ms, what) = crate::view::loader::longest_task();
        let longest = format!("{ms:.0}");
        if body.get_attribute("data-longest-task-ms").as_deref() != Some(longest.as_str()) {
            let _ = body.set_attribute("data-longest-task-ms", &longest);
            let _ = body.set_attribute("data-longest-task", what);
        }
    }
    let report = Some((recording.to_owned(), index, panorama));
    if REPORTED.with(|r| *r.borrow() == report) {
        return;
    }
    let first = REPORTED.with(|r| r.replace(report).is_none());
    let Some(body) = document().and_then(|d| d.body()) else { return };
    if first {
        status("");
        let now = web_sys::window().and_then(|w| w.performance()).map_or(0.0, |p| p.now());
        let _ = body.set_attribute("data-first-frame-ms", &format!("{now:.0}"));
        web_sys::console::log_1(
            &format!("hpano: first frame drawn {now:.0} ms after navigation start").into(),
        );
    }
    let _ = body.set_attribute("data-recording", recording);
    let _ = body.set_attribute("data-frame", &index.to_string());
    if let Some(rect) = panorama {
        let rect = format!("{:.0},{:.0},{:.0},{:.0}", rect.min.x, rect.min.y, rect.width(), rect.height());
        let _ = body.set_attribute("data-panorama-rect", &rect);
    }
}
