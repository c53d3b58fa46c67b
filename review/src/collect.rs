//! Which runs a review covers: the command line's files and folders, a rosbag2 bag folder as one run, other
//! folders searched for both. Lists only; opens no recording.

use std::path::{Path, PathBuf};

use crate::{Error, Result};

/// Folders deeper than this below a search root are not searched (a link loop cannot hang a review).
const MAX_DEPTH: usize = 32;

/// The runs under `paths`, absolute, sorted and without duplicates:
/// - a file is a run, whatever its name (a file that is not MCAP becomes an unreadable run);
/// - a folder with `metadata.yaml` is a rosbag2 bag folder, one run; so is a folder without one whose
///   `.mcap` files are all named `<folder>_<N>.mcap` (a recorder that did not stop cleanly);
/// - any other folder is searched, recursively, for `.mcap` files and bag folders.
pub fn collect_runs(paths: &[PathBuf]) -> Result<Vec<PathBuf>> {
    let mut runs = Vec::new();
    for path in paths {
        let meta = std::fs::metadata(path).map_err(|_| Error::NotFound { path: path.clone() })?;
        let path = std::path::absolute(path).map_err(Error::io(path))?;
        if meta.is_dir() {
            search(&path, 0, &mut runs)?;
        } else {
            runs.push(path);
        }
    }
    runs.sort();
    runs.dedup();
    if runs.is_empty() {
        return Err(Error::NoRuns { paths: paths.to_vec() });
    }
    Ok(runs)
}

/// True when `dir` is read as one rosbag2 bag (see [`collect_runs`]).
pub fn is_bag_folder(dir: &Path) -> bool {
    if dir.join("metadata.yaml").is_file() {
        return true;
    }
    let Some(name) = dir.file_name().and_then(|n| n.to_str()) else { return false };
    let Ok(entries) = std::fs::read_dir(dir) else { return false };
    let mut parts = 0;
    for entry in entries.flatten() {
        let file = entry.file_name();
        let Some(file) = file.to_str() else { continue };
        let Some(stem) = file.strip_suffix(".mcap") else { continue };
        let numbered = stem
            .strip_prefix(name)
            .and_then(|rest| rest.strip_prefix('_'))
            .is_some_and(|n| !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit()));
        if !numbered {
            return false;
        }
        parts += 1;
    }
    parts > 0
}

fn search(dir: &Path, depth: usize, runs: &mut Vec<PathBuf>) -> Result<()> {
    if is_bag_folder(dir) {
        runs.push(dir.to_owned());
        return Ok(());
    }
    if depth > MAX_DEPTH {
        return Ok(());
    }
    let mut entries: Vec<_> = std::fs::read_dir(dir).map_err(Error::io(dir))?.flatten().collect();
    entries.sort_by_key(|e| e.file_name());
    for entry in entries {
        let path = entry.path();
        let Ok(kind) = entry.file_type() else { continue };
        let is_dir = kind.is_dir() || (kind.is_symlink() && path.is_dir());
        if is_dir {
            search(&path, depth + 1, runs)?;
        } else if path.extension().is_some_and(|e| e.eq_ignore_ascii_case("mcap")) {
            runs.push(path);
        }
    }
    Ok(())
}

/// A run's id: its file or folder name and 8 hex digits of a hash of its absolute path (FNV-1a), so two
/// runs of the same name in different folders differ, and the same path gets the same id every time.
pub fn run_id(path: &Path) -> String {
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "run".into());
    let name: String =
        name.chars().map(|c| if c.is_ascii_alphanumeric() || "._-".contains(c) { c } else { '_' }).collect();
    let mut hash: u64 = 0xcbf2_9ce4_8422_2325;
    for byte in path.as_os_str().as_encoded_bytes() {
        hash ^= u64::from(*byte);
        hash = hash.wrapping_mul(0x0000_0100_0000_01b3);
    }
    format!("{name}-{:08x}", (hash >> 32) as u32 ^ hash as u32)
}

/// Bytes of a run: the file, or the files directly in a bag folder.
pub fn run_bytes(path: &Path) -> u64 {
    match std::fs::metadata(path) {
        Ok(m) if m.is_dir() => std::fs::read_dir(path)
            .map(|entries| {
                entries
                    .flatten()
                    .filter_map(|e| e.metadata().ok())
                    .filter(|m| m.is_file())
                    .map(|m| m.len())
                    .sum()
            })
            .unwrap_or(0),
        Ok(m) => m.len(),
        Err(_) => 0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn files_bags_and_searched_folders() {
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path();
        std::fs::create_dir_all(root.join("day1/bag_a")).unwrap();
        std::fs::write(root.join("day1/bag_a/metadata.yaml"), "rosbag2_bagfile_information: {}\n").unwrap();
        std::fs::write(root.join("day1/bag_a/bag_a_0.mcap"), b"x").unwrap();
        std::fs::create_dir_all(root.join("day1/crashed")).unwrap();
        std::fs::write(root.join("day1/crashed/crashed_0.mcap"), b"x").unwrap();
        std::fs::write(root.join("day1/crashed/crashed_1.mcap"), b"x").unwrap();
        std::fs::write(root.join("day1/walk.mcap"), b"x").unwrap();
        std::fs::write(root.join("day1/notes.txt"), b"x").unwrap();
        std::fs::create_dir_all(root.join("day2")).unwrap();
        std::fs::write(root.join("day2/run_0.MCAP"), b"x").unwrap();
        std::fs::write(root.join("loose.bin"), b"x").unwrap();

        let runs = collect_runs(&[root.join("day1"), root.join("day2"), root.join("loose.bin")]).unwrap();
        let rel: Vec<_> = runs.iter().map(|p| p.strip_prefix(root).unwrap().to_str().unwrap()).collect();
        assert_eq!(rel, ["day1/bag_a", "day1/crashed", "day1/walk.mcap", "day2/run_0.MCAP", "loose.bin"]);
        // A folder given twice, or a file inside a searched folder, is one run.
        let again = collect_runs(&[root.join("day1/walk.mcap"), root.join("day1")]).unwrap();
        assert_eq!(again.len(), 3);
        assert!(matches!(collect_runs(&[root.join("missing")]), Err(Error::NotFound { .. })));
        std::fs::create_dir_all(root.join("empty")).unwrap();
        assert!(matches!(collect_runs(&[root.join("empty")]), Err(Error::NoRuns { .. })));
        assert!(is_bag_folder(&root.join("day1/crashed")) && !is_bag_folder(&root.join("day2")));
    }

    #[test]
    fn run_ids_are_stable_and_tell_paths_apart() {
        let a = run_id(Path::new("/data/a/walk 1.mcap"));
        assert_eq!(a, run_id(Path::new("/data/a/walk 1.mcap")));
        assert!(a.starts_with("walk_1.mcap-") && a.len() == "walk_1.mcap-".len() + 8, "{a}");
        assert_ne!(a, run_id(Path::new("/data/b/walk 1.mcap")));
    }
}
