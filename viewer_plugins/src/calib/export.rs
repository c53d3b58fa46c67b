//! The export / import tab: the extrinsic in each text form (copy, save beside the recording, a corrected
//! MCAP copy, all as app jobs) and pasted text read back. The forms themselves are `pipeline::calib::files`'.

use std::sync::Arc;

use egui::{Color32, Ui};
use humanoidpano::Isometry3;
use pipeline::calib::files::{self as formats, Extrinsic};
use pipeline::jobs::JobStatus;

use super::CalibPlugin;
use crate::jobs::Job;
use crate::view_frame::ViewFrame;

/// The frames of an imported extrinsic and its time offset (ms, when the text states one), for the
/// confirmation line.
#[derive(Clone, Debug, PartialEq)]
struct Imported {
    parent_frame: String,
    child_frame: String,
    time_offset_ms: Option<f64>,
}

/// What the export / import tab keeps between UI frames.
#[derive(Debug, Default)]
pub(super) struct ExportState {
    /// The last save or corrected copy asked for (its value: where it was written).
    pub(super) save: Option<Arc<JobStatus<String>>>,
    import_text: String,
    import_outcome: Option<pipeline::Result<Imported>>,
}

impl ExportState {
    pub(super) fn is_busy(&self) -> bool {
        self.save.as_ref().is_some_and(|s| !s.is_finished())
    }
}

/// The extrinsic with the frame's names (`pano` / `livox_frame` where the recording has none).
pub fn extrinsic_of(frame: &ViewFrame, pano_from_lidar: Isometry3) -> Extrinsic {
    let mut e = Extrinsic::pano_from_lidar(pano_from_lidar);
    if !frame.frame.pano_frame_id.is_empty() {
        e.parent_frame = frame.frame.pano_frame_id.clone();
    }
    if let Some(scan) = frame.frame.scan.as_ref().filter(|s| !s.frame_id.is_empty()) {
        e.child_frame = scan.frame_id.clone();
    }
    e
}

/// The camera time offset (ms) an export form states: our JSON's `time_offset_ms`; the other forms carry
/// none.
pub fn import_time_offset_ms(text: &str) -> pipeline::Result<Option<f64>> {
    let text = text.trim();
    if text.starts_with('{') { formats::time_offset_ms_from_json(text) } else { Ok(None) }
}

/// Reads any of the export forms back.
pub fn import(text: &str) -> pipeline::Result<Extrinsic> {
    let text = text.trim();
    if text.starts_with('{') {
        formats::from_json(text)
    } else if text.contains("<joint") {
        formats::from_urdf_joint(text)
    } else {
        formats::from_static_transform_publisher(text)
    }
}

/// One text form: its title, the text and the suffix of the file it is saved to.
struct Form {
    title: &'static str,
    text: String,
    suffix: &'static str,
}

/// The forms of `extrinsic`; the JSON also states the camera time offset (the other forms have no place
/// for it).
fn forms(extrinsic: &Extrinsic, time_offset_s: f64) -> [Form; 3] {
    let extra = serde_json::json!({
        "method": "hpano viewer calibration plugin",
        "time_offset_ms": time_offset_s * 1e3,
        "time_offset_convention": "camera stamp minus the true mid-exposure time",
    });
    [
        Form {
            title: "JSON (ours + koide3 T_lidar_camera)",
            text: formats::to_json(extrinsic, Some(&extra)),
            suffix: ".calib.json",
        },
        Form { title: "URDF joint", text: formats::to_urdf_joint(extrinsic), suffix: ".calib.urdf" },
        Form {
            title: "static_transform_publisher",
            text: formats::to_static_transform_publisher(extrinsic),
            suffix: ".calib.sh",
        },
    ]
}

impl CalibPlugin {
    pub(super) fn export_tab(&mut self, ui: &mut Ui, frame: &ViewFrame) {
        let Some(current) = self.pano_from_lidar() else {
            ui.label("no pano_from_lidar in this recording's tf tree");
            return;
        };
        let extrinsic = extrinsic_of(frame, current);
        let time_offset_s = self.session.time_offset_s;
        let forms = forms(&extrinsic, time_offset_s);
        let busy = self.session.export.is_busy();
        egui::ScrollArea::vertical().id_salt("calib_export").show(ui, |ui| {
            for form in &forms {
                self.form_block(ui, form, busy);
            }
            ui.horizontal(|ui| {
                self.corrected_copy_button(ui, &extrinsic, current, time_offset_s, &forms[0].text, busy);
                save_outcome(ui, self.session.export.save.as_deref());
            });
            ui.separator();
            self.import_block(ui);
        });
    }

    /// A form's title, copy and save buttons, and its text.
    fn form_block(&mut self, ui: &mut Ui, form: &Form, busy: bool) {
        ui.horizontal(|ui| {
            ui.strong(form.title);
            if ui.small_button("copy").clicked() {
                ui.ctx().copy_text(form.text.clone());
            }
            let save = egui::Button::new(format!("save <recording>{}", form.suffix)).small();
            if ui.add_enabled(!busy, save).clicked() {
                let status = JobStatus::new();
                self.session.outbox.push(Job::SaveText {
                    suffix: form.suffix.into(),
                    text: form.text.clone(),
                    status: status.clone(),
                });
                self.session.export.save = Some(status);
            }
        });
        let rows = form.text.lines().count().clamp(1, 8);
        ui.add(
            egui::TextEdit::multiline(&mut form.text.as_str())
                .code_editor()
                .desired_rows(rows)
                .desired_width(f32::INFINITY),
        );
    }

    fn corrected_copy_button(
        &mut self,
        ui: &mut Ui,
        extrinsic: &Extrinsic,
        current: Isometry3,
        time_offset_s: f64,
        document: &str,
        busy: bool,
    ) {
        if ui
            .add_enabled(!busy, egui::Button::new("write corrected MCAP copy"))
            .on_hover_text(format!(
                "<recording>.calibrated.mcap with this extrinsic on /tf_static and the panorama stamps moved \
                 by the time offset ({:.1} ms earlier); the recording is not modified",
                time_offset_s * 1e3
            ))
            .clicked()
        {
            let status = JobStatus::new();
            self.session.outbox.push(Job::CorrectedCopy {
                pano_frame: extrinsic.parent_frame.clone(),
                lidar_frame: extrinsic.child_frame.clone(),
                pano_from_lidar: current,
                time_offset_s,
                document: document.to_owned(),
                status: status.clone(),
            });
            self.session.export.save = Some(status);
        }
    }

    /// The paste box, the import button and the last import's outcome.
    fn import_block(&mut self, ui: &mut Ui) {
        let label = ui.strong(
            "import: paste our JSON, koide3's calib.json, a URDF joint or a static_transform_publisher command",
        );
        let Self { session, .. } = self;
        let state = &mut session.export;
        ui.add(
            egui::TextEdit::multiline(&mut state.import_text)
                .code_editor()
                .desired_rows(3)
                .desired_width(f32::INFINITY),
        )
        .labelled_by(label.id);
        ui.horizontal(|ui| {
            if ui.add_enabled(!state.import_text.trim().is_empty(), egui::Button::new("import")).clicked() {
                let text = &state.import_text;
                state.import_outcome = Some(import(text).and_then(|e| {
                    let time_offset_ms = import_time_offset_ms(text)?;
                    if let Some(editor) = &mut session.editor {
                        editor.set(e.parent_from_child);
                    }
                    if let Some(ms) = time_offset_ms {
                        session.time_offset_s = ms * 1e-3;
                    }
                    Ok(Imported { parent_frame: e.parent_frame, child_frame: e.child_frame, time_offset_ms })
                }));
            }
            match &state.import_outcome {
                Some(Ok(e)) => {
                    let offset =
                        e.time_offset_ms.map_or(String::new(), |ms| format!(", time offset {ms:.2} ms"));
                    ui.label(format!(
                        "imported {}_from_{} (undoable){offset}",
                        e.parent_frame, e.child_frame
                    ));
                }
                Some(Err(e)) => {
                    ui.colored_label(Color32::LIGHT_RED, e.to_string());
                }
                None => {}
            }
        });
    }
}

/// The last save's progress or outcome.
fn save_outcome(ui: &mut Ui, status: Option<&JobStatus<String>>) {
    let Some(status) = status else { return };
    let state = status.snapshot();
    match &state.finished {
        None => {
            ui.spinner();
            ui.label(&state.message);
        }
        Some(Ok(())) => {
            ui.label(format!("written: {}", state.value.as_deref().unwrap_or("")));
        }
        Some(Err(e)) => {
            ui.colored_label(Color32::LIGHT_RED, e.to_string());
        }
    }
}

#[cfg(test)]
mod tests {
    use glam::DVec3;

    use super::super::tests::ring;
    use super::*;
    use crate::panorama::tests::frame_with;

    #[test]
    fn export_forms_import_back() {
        let frame = frame_with(&ring(), Some(Isometry3::IDENTITY));
        let e = extrinsic_of(&frame, Isometry3::from_translation(DVec3::new(0.1, 0.0, -0.2)));
        assert_eq!((e.parent_frame.as_str(), e.child_frame.as_str()), ("pano", "livox_frame"));
        for form in forms(&e, 0.0315) {
            let back = import(&form.text).unwrap();
            let ms = import_time_offset_ms(&form.text).unwrap();
            if form.suffix == ".calib.json" {
                assert!(ms.is_some_and(|ms| (ms - 31.5).abs() < 1e-9), "{ms:?}");
            } else {
                assert_eq!(ms, None);
            }
            assert!(
                back.parent_from_child.translation.distance(e.parent_from_child.translation) < 1e-9,
                "{}",
                form.text
            );
        }
        assert!(import("not a calibration").is_err());
    }
}
