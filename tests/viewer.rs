//! Viewer tests: every registered plugin rendered on a fixed frame (egui_kittest, wgpu on lavapipe,
//! committed PNGs in tests/snapshots/) and a click on a BEV cell changing the drawn SDA points.
//!
//! The frame is frame 1 of the committed Livox + Insta360 fixture. That recording has no BEV maps or SDA
//! traces (the sample walks get them from `hpano infer`), so the test adds a hand-made ground truth, a
//! prediction and an SDA trace as explicit test input: these tests check the UI's reaction, not the model.
//! `UPDATE_SNAPSHOTS=1 cargo test -p hpano_tests --test viewer` refreshes the PNGs.

use anyhow::Context as _;
use egui_kittest::{Harness, SnapshotOptions};
use hpano_tests::fixture;
use recording::file::Recording;
use recording::frames::{self, FrameIndex, Topics};
use recording::msgs::{BevMap, Header, SdaQuery, SdaTrace};
use viewer_plugins::bev::{BevPlugin, PanelKind};
use viewer_plugins::panorama::PanoramaPlugin;
use viewer_plugins::{
    RecordingInfo, Selection, TextureCache, Timeline, ViewFrame, ViewerContext, ViewerPlugin,
};

const ROWS: u32 = 24;
const COLS: u32 = 24;
const RES_M: f32 = 0.4;
const CAMERA_HEIGHT_M: f32 = 1.45;

/// Ground truth: floor with a wall ring, a table and a sofa; the outer ring unobserved.
fn bev_gt(stamp_ns: u64) -> BevMap {
    let n = (ROWS * COLS) as usize;
    let mut labels = vec![2u8; n];
    let mut observed = vec![1u8; n];
    let mut heights = vec![-CAMERA_HEIGHT_M; n];
    for r in 0..ROWS {
        for c in 0..COLS {
            let k = (r * COLS + c) as usize;
            let edge = r.min(c).min(ROWS - 1 - r).min(COLS - 1 - c);
            if edge == 0 {
                observed[k] = 0;
                heights[k] = f32::NAN;
            } else if edge == 1 {
                labels[k] = 1;
                heights[k] = 1.0;
            } else if (4..8).contains(&r) && (14..19).contains(&c) {
                labels[k] = 5;
                heights[k] = -0.7;
            } else if (15..19).contains(&r) && (4..9).contains(&c) {
                labels[k] = 10;
                heights[k] = -1.0;
            }
        }
    }
    BevMap {
        header: Header { stamp_ns, frame_id: String::new() },
        map_frame_id: "bev".into(),
        parent_from_bev: None,
        rows: ROWS,
        cols: COLS,
        resolution_m: RES_M,
        labels,
        observed,
        heights,
        confidence: Vec::new(),
    }
}

/// A prediction that gets the table's edge and part of the wall wrong.
fn bev_pred(stamp_ns: u64) -> BevMap {
    let mut map = bev_gt(stamp_ns);
    for r in 0..ROWS {
        for c in 0..COLS {
            let k = (r * COLS + c) as usize;
            if (4..8).contains(&r) && c == 18 {
                map.labels[k] = 7;
            }
            if r == 1 && (3..9).contains(&c) {
                map.labels[k] = 9;
            }
        }
    }
    map.observed.clear();
    map.heights.clear();
    map.confidence = vec![0.8; (ROWS * COLS) as usize];
    map
}

/// A trace for every third cell: 4 heads x 2 points on a 96 x 48 feature map around S + SGC offset.
fn sda_trace(stamp_ns: u64) -> SdaTrace {
    let (fw, fh) = (96u32, 48u32);
    let feature = humanoidpano::Equirect::new(fw, fh);
    let mut queries = Vec::new();
    for r in (1..ROWS).step_by(3) {
        for c in (1..COLS).step_by(3) {
            let x = (ROWS as f32 / 2.0 - r as f32 - 0.5) * RES_M;
            let y = (COLS as f32 / 2.0 - c as f32 - 0.5) * RES_M;
            let z = -CAMERA_HEIGHT_M;
            let phi = y.atan2(x);
            let theta = x.hypot(y).atan2(z);
            let (dphi, dtheta) = (0.05 * ((r + c) % 3) as f32 - 0.05, 0.04);
            let s_prime =
                humanoidpano::SphericalCoords { phi: (phi + dphi) as f64, theta: (theta + dtheta) as f64 };
            let (u, v) = feature.spherical_to_pixel(s_prime);
            let (mut su, mut sv, mut w) = (Vec::new(), Vec::new(), Vec::new());
            for head in 0..4 {
                let angle = head as f32 * std::f32::consts::FRAC_PI_2 + 0.3;
                for point in 0..2 {
                    let reach = 1.5 + 2.0 * point as f32;
                    su.push(u as f32 + reach * angle.cos());
                    sv.push(v as f32 + reach * angle.sin());
                    w.push(if point == 0 { 0.7 } else { 0.3 });
                }
            }
            queries.push(SdaQuery {
                layer: 0,
                row: r,
                col: c,
                point_bev_m: [x, y, z],
                phi_rad: phi,
                theta_rad: theta,
                dphi_rad: dphi,
                dtheta_rad: dtheta,
                ref_u_px: u as f32,
                ref_v_px: v as f32,
                sample_u_px: su,
                sample_v_px: sv,
                weights: w,
            });
        }
    }
    SdaTrace {
        header: Header { stamp_ns, frame_id: "bev".into() },
        model: "test-input".into(),
        num_layers: 1,
        num_heads: 4,
        num_points: 2,
        feature_width: fw,
        feature_height: fh,
        queries,
    }
}

struct Fixture {
    frame: ViewFrame,
    timeline: Timeline,
    info: RecordingInfo,
}

fn fixture_frame() -> anyhow::Result<Fixture> {
    let recording = Recording::open(fixture("livox_insta360.mcap")).context("open the fixture")?;
    let topics = Topics::default();
    let index = FrameIndex::build(&recording, &topics, 50_000_000)?;
    let tf = frames::load_transforms(&recording, &topics)?;
    let mut frame = frames::load_frame(&recording, &index, 1, &tf)?;
    anyhow::ensure!(frame.scan.is_some() && frame.pano_from_lidar.is_some(), "the fixture frame has a scan");
    frame.bev_gt = Some(bev_gt(frame.pano_stamp_ns));
    frame.bev_pred = Some(bev_pred(frame.pano_stamp_ns));
    frame.sda = Some(sda_trace(frame.pano_stamp_ns));
    let frame = ViewFrame::decode(frame, 8192);
    let stamps: Vec<u64> = index.entries.iter().map(|e| e.stamp_ns).collect();
    let mut timeline = Timeline::new(stamps.clone());
    timeline.current = 1;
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
    // Scores: frame 1 carries the hand-made maps; the others have none.
    let score = viewer_plugins::FrameScore::from_maps(1, stamps[1], &bev_gt(0), &bev_pred(0))
        .map_err(anyhow::Error::msg)?;
    // The inspected message: the current `/tf` message, through the generic decoder.
    let (channel, info) = recording.channel_by_topic("/tf").context("fixture has /tf")?;
    let message = *recording.message_at_or_before(channel, stamps[1]).context("a /tf message")?;
    let raw = recording.read(&message)?;
    let schema = info.schema.as_ref().context("/tf schema")?;
    let tree = recording::msgs::decode::decode_generic(
        &schema.name,
        &schema.encoding,
        &schema.data,
        &info.message_encoding,
        &raw.data,
    )
    .map_err(|e| e.to_string());
    let info = RecordingInfo {
        name: "livox_insta360.mcap".into(),
        topics,
        scores: vec![None, Some(score), None],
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

fn draw(ui: &mut egui::Ui, state: &mut State) {
    let State { plugins, fixture, selection, textures } = state;
    for plugin in plugins.iter_mut() {
        ui.push_id(plugin.id(), |ui| {
            let mut ctx = ViewerContext {
                frame: Some(&fixture.frame),
                timeline: &mut fixture.timeline,
                selection,
                recording: &fixture.info,
                textures,
            };
            plugin.ui(ui, &mut ctx);
        });
    }
}

fn harness(
    plugins: Vec<Box<dyn ViewerPlugin>>,
    selection: Selection,
) -> anyhow::Result<Harness<'static, State>> {
    let state = State { plugins, fixture: fixture_frame()?, selection, textures: TextureCache::default() };
    Ok(Harness::builder().with_size(egui::vec2(800.0, 500.0)).wgpu().build_ui_state(draw, state))
}

#[test]
fn every_registered_plugin_snapshot() -> anyhow::Result<()> {
    // The SDA views show the selected cell (row 10, col 16: near the table, ahead-right of the robot).
    let selection =
        Selection { bev_cell: Some((10, 16)), inspect_topic: Some("/tf".into()), ..Default::default() };
    let mut failures = Vec::new();
    for plugin in viewer_plugins::registry() {
        let id = plugin.id();
        let mut h = harness(vec![plugin], selection.clone())?;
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
            let mut ctx = ViewerContext {
                frame: Some(&fixture.frame),
                timeline: &mut fixture.timeline,
                selection,
                recording: &fixture.info,
                textures,
            };
            plugin.ui(ui, &mut ctx);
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
    let state = ClickState {
        panorama: PanoramaPlugin::default(),
        bev: BevPlugin::default(),
        fixture: fixture_frame()?,
        selection: Selection::default(),
        textures: TextureCache::default(),
    };
    let mut h =
        Harness::builder().with_size(egui::vec2(800.0, 600.0)).wgpu().build_ui_state(draw_click, state);
    let before = render(&mut h)?;
    let a = click_cell(&mut h, (10, 16))?;
    assert_eq!(h.state().selection.bev_cell, Some((10, 16)));
    let b = click_cell(&mut h, (4, 4))?;
    assert_eq!(h.state().selection.bev_cell, Some((4, 4)));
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
    assert!(differs(&a, &b) > 50, "another cell draws other samples ({} px changed)", differs(&a, &b));
    // The drawables agree: the two cells' samples sit in different places.
    let d = viewer_plugins::panorama::prepare(&h.state().fixture.frame, &Default::default());
    let (qa, qb) = (d.sda_of((10, 16)).context("traced")?, d.sda_of((4, 4)).context("traced")?);
    assert_ne!(qa.samples[0].pano_uv, qb.samples[0].pano_uv);
    Ok(())
}
