//! The Rerun export paints with the viewer's colours: the class palette, the error map, the range colour map
//! and the attention heads of an exported `.rrd` (read back with Rerun's decoder) equal, byte for byte, what
//! the viewer draws for the same recording.

use humanoidpano::classes::NUM_CLASSES;
use humanoidpano::metrics::ErrorCell;
use recording::file::Recording;
use recording::frames::{self, FrameIndex, Topics};
use rerun_export::rerun::{
    self,
    components::{AnnotationContext, Color},
};
use rerun_export::{ExportOptions, entities as path};
use viewer_plugins::ViewFrame;
use viewer_plugins::colormap::{class_colour, error_colour, head_colour};
use viewer_plugins::panorama::{PanoramaSettings, prepare};

use crate::export::{export_all, read_chunks, rows, write_recording};

/// The (class id, sRGB) pairs of an annotation context.
fn context_colours(context: &AnnotationContext) -> Vec<(u16, [u8; 3])> {
    context
        .0
        .iter()
        .map(|elem| {
            let [r, g, b, _] = elem.class_description.info.color.expect("a colour").to_array();
            (elem.class_id.0, [r, g, b])
        })
        .collect()
}

fn egui_rgb(c: egui::Color32) -> [u8; 3] {
    [c.r(), c.g(), c.b()]
}

#[test]
fn export_colours_equal_the_viewers() -> anyhow::Result<()> {
    let dir = tempfile::tempdir()?;
    let input = dir.path().join("walk.mcap");
    write_recording(&input)?;
    let out = dir.path().join("walk.rrd");
    let options = ExportOptions::default();
    export_all(&input, &out, &options)?;
    let chunks = read_chunks(&out)?;
    let context = rerun::AnnotationContext::descriptor_context().component;

    // Classes: every entry of the BEV annotation context is the viewer's class colour.
    let classes = context_colours(&rows::<AnnotationContext>(&chunks, path::BEV, context)[0].1[0]);
    assert_eq!(classes.len(), NUM_CLASSES);
    for (id, rgb) in classes {
        assert_eq!(rgb, egui_rgb(class_colour(id as u8)), "class {id}");
    }
    // The error map's three states.
    let errors = context_colours(&rows::<AnnotationContext>(&chunks, path::BEV_ERROR, context)[0].1[0]);
    assert_eq!(errors.len(), ErrorCell::ALL.len());
    for (cell, (id, rgb)) in ErrorCell::ALL.into_iter().zip(errors) {
        assert_eq!((id, rgb), (cell as u16, egui_rgb(error_colour(cell))), "{cell:?}");
    }

    // Ranges: the export's points on the panorama against the viewer's panorama drawables for each frame,
    // at full opacity, without occlusion and with the manual colour scale (the export bakes the fixed range
    // limits; the viewer's default scale is each frame's 2nd-98th percentile), the same range limits.
    let settings =
        PanoramaSettings { opacity: 1.0, occlusion: false, auto_range: false, ..PanoramaSettings::default() };
    assert_eq!((settings.min_range_m, settings.max_range_m), (options.min_range_m, options.max_range_m));
    let exported = rows::<Color>(&chunks, path::PANO_LIDAR, rerun::Points2D::descriptor_colors().component);
    let recording = Recording::open(&input)?;
    let topics = Topics::default();
    let index = FrameIndex::build(&recording, &topics, options.tolerance_ns)?;
    let tf = frames::load_transforms(&recording, &topics)?;
    assert_eq!(exported.len(), index.entries.len());
    let mut compared = 0;
    for (frame_number, colours) in exported {
        let k = frame_number.expect("a frame") as usize;
        let frame = ViewFrame::decode(frames::load_frame(&recording, &index, k, &tf)?, 8192);
        let drawn = prepare(&frame, &settings);
        let exported: Vec<[u8; 3]> =
            colours.iter().map(|c| c.0.to_array()).map(|[r, g, b, _]| [r, g, b]).collect();
        let viewer: Vec<[u8; 3]> = drawn.points.iter().map(|p| egui_rgb(p.color)).collect();
        assert!(!viewer.is_empty(), "frame {k} draws points");
        assert_eq!(exported, viewer, "frame {k}");
        compared += viewer.len();
    }
    assert!(compared >= 8, "{compared} points compared");

    // Heads: the recording's trace has 2 heads x 1 point; sample k belongs to head k.
    let heads =
        rows::<Color>(&chunks, path::PANO_SDA_SAMPLES, rerun::Points2D::descriptor_colors().component);
    let first: Vec<[u8; 3]> =
        heads[0].1.iter().map(|c| c.0.to_array()).map(|[r, g, b, _]| [r, g, b]).collect();
    assert_eq!(first, [egui_rgb(head_colour(0)), egui_rgb(head_colour(1))]);
    Ok(())
}
