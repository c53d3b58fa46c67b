//! The workspace's integration tests, as one test binary. Every binary links rerun, candle and egui: one link
//! instead of eight keeps `cargo test` quicker and the target dir gigabytes smaller. A file's tests run on
//! their own with its module name as the filter, e.g. `cargo test -p hpano_tests viewer::`.

mod bad_input;
mod calib;
mod colours;
mod conformance;
mod container;
mod deskew;
mod export;
mod model;
mod review_runs;
mod roundtrip;
mod synth;
mod viewer;
