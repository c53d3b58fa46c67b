//! Per-frame cost of the viewer: decode (JPEG -> texture pixels) + LiDAR projection + every plugin's
//! `prepare`, at 2880x1440 and 5760x2880 with a 20 000-point scan; and one idle UI frame of all plugins.

use std::hint::black_box;
use std::time::Duration;

use criterion::{Criterion, SamplingMode, criterion_group, criterion_main};
use glam::{DQuat, DVec3, Vec3};
use humanoidpano::{Isometry3, LidarPoint, LidarScan};
use recording::frames::{Frame, Panorama};
use recording::msgs::{BevMap, Header};
use viewer_plugins::{
    RecordingInfo, Selection, TextureCache, Timeline, ViewFrame, ViewerContext, bev, panorama, sphere,
};

fn jpeg(width: u32, height: u32) -> Vec<u8> {
    let mut rgb = Vec::with_capacity((width * height * 3) as usize);
    for row in 0..height {
        for col in 0..width {
            // Texture with detail at several scales, like a real room (pure gradients compress unrealistically).
            let n = (col.wrapping_mul(2_654_435_761) ^ row.wrapping_mul(40_503)) >> 24;
            rgb.extend_from_slice(&[
                ((col / 7 + row / 5) % 200) as u8 + (n % 40) as u8,
                (row * 255 / height) as u8,
                ((col * 3 / 11) % 256) as u8,
            ]);
        }
    }
    let mut out = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, 90)
        .encode(&rgb, width, height, image::ExtendedColorType::Rgb8)
        .expect("encode");
    out
}

fn frame(width: u32, height: u32) -> Frame {
    let points = (0..20_000u32)
        .map(|i| {
            let azimuth = i as f32 * 2.399_963;
            let elevation = (-7.0 + 59.0 * ((i * 37) % 1000) as f32 / 1000.0).to_radians();
            let range = 1.0 + (i % 97) as f32 * 0.15;
            LidarPoint {
                position: Vec3::new(
                    range * elevation.cos() * azimuth.cos(),
                    range * elevation.cos() * azimuth.sin(),
                    range * elevation.sin(),
                ),
                intensity: (i % 256) as f32,
                time_offset_ns: 0,
            }
        })
        .collect();
    let n = 100 * 100;
    let bev = BevMap {
        header: Header::default(),
        rows: 100,
        cols: 100,
        resolution_m: 0.1,
        labels: (0..n).map(|k| (k % 21) as u8).collect(),
        observed: vec![1; n],
        ..Default::default()
    };
    let pano = Panorama::Compressed { format: "jpeg".into(), data: jpeg(width, height), width, height };
    Frame {
        scan: Some(LidarScan { stamp_ns: 1, frame_id: "livox_frame".into(), points }),
        pano_from_lidar: Some(Isometry3::new(DQuat::from_rotation_z(0.01), DVec3::new(0.05, 0.0, -0.13))),
        bev_gt: Some(bev.clone()),
        bev_pred: Some(bev),
        ..Frame::new(0, 1, Header { stamp_ns: 1, frame_id: "pano".into() }, pano)
    }
}

fn per_frame(c: &mut Criterion) {
    let mut group = c.benchmark_group("viewer_per_frame");
    // Tens of milliseconds per iteration: few flat samples keep the whole run to a few minutes.
    group.sample_size(10).sampling_mode(SamplingMode::Flat).warm_up_time(Duration::from_secs(1));
    group.measurement_time(Duration::from_secs(4));
    for (w, h) in [(2880u32, 1440u32), (5760, 2880)] {
        let f = frame(w, h);
        group.bench_function(format!("decode_project_prepare_{w}x{h}"), |b| {
            b.iter(|| {
                let view = ViewFrame::decode(black_box(f.clone()), 8192);
                let p = panorama::prepare(&view, &Default::default());
                let s = sphere::prepare(&view, &Default::default());
                let m = bev::prepare(&view, &Default::default());
                black_box((p.points.len(), s.mesh.triangles.len(), m.panels.len()))
            })
        });
        let view = ViewFrame::decode(f.clone(), 8192);
        group.bench_function(format!("project_prepare_only_{w}x{h}"), |b| {
            b.iter(|| black_box(panorama::prepare(black_box(&view), &Default::default()).points.len()))
        });
    }
    group.finish();
}

/// One UI frame of every plugin with nothing changing (the cost of sitting on a paused frame).
fn idle_ui_frame(c: &mut Criterion) {
    let view = ViewFrame::decode(frame(2880, 1440), 8192);
    let ctx = egui::Context::default();
    let mut plugins = viewer_plugins::registry();
    let mut timeline = Timeline::new(vec![1]);
    let mut selection = Selection { bev_cell: Some((50, 50)), ..Default::default() };
    let info = RecordingInfo { scores_progress: 1.0, ..Default::default() };
    let mut textures = TextureCache::default();
    let input = || egui::RawInput {
        screen_rect: Some(egui::Rect::from_min_size(egui::Pos2::ZERO, egui::vec2(1600.0, 1000.0))),
        max_texture_side: Some(8192),
        ..Default::default()
    };
    let mut run = || {
        let mut output = ctx.run_ui(input(), |ui| {
            egui::ScrollArea::vertical().show(ui, |ui| {
                for plugin in &mut plugins {
                    ui.push_id(plugin.id(), |ui| {
                        ui.allocate_ui(egui::vec2(1600.0, 400.0), |ui| {
                            let mut context = ViewerContext {
                                frame: Some(&view),
                                timeline: &mut timeline,
                                selection: &mut selection,
                                recording: &info,
                                textures: &mut textures,
                            };
                            plugin.ui(ui, &mut context);
                        });
                    });
                }
            });
        });
        // No renderer here to apply the texture uploads (epaint asserts that deltas are not dropped).
        output.textures_delta.clear();
        let primitives = ctx.tessellate(output.shapes, output.pixels_per_point);
        black_box(primitives.len())
    };
    // Warm up: the first frames upload textures and fill the plugins' caches.
    for _ in 0..3 {
        run();
    }
    let mut group = c.benchmark_group("viewer_ui");
    group.sample_size(20).warm_up_time(Duration::from_secs(1)).measurement_time(Duration::from_secs(4));
    group.bench_function("idle_ui_frame", |b| b.iter(&mut run));
    group.finish();
}

criterion_group!(benches, per_frame, idle_ui_frame);
criterion_main!(benches);
