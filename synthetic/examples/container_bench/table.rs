//! The readable table of a benchmark report (the JSON is the record; this only prints it).

use serde_json::Value;

/// Open and cat rows: report key and label.
const ROWS: [(&str, &str); 5] = [
    ("open_with_summary", "open + index, summary file"),
    ("open_no_summary", "open + index, no-summary file"),
    ("open_forced_linear", "open + index, force_linear_scan"),
    ("cat_with_summary", "cat > /dev/null, summary file"),
    ("cat_no_summary", "cat > /dev/null, no-summary file"),
];

pub(crate) fn print(report: &Value) {
    let gb = |key: &str| report["files"][key]["bytes"].as_f64().unwrap_or(f64::NAN) * 1e-9;
    let runs = &report["runs"]["warm"];
    eprintln!();
    eprintln!("files: {:.3} GB with a summary, {:.3} GB without", gb("with_summary"), gb("no_summary"));
    eprintln!(
        "{:<33} {:>12} {:>8} {:>8} {:>9} {:>9} {:>9} {:>9} {:>7}",
        "", "indexed by", "cold s", "warm s", "warm MB/s", "VmHWM MB", "Anon MB", "File MB", "wait s"
    );
    for (key, label) in ROWS {
        let row = &report[key];
        let fixed = |key: &str, digits: usize| number(&row[key], 1.0, digits);
        // The summary open reads a small part of the file: bytes per second would say nothing.
        let throughput =
            if key == "open_with_summary" { "-".into() } else { fixed("warm_median_mb_per_s", 0) };
        eprintln!(
            "{label:<33} {:>12} {:>8} {:>8} {:>9} {:>9} {:>9} {:>9} {:>7}",
            row["cold"]["report"]["indexed_by"].as_str().unwrap_or("-"),
            fixed("cold_secs", 3),
            fixed("warm_median_secs", 3),
            throughput,
            number(&row["vm_hwm_kb"], 1e-3, 0),
            number(&row["peak_rss_anon_kb"], 1e-3, 0),
            number(&row["peak_rss_file_kb"], 1e-3, 0),
            fixed("max_runqueue_wait_secs", 2),
        );
    }
    let ratios = &report["linear_scan_over_cat"];
    eprintln!(
        "linear scan / cat throughput: no-summary file {} warm ({} cold), force_linear_scan {} warm ({} cold)",
        number(&ratios["no_summary"]["warm"], 1.0, 2),
        number(&ratios["no_summary"]["cold"], 1.0, 2),
        number(&ratios["forced_linear"]["warm"], 1.0, 2),
        number(&ratios["forced_linear"]["cold"], 1.0, 2),
    );
    eprintln!("(warm: median of {runs} runs; cold: one run after dropping the file from the page cache;");
    eprintln!(" wait: the most time a run waited for a CPU, taken by other work on the machine)");
    eprintln!();
    eprintln!(
        "{:<26} {:>6} {:>8} {:>8} {:>8} {:>10} {:>9} {:>8}",
        "seek + read", "seeks", "p50 ms", "p95 ms", "max ms", "payload MB", "VmHWM MB", "Anon MB"
    );
    for (key, cache) in [("seek_cold_page_cache", "cold"), ("seek_warm_page_cache", "warm")] {
        let seeks = &report[key];
        for (channel, label) in [("pano", "panorama, nearest"), ("lidar", "scan, at or before")] {
            let s = &seeks[channel];
            eprintln!(
                "{:<26} {:>6} {:>8} {:>8} {:>8} {:>10} {:>9} {:>8}",
                format!("{label} ({cache})"),
                s["seeks"].as_u64().unwrap_or(0),
                number(&s["p50_ms"], 1.0, 2),
                number(&s["p95_ms"], 1.0, 2),
                number(&s["max_ms"], 1.0, 2),
                number(&s["mean_payload_bytes"], 1e-6, 2),
                number(&seeks["memory"]["vm_hwm_kb"], 1e-3, 0),
                number(&seeks["memory"]["peak_rss_anon_kb"], 1e-3, 0),
            );
        }
    }
    eprintln!(
        "(one opened recording; targets two frames apart, so none is in the chunk cache; page cache as named)"
    );
    eprintln!(
        "waited for a CPU during the seeks: {} s cold, {} s warm",
        number(&report["seek_cold_page_cache"]["runqueue_wait_secs"], 1.0, 2),
        number(&report["seek_warm_page_cache"]["runqueue_wait_secs"], 1.0, 2)
    );
    eprintln!(
        "load average: {} at the start, {} at the end",
        number(&report["load_average"]["start"], 1.0, 2),
        number(&report["load_average"]["end"], 1.0, 2)
    );
}

/// `value * scale` with `digits` decimals, `-` when it is not a number.
fn number(value: &Value, scale: f64, digits: usize) -> String {
    value.as_f64().map_or_else(|| "-".to_owned(), |v| format!("{:.digits$}", v * scale))
}
