//! The review's output folder: one part file per run (`parts/<run_id>.json`) that a resumed review reuses
//! while the run and the options are unchanged, and atomic writes for every output. No measuring.

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::time::UNIX_EPOCH;

use serde::{Deserialize, Serialize};

use crate::run::{RunReview, SCHEMA_VERSION};
use crate::{Error, Result};

/// What a part was made from: when any of it changes, the run is reviewed again.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Fingerprint {
    pub path: String,
    pub bytes: u64,
    /// Latest modification time of the file, or of the files directly in a bag folder, ns since the epoch.
    pub modified_ns: u64,
    /// The review options and model the results depend on (`ReviewOptions::fingerprint`).
    pub options: String,
}

impl Fingerprint {
    pub fn of(run: &Path, options: String) -> Fingerprint {
        let modified = |m: &std::fs::Metadata| {
            m.modified()
                .ok()
                .and_then(|t| t.duration_since(UNIX_EPOCH).ok())
                .map_or(0, |d| d.as_nanos() as u64)
        };
        let modified_ns = match std::fs::metadata(run) {
            Ok(m) if m.is_dir() => std::fs::read_dir(run)
                .map(|entries| {
                    entries.flatten().filter_map(|e| e.metadata().ok()).map(|m| modified(&m)).max()
                })
                .ok()
                .flatten()
                .unwrap_or(0),
            Ok(m) => modified(&m),
            Err(_) => 0,
        };
        Fingerprint {
            path: run.display().to_string(),
            bytes: crate::collect::run_bytes(run),
            modified_ns,
            options,
        }
    }
}

/// One part file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Part {
    pub schema_version: u32,
    pub fingerprint: Fingerprint,
    pub review: RunReview,
}

pub fn parts_dir(out: &Path) -> PathBuf {
    out.join("parts")
}

pub fn part_path(out: &Path, run_id: &str) -> PathBuf {
    parts_dir(out).join(format!("{run_id}.json"))
}

/// The part of `run_id` when it exists, reads and was made from `fingerprint` (else None: review again).
pub fn current_part(out: &Path, run_id: &str, fingerprint: &Fingerprint) -> Option<RunReview> {
    let bytes = std::fs::read(part_path(out, run_id)).ok()?;
    let part: Part = serde_json::from_slice(&bytes).ok()?;
    (part.schema_version == SCHEMA_VERSION && &part.fingerprint == fingerprint).then_some(part.review)
}

/// Writes `part` to `parts/<run_id>.json` atomically.
pub fn write_part(out: &Path, part: &Part) -> Result<PathBuf> {
    let path = part_path(out, &part.review.run.run_id);
    let json = serde_json::to_vec(part).map_err(|source| Error::Json { path: path.clone(), source })?;
    write_atomically(&path, |file| file.write_all(&json))?;
    Ok(path)
}

/// Every part in `out/parts`, sorted by run id (a merge of parts made anywhere: another machine, a Ray task).
pub fn read_parts(out: &Path) -> Result<Vec<Part>> {
    let dir = parts_dir(out);
    let mut paths: Vec<PathBuf> = std::fs::read_dir(&dir)
        .map_err(Error::io(&dir))?
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == "json"))
        .collect();
    paths.sort();
    let mut parts = Vec::with_capacity(paths.len());
    for path in paths {
        let bytes = std::fs::read(&path).map_err(Error::io(&path))?;
        let version = serde_json::from_slice::<serde_json::Value>(&bytes)
            .map_err(|source| Error::Json { path: path.clone(), source })?
            .get("schema_version")
            .and_then(serde_json::Value::as_u64)
            .unwrap_or(0) as u32;
        if version != SCHEMA_VERSION {
            return Err(Error::PartVersion { path, found: version, expected: SCHEMA_VERSION });
        }
        let part: Part =
            serde_json::from_slice(&bytes).map_err(|source| Error::Json { path: path.clone(), source })?;
        parts.push(part);
    }
    parts.sort_by(|a, b| a.review.run.run_id.cmp(&b.review.run.run_id));
    Ok(parts)
}

/// Writes `path` through `write` into a temporary file beside it, then renames it over `path`: a reader
/// sees the old file or the whole new one, and an interrupted write leaves no partial file.
pub fn write_atomically(
    path: &Path,
    write: impl FnOnce(&mut std::fs::File) -> std::io::Result<()>,
) -> Result<()> {
    let dir = path.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(Error::io(dir))?;
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let tmp = dir.join(format!(".{name}.{}.tmp", std::process::id()));
    let result = (|| {
        let mut file = std::fs::File::create(&tmp)?;
        write(&mut file)?;
        file.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if let Err(source) = result {
        let _removed = std::fs::remove_file(&tmp).is_ok();
        return Err(Error::Io { path: path.to_owned(), source });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::run::RunRow;

    #[test]
    fn a_part_is_reused_only_while_its_run_and_options_are_unchanged() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("review");
        let run = dir.path().join("walk.mcap");
        std::fs::write(&run, b"first").unwrap();
        let fingerprint = Fingerprint::of(&run, "opts".into());
        let review = RunReview {
            run: RunRow { run_id: "walk.mcap-0000abcd".into(), frames: 3, ..Default::default() },
            ..Default::default()
        };
        let part =
            Part { schema_version: SCHEMA_VERSION, fingerprint: fingerprint.clone(), review: review.clone() };
        write_part(&out, &part).unwrap();
        assert_eq!(current_part(&out, "walk.mcap-0000abcd", &fingerprint), Some(review));
        assert_eq!(current_part(&out, "walk.mcap-0000abcd", &Fingerprint::of(&run, "other".into())), None);
        std::fs::write(&run, b"longer now").unwrap();
        assert_eq!(current_part(&out, "walk.mcap-0000abcd", &Fingerprint::of(&run, "opts".into())), None);
        assert_eq!(read_parts(&out).unwrap(), [part]);
        // No temporary file is left behind.
        let names: Vec<_> =
            std::fs::read_dir(parts_dir(&out)).unwrap().flatten().map(|e| e.file_name()).collect();
        assert_eq!(names, ["walk.mcap-0000abcd.json"]);
        std::fs::write(parts_dir(&out).join("old.json"), br#"{"schema_version": 0}"#).unwrap();
        assert!(matches!(read_parts(&out), Err(Error::PartVersion { found: 0, .. })));
    }
}
