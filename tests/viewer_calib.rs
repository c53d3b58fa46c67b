//! Calibration plugin interaction (part of the viewer test binary): on a frame of the miscalibrated sample
//! walk, a keyboard nudge moves the LiDAR overlay by the step and undo brings it back; the refine button
//! hands the app a job whose result the plugin applies (the app's side is simulated by filling the job's
//! status, as the app's worker does).

use anyhow::Context as _;
use egui::{Key, Modifiers};
use egui_kittest::Harness;
use egui_kittest::kittest::Queryable as _;
use humanoidpano::calib::error_deg_m;
use viewer_plugins::calib::CalibPlugin;
use viewer_plugins::jobs::{Job, RefineReport};
use viewer_plugins::{
    RecordingInfo, Selection, TextureCache, Timeline, ViewFrame, ViewerContext, ViewerPlugin,
};

const FRAME: usize = 20;

struct CalibState {
    plugin: CalibPlugin,
    frame: ViewFrame,
    timeline: Timeline,
    info: RecordingInfo,
    selection: Selection,
    textures: TextureCache,
}

fn draw(ui: &mut egui::Ui, state: &mut CalibState) {
    let CalibState { plugin, frame, timeline, info, selection, textures } = state;
    let mut ctx = ViewerContext { frame: Some(frame), timeline, selection, recording: info, textures };
    plugin.ui(ui, &mut ctx);
}

fn harness() -> anyhow::Result<Harness<'static, CalibState>> {
    let (_, index, frame) = super::sample_walk_frame("walk_miscalibrated.mcap", FRAME)?;
    let mut timeline = Timeline::new(index.entries.iter().map(|e| e.stamp_ns).collect());
    timeline.current = FRAME;
    let mut plugin = CalibPlugin::default();
    // Every point drawn, hidden ones too, so that the overlays before and after a nudge pair up one to one.
    plugin.settings.show_hidden = true;
    let state = CalibState {
        plugin,
        frame: ViewFrame::decode(frame, 8192),
        timeline,
        info: RecordingInfo { name: "walk_miscalibrated.mcap".into(), ..Default::default() },
        selection: Selection::default(),
        textures: TextureCache::default(),
    };
    Ok(Harness::builder().with_size(egui::vec2(800.0, 500.0)).wgpu().build_ui_state(draw, state))
}

#[test]
fn a_coarse_yaw_key_moves_the_overlay_right_by_a_degree_and_undo_restores_it() -> anyhow::Result<()> {
    let mut h = harness()?;
    h.run();
    let recorded = h.state().frame.frame.pano_from_lidar.context("recorded extrinsic")?;
    assert_eq!(h.state().plugin.pano_from_lidar(), Some(recorded), "editing starts from /tf_static");
    let before_dots = h.state().plugin.drawables().context("drawn")?.dots.clone();
    let before = h.render().map_err(anyhow::Error::msg)?;
    // Keys act while the pointer is over the view.
    h.hover_at(egui::pos2(400.0, 380.0));
    h.step();
    h.key_press_modifiers(Modifiers::SHIFT, Key::L);
    h.run();
    let moved = h.state().plugin.pano_from_lidar().context("edited")?;
    let (deg, m) = error_deg_m(&moved, &recorded);
    assert!((deg - 1.0).abs() < 1e-6 && m < 1e-12, "Shift+L: one coarse step of yaw, got {deg} deg {m} m");
    let width = h.state().frame.pano_size[0] as f32;
    let after_dots = h.state().plugin.drawables().context("drawn")?.dots.clone();
    assert_eq!(before_dots.len(), after_dots.len());
    assert!(!before_dots.is_empty());
    // Points turn about the camera's vertical axis: each moves right by W / 360 px (less near the poles,
    // where a yaw moves columns alike too: the shift is in longitude).
    let shifted = before_dots
        .iter()
        .zip(&after_dots)
        .filter(|(a, b)| {
            let du = (b.u - a.u + width / 2.0).rem_euclid(width) - width / 2.0;
            (du - width / 360.0).abs() < 0.05 * width / 360.0 + 0.05
        })
        .count();
    assert!(
        shifted as f32 >= 0.99 * before_dots.len() as f32,
        "{shifted} of {} dots moved right by a degree",
        before_dots.len()
    );
    let after = h.render().map_err(anyhow::Error::msg)?;
    let changed = before.pixels().zip(after.pixels()).filter(|(a, b)| a != b).count();
    assert!(changed > 500, "the painted overlay moved ({changed} px changed)");
    h.key_press_modifiers(Modifiers::COMMAND, Key::Z);
    h.run();
    assert_eq!(h.state().plugin.pano_from_lidar(), Some(recorded), "Ctrl+Z undoes the nudge");
    Ok(())
}

#[test]
fn the_refine_button_asks_the_app_for_a_job_and_applies_its_result() -> anyhow::Result<()> {
    let mut h = harness()?;
    h.run();
    let recorded = h.state().plugin.pano_from_lidar().context("editing")?;
    h.get_by_label("Automatic").click();
    h.run();
    h.get_by_label("refine from the current extrinsic").click();
    h.run();
    let mut jobs = h.state_mut().plugin.take_jobs();
    assert_eq!(jobs.len(), 1);
    let Some(Job::CalibRefine { init, frames, status, .. }) = jobs.pop() else {
        anyhow::bail!("expected a refinement job");
    };
    assert_eq!(init, recorded);
    assert_eq!(frames, h.state().plugin.settings.refine_frames);
    assert!(h.state_mut().plugin.take_jobs().is_empty(), "a job is handed over once");
    // The app's worker reports progress, then the result.
    let best = humanoidpano::calib::perturb(&recorded, &[0.0, 0.0, 0.02, 0.01, 0.0, 0.0]);
    status.update(|s| {
        s.fraction = 0.5;
        s.message = "pass 1 level 2/3".into();
        s.value = Some(RefineReport { best: Some(best), ..Default::default() });
    });
    h.run();
    assert_eq!(h.state().plugin.pano_from_lidar(), Some(recorded), "nothing applies while it runs");
    h.get_by_label_contains("pass 1 level 2/3");
    assert_eq!(h.state().plugin.time_offset_s(), 0.0);
    status.update(|s| {
        if let Some(r) = &mut s.value {
            r.initial_nid = Some(0.9);
            r.final_nid = Some(0.8);
            r.time_offset_s = Some(0.0315);
        }
    });
    status.finish(Ok(()));
    h.run();
    assert_eq!(h.state().plugin.pano_from_lidar(), Some(best), "the result replaces the extrinsic");
    assert_eq!(h.state().plugin.time_offset_s(), 0.0315, "and the estimated time offset the slider's");
    h.get_by_label_contains("NID 0.9000 -> 0.8000");
    h.get_by_label_contains("camera time offset 31.50 ms");
    // The next refinement starts from it; the corrected copy and the JSON carry it.
    h.get_by_label("refine from the current extrinsic").click();
    h.run();
    let Some(Job::CalibRefine { init_time_offset_s, .. }) = h.state_mut().plugin.take_jobs().pop() else {
        anyhow::bail!("expected a second refinement job");
    };
    assert_eq!(init_time_offset_s, 0.0315);
    h.get_by_label("Export / import").click();
    h.run();
    h.get_by_label("write corrected MCAP copy").scroll_to_me();
    h.run();
    h.get_by_label("write corrected MCAP copy").click();
    // A busy export repaints until its job ends: one step, not run.
    h.step();
    let Some(Job::CorrectedCopy { time_offset_s, document, status, .. }) =
        h.state_mut().plugin.take_jobs().pop()
    else {
        anyhow::bail!("expected a corrected-copy job");
    };
    assert_eq!(time_offset_s, 0.0315);
    let ms = pipeline::calib::files::time_offset_ms_from_json(&document)?;
    assert!(ms.is_some_and(|ms| (ms - 31.5).abs() < 1e-9), "{ms:?} in {document}");
    status.finish(Ok(()));
    h.run();
    h.get_by_label("undo").click();
    h.run();
    assert_eq!(h.state().plugin.pano_from_lidar(), Some(recorded), "and undo restores it");
    Ok(())
}
