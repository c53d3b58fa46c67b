//! `cargo run -p rerun_export --example export_file -- IN.mcap OUT.rrd`: one export, timed (the library
//! without the CLI; `hpano export` is the user-facing command).

use std::ops::ControlFlow;
use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [input, out] = args.as_slice() else {
        return Err("usage: export_file IN.mcap OUT.rrd".into());
    };
    let start = Instant::now();
    let recording = recording::file::Recording::open(input)?;
    let options = rerun_export::ExportOptions::default();
    let summary =
        rerun_export::export(&recording, &options, out.as_ref(), &mut |_, _| ControlFlow::Continue(()))?;
    let secs = start.elapsed().as_secs_f64();
    println!(
        "{input}: {} frames, {} LiDAR points, {:.1} MB in {secs:.2} s ({:.1} frames/s)",
        summary.frames,
        summary.lidar_points,
        summary.bytes as f64 / 1e6,
        summary.frames as f64 / secs
    );
    Ok(())
}
