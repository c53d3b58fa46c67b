//! Writes the >= 1 GB benchmark recording: `cargo run --release -p synthetic --example make_large_recording
//! -- OUT.mcap [FRAMES]` (default 2200 frames, about 1.04 GB).

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let out = args.next().ok_or("usage: make_large_recording OUT.mcap [FRAMES]")?;
    let mut spec = synthetic::load::LoadSpec::GIGABYTE;
    if let Some(frames) = args.next() {
        spec.frames = frames.parse()?;
    }
    synthetic::load::write_large_recording(out.as_ref(), spec, |frame| {
        if frame % 100 == 0 {
            eprintln!("frame {frame}/{}", spec.frames);
        }
    })?;
    println!("{out}: {} bytes", std::fs::metadata(&out)?.len());
    Ok(())
}
