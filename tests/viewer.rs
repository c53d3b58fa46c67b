//! Viewer tests: every registered plugin rendered on a fixed frame of the sample walk
//! (`sample_logs/walk_clean.mcap`; egui_kittest, wgpu on lavapipe, committed PNGs in tests/snapshots/) and
//! a click on a BEV cell changing the drawn SDA points.
//!
//! The frame is the walk's own: panorama, LiDAR scan, transforms, BEV ground truth, and the prediction and SDA
//! trace `hpano infer` wrote (`/humanoidpano/bev/pred`, `/humanoidpano/sda`; the tiny model's grid is coarser
//! than the ground truth's, so the views compare on the prediction's grid). These tests check the UI's
//! reaction, not the model. `UPDATE_SNAPSHOTS=1 cargo test -p hpano_tests viewer::` refreshes the PNGs
//! (needed whenever the sample walk changes).

use anyhow::Context as _;
use egui_kittest::{Harness, SnapshotOptions};
use hpano_tests::repo_root;
use recording::file::Recording;
use recording::frames::{self, FrameIndex, Paired, Topics};
use recording::msgs::BevMap;
use recording::msgs::decode::Decoded;
use viewer_plugins::bev::{BevPlugin, PanelKind};
use viewer_plugins::panorama::PanoramaPlugin;
use viewer_plugins::{
    RecordingInfo, Selection, TextureCache, Timeline, ViewFrame, ViewerContext, ViewerPlugin,
};

/// The frame shown: 3 s into the walk.
const FRAME: usize = 30;

fn read_bev(recording: &Recording, paired: Option<Paired>) -> anyhow::Result<Option<BevMap>> {
    let Some(paired) = paired else { return Ok(None) };
    let raw = recording.read(&paired.message)?;
    match frames::decode(&raw)? {
        Decoded::BevMap(map) => Ok(Some(map)),
        other => anyhow::bail!("a BEV topic holds {}", frames::decoded_kind(&other)),
    }
}

#[derive(Clone)]
struct Fixture {
    frame: ViewFrame,
    timeline: Timeline,
    info: RecordingInfo,
}

impl Fixture {
    /// The traced cells of the layer the views show.
    fn traced_cells(&self) -> anyhow::Result<Vec<(u32, u32)>> {
        let trace = self.frame.frame.sda.as_ref().context("an SDA trace")?;
        let layer = viewer_plugins::sda::layer_to_show(trace, None).context("traced queries")?;
        Ok(trace.queries.iter().filter(|q| q.layer == layer).map(|q| (q.row, q.col)).collect())
    }

    /// The traced cell nearest to the fractions `at` of the grid.
    fn traced_cell_near(&self, at: (f32, f32)) -> anyhow::Result<(u32, u32)> {
        // Cells are picked on the prediction's grid (the model's), as the BEV view does.
        let f = &self.frame.frame;
        let grid = f.bev_pred.as_ref().or(f.bev_gt.as_ref()).context("a BEV map")?;
        let target = (at.0 * grid.rows as f32, at.1 * grid.cols as f32);
        nearest(&self.traced_cells()?, target, false).context("a traced cell")
    }
}

/// The cell of `cells` nearest to (or, with `farthest`, farthest from) `target` (row, col).
fn nearest(cells: &[(u32, u32)], target: (f32, f32), farthest: bool) -> Option<(u32, u32)> {
    let d = |c: &(u32, u32)| (c.0 as f32 - target.0).hypot(c.1 as f32 - target.1);
    let order = |a: &(u32, u32), b: &(u32, u32)| d(a).total_cmp(&d(b));
    if farthest { cells.iter().copied().max_by(order) } else { cells.iter().copied().min_by(order) }
}

/// Frame `k` of the sample walk `name` with the recording and its frame index; the frame must have a scan
/// and an extrinsic.
fn sample_walk_frame(name: &str, k: usize) -> anyhow::Result<(Recording, FrameIndex, frames::Frame)> {
    let path = repo_root().join("sample_logs").join(name);
    let recording = Recording::open(&path).with_context(|| format!("open {}", path.display()))?;
    let topics = Topics::default();
    let index = FrameIndex::build(&recording, &topics, frames::PAIRING_TOLERANCE_NS)?;
    let tf = frames::load_transforms(&recording, &topics)?;
    let frame = frames::load_frame(&recording, &index, k, &tf)?;
    anyhow::ensure!(frame.scan.is_some() && frame.pano_from_lidar.is_some(), "{name} frame {k} has a scan");
    Ok((recording, index, frame))
}

fn walk_frame() -> anyhow::Result<Fixture> {
    let (recording, index, frame) = sample_walk_frame("walk_clean.mcap", FRAME)?;
    anyhow::ensure!(
        frame.bev_gt.is_some() && frame.bev_pred.is_some() && frame.sda.is_some(),
        "the walk frame has BEV ground truth, a prediction and an SDA trace (sample_logs/README.md: hpano infer)"
    );
    let frame = ViewFrame::decode(frame, 8192);
    let stamps: Vec<u64> = index.entries.iter().map(|e| e.stamp_ns).collect();
    let mut timeline = Timeline::new(stamps.clone());
    timeline.current = FRAME;
    let topics = recording
        .channels()
        .iter()
        .enumerate()
        .map(|(k, c)| viewer_plugins::TopicRow {
            topic: c.topic.clone(),
            schema_name: c.schema_name().into(),
            schema_encoding: c.schema_encoding().into(),
            message_encoding: c.message_encoding.clone(),
            message_count: c.message_count,
            rate_hz: c.mean_rate_hz(),
            stamps_ns: recording.messages(k as u32).iter().map(|m| m.log_time_ns).collect(),
        })
        .collect();
    // Scores of every frame, as the app's loader computes them.
    let mut scores = Vec::new();
    for (k, entry) in index.entries.iter().enumerate() {
        let score = match (read_bev(&recording, entry.bev_gt)?, read_bev(&recording, entry.bev_pred)?) {
            (Some(gt), Some(pred)) => Some(
                viewer_plugins::FrameScore::from_maps(k, entry.stamp_ns, &gt, &pred)
                    .map_err(anyhow::Error::msg)?,
            ),
            _ => None,
        };
        scores.push(score);
    }
    // The inspected message: the current `/tf` message, through the generic decoder.
    let (channel, info) = recording.channel_by_topic("/tf").context("the walk has /tf")?;
    let message = *recording.message_at_or_before(channel, stamps[FRAME]).context("a /tf message")?;
    let raw = recording.read(&message)?;
    let schema = info.schema.as_ref().context("/tf schema")?;
    let tree = recording::msgs::decode::decode_generic(
        &schema.name,
        &schema.encoding,
        &schema.data,
        &info.message_encoding,
        &raw.data,
    )
    .map_err(std::sync::Arc::new);
    let info = RecordingInfo {
        name: "walk_clean.mcap".into(),
        topics,
        scores,
        scores_progress: 1.0,
        inspected: Some(viewer_plugins::InspectedMessage {
            topic: "/tf".into(),
            log_time_ns: message.log_time_ns,
            tree,
        }),
        damage: Vec::new(),
    };
    Ok(Fixture { frame, timeline, info })
}

struct State {
    plugins: Vec<Box<dyn ViewerPlugin>>,
    fixture: Fixture,
    selection: Selection,
    textures: TextureCache,
}

/// What a plugin of a test window is handed: the fixture's frame, timeline and recording.
fn context<'a>(
    fixture: &'a mut Fixture,
    selection: &'a mut Selection,
    textures: &'a mut TextureCache,
) -> ViewerContext<'a> {
    ViewerContext {
        frame: Some(&fixture.frame),
        timeline: &mut fixture.timeline,
        selection,
        recording: &fixture.info,
        textures,
    }
}

fn draw(ui: &mut egui::Ui, state: &mut State) {
    let State { plugins, fixture, selection, textures } = state;
    for plugin in plugins.iter_mut() {
        ui.push_id(plugin.id(), |ui| plugin.ui(ui, &mut context(fixture, selection, textures)));
    }
}

fn harness(
    plugins: Vec<Box<dyn ViewerPlugin>>,
    fixture: Fixture,
    selection: Selection,
) -> Harness<'static, State> {
    let state = State { plugins, fixture, selection, textures: TextureCache::default() };
    Harness::builder().with_size(egui::vec2(800.0, 500.0)).wgpu().build_ui_state(draw, state)
}

#[test]
fn every_registered_plugin_snapshot() -> anyhow::Result<()> {
    let fixture = walk_frame()?;
    // The SDA views show a selected cell ahead-right of the robot.
    let cell = fixture.traced_cell_near((0.35, 0.65))?;
    let selection =
        Selection { bev_cell: Some(cell), inspect_topic: Some("/tf".into()), ..Default::default() };
    let mut failures = Vec::new();
    for plugin in viewer_plugins::registry() {
        let id = plugin.id();
        let mut h = harness(vec![plugin], fixture.clone(), selection.clone());
        h.run();
        // lavapipe is deterministic on one machine; allow small differences across Mesa versions.
        let options = SnapshotOptions::new()
            .threshold(1.0)
            .max_failed_pixels(400)
            .output_path(concat!(env!("CARGO_MANIFEST_DIR"), "/snapshots"));
        if let Err(err) = h.try_snapshot_options(format!("viewer_{id}"), &options) {
            failures.push(format!("{id}: {err}"));
        }
    }
    anyhow::ensure!(failures.is_empty(), "snapshots differ:\n{}", failures.join("\n"));
    Ok(())
}

/// The click test's window: the panorama above the BEV view, as in the app.
struct ClickState {
    panorama: PanoramaPlugin,
    bev: BevPlugin,
    fixture: Fixture,
    selection: Selection,
    textures: TextureCache,
}

fn draw_click(ui: &mut egui::Ui, state: &mut ClickState) {
    let ClickState { panorama, bev, fixture, selection, textures } = state;
    let plugins: [&mut dyn ViewerPlugin; 2] = [panorama, bev];
    for (k, plugin) in plugins.into_iter().enumerate() {
        let height = if k == 0 { 250.0 } else { ui.available_height() };
        ui.allocate_ui(egui::vec2(ui.available_width(), height), |ui| {
            ui.set_min_height(height);
            plugin.ui(ui, &mut context(fixture, selection, textures));
        });
    }
}

fn render(h: &mut Harness<'_, ClickState>) -> anyhow::Result<image::RgbaImage> {
    h.run();
    h.render().map_err(anyhow::Error::msg)
}

fn click_cell(h: &mut Harness<'_, ClickState>, cell: (u32, u32)) -> anyhow::Result<image::RgbaImage> {
    let pos = h.state().bev.cell_centre_on_screen(PanelKind::GroundTruth, cell).context("cell drawn")?;
    h.hover_at(pos);
    h.step();
    h.drag_at(pos);
    h.step();
    h.drop_at(pos);
    render(h)
}

#[test]
fn clicking_a_bev_cell_changes_the_drawn_sda_points() -> anyhow::Result<()> {
    let fixture = walk_frame()?;
    // A traced cell, then another far from it: the traced cell farthest away, or (when `hpano infer` traced
    // only one cell in this frame) the mirrored cell, which has no samples to draw.
    let cell_a = fixture.traced_cell_near((0.35, 0.65))?;
    let traced = fixture.traced_cells()?;
    let grid = fixture.frame.frame.bev_pred.as_ref().context("a prediction")?;
    let cell_b = match nearest(&traced, (cell_a.0 as f32, cell_a.1 as f32), true) {
        Some(far) if far != cell_a => far,
        _ => (grid.rows - 1 - cell_a.0, grid.cols - 1 - cell_a.1),
    };
    anyhow::ensure!(cell_a != cell_b, "two distinct cells");
    let state = ClickState {
        panorama: PanoramaPlugin::default(),
        bev: BevPlugin::default(),
        fixture,
        selection: Selection::default(),
        textures: TextureCache::default(),
    };
    let mut h =
        Harness::builder().with_size(egui::vec2(800.0, 600.0)).wgpu().build_ui_state(draw_click, state);
    let before = render(&mut h)?;
    let a = click_cell(&mut h, cell_a)?;
    assert_eq!(h.state().selection.bev_cell, Some(cell_a));
    let b = click_cell(&mut h, cell_b)?;
    assert_eq!(h.state().selection.bev_cell, Some(cell_b));
    // Compare the panorama area only (the top 250 points): the BEV outline moves too, below it.
    let scale = before.height() as f32 / 600.0;
    let limit = (250.0 * scale) as u32;
    let differs = |x: &image::RgbaImage, y: &image::RgbaImage| {
        x.enumerate_pixels().filter(|(px, py, p)| *py < limit && y.get_pixel(*px, *py) != *p).count()
    };
    assert!(
        differs(&before, &a) > 50,
        "selecting a cell draws its SDA samples ({} px changed)",
        differs(&before, &a)
    );
    assert!(differs(&a, &b) > 50, "another cell changes the samples ({} px changed)", differs(&a, &b));
    // The drawables agree: the other cell's samples (if traced) sit elsewhere.
    let d = viewer_plugins::panorama::prepare(&h.state().fixture.frame, &Default::default());
    let qa = d.sda_of(cell_a).context("traced")?;
    assert!(!qa.samples.is_empty());
    match d.sda_of(cell_b) {
        Some(qb) => assert_ne!(qa.samples[0].pano_uv, qb.samples[0].pano_uv),
        None => assert!(!traced.contains(&cell_b)),
    }
    Ok(())
}

#[path = "viewer_calib.rs"]
mod viewer_calib;
