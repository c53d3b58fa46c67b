//! `hpano view --screenshot PNG`: once the first frame is drawn and the recording scored, a PNG of the
//! window is saved and the window closes. Reads the app's state; changes nothing else.

use std::path::Path;

use super::ViewerApp;

/// Where the screenshot stands.
#[derive(Debug, Default)]
pub(super) enum ScreenshotState {
    #[default]
    Waiting,
    Requested,
    Saved(Result<(), image::ImageError>),
}

impl ViewerApp {
    pub(super) fn screenshot(&mut self, ctx: &egui::Context) {
        let Some(path) = self.startup.screenshot.clone() else { return };
        let mut state = match self.screenshot.lock() {
            Ok(state) => state,
            Err(_) => return,
        };
        match &*state {
            ScreenshotState::Waiting => {
                let ready =
                    self.session.as_ref().is_some_and(|s| s.shown.is_some() && s.info.scores_progress >= 1.0);
                if ready || self.error.is_some() {
                    self.frames_shown += 1;
                }
                // A few frames for textures, panel sizes and plots to settle.
                if self.frames_shown >= 10 {
                    *state = ScreenshotState::Requested;
                    let (shared, wake) = (self.screenshot.clone(), ctx.clone());
                    ctx.request_screenshot(move |image| {
                        let result = save_png(&path, &image);
                        if let Ok(mut s) = shared.lock() {
                            *s = ScreenshotState::Saved(result);
                        }
                        wake.request_repaint();
                    });
                }
                ctx.request_repaint();
            }
            ScreenshotState::Requested => ctx.request_repaint(),
            ScreenshotState::Saved(result) => {
                match result {
                    Ok(()) => eprintln!("screenshot saved to {}", path.display()),
                    Err(err) => eprintln!("error: screenshot: {err}"),
                }
                ctx.send_viewport_cmd(egui::ViewportCommand::Close);
            }
        }
    }
}

fn save_png(path: &Path, image: &egui::ColorImage) -> Result<(), image::ImageError> {
    let [w, h] = image.size;
    let bytes: Vec<u8> = image.pixels.iter().flat_map(|c| c.to_srgba_unmultiplied()).collect();
    image::save_buffer(path, &bytes, w as u32, h as u32, image::ExtendedColorType::Rgba8)
}
