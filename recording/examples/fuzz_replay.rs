//! Replays fuzz inputs of the `recording_open` target (`cargo run -p recording --example fuzz_replay -- FILES`)
//! and reports each one's outcome, to check a fix outside libFuzzer.

fn main() {
    for path in std::env::args().skip(1) {
        let Ok(input) = std::fs::read(&path) else { continue };
        let Some((&mode, rest)) = input.split_first() else { continue };
        let mut bytes = recording::file::MAGIC.to_vec();
        bytes.extend_from_slice(rest);
        let options =
            recording::file::OpenOptions { strict: mode & 1 == 1, force_linear_scan: mode & 2 == 2 };
        match recording::file::Recording::from_bytes(bytes, options) {
            Ok(recording) => {
                let read =
                    recording.all_messages().iter().take(64).filter(|m| recording.read(m).is_ok()).count();
                println!(
                    "{path}: opened, {read} messages read, damage {:?}",
                    recording.report().damage.len()
                );
            }
            Err(err) => println!("{path}: {err}"),
        }
    }
}
