//! rosbag2 bag folders: `metadata.yaml` and the MCAP files it lists (`run_0.mcap`, `run_1.mcap`, ...),
//! opened as one recording with one timeline. A missing or unreadable part is reported and skipped; a
//! folder whose recorder never wrote `metadata.yaml` is read from its `.mcap` files in name order.

use std::path::{Path, PathBuf};

use yaml_rust2::{Yaml, YamlLoader};

use super::{
    Part, PartIndex, Recording,
    info::{Damage, IndexedBy, OpenOptions, OpenReport},
};
use crate::{Error, Result};

/// What a bag folder holds: its storage and every part its `metadata.yaml` lists.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
pub struct BagInfo {
    pub dir: PathBuf,
    /// `metadata.yaml`'s `storage_identifier` (`mcap`), empty without a `metadata.yaml`.
    pub storage: String,
    /// The parts in the order `metadata.yaml` lists them.
    pub parts: Vec<PartReport>,
    /// There was no `metadata.yaml`: the parts are the folder's `.mcap` files in name order.
    pub listed_by_name: bool,
}

/// One file of a bag and what became of it.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
pub struct PartReport {
    /// The path relative to the bag folder, as `metadata.yaml` gives it.
    pub file: String,
    pub status: PartStatus,
    pub bytes: u64,
    pub indexed_by: Option<IndexedBy>,
    pub message_count: u64,
    /// What opening this part worked around.
    pub damage: Vec<Damage>,
}

#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
pub enum PartStatus {
    Read,
    Missing,
    Unreadable { reason: String },
}

impl BagInfo {
    /// The bag-level damage: parts missing or unreadable, and a missing `metadata.yaml`.
    pub(super) fn damage(&self) -> Vec<Damage> {
        let mut damage = Vec::new();
        if self.listed_by_name {
            damage.push(Damage::NoBagMetadata { files: self.parts.len() });
        }
        for part in &self.parts {
            match &part.status {
                PartStatus::Read => {}
                PartStatus::Missing => damage.push(Damage::MissingPart { file: part.file.clone() }),
                PartStatus::Unreadable { reason } => {
                    damage.push(Damage::UnreadablePart { file: part.file.clone(), reason: reason.clone() })
                }
            }
        }
        damage
    }
}

impl OpenReport {
    /// Adds part `number`'s report to a bag's: sizes and counts add up, `indexed_by` is the slowest path
    /// any part needed, damage is named by part.
    pub(super) fn merge_part(
        &mut self,
        number: usize,
        part: &Part,
        report: OpenReport,
        bag: Option<&mut BagInfo>,
    ) {
        let file = part.path.as_deref().map(part_name).unwrap_or_default();
        self.file_bytes += report.file_bytes;
        if number == 0 || report.indexed_by == IndexedBy::Linear {
            self.indexed_by = report.indexed_by;
        } else if report.indexed_by == IndexedBy::SummaryAndScan && self.indexed_by == IndexedBy::Summary {
            self.indexed_by = IndexedBy::SummaryAndScan;
        }
        if self.profile.is_empty() {
            self.profile = report.profile.clone();
            self.library = report.library.clone();
        }
        self.damage.extend(
            report.damage.iter().map(|d| Damage::InPart { file: file.clone(), damage: Box::new(d.clone()) }),
        );
        if let Some(entry) = bag.and_then(|bag| bag.parts.iter_mut().find(|p| p.file == file)) {
            entry.indexed_by = Some(report.indexed_by);
            entry.damage = report.damage;
        }
    }
}

/// The name a part goes by in reports: its file name.
pub(super) fn part_name(path: &Path) -> String {
    path.file_name().map_or_else(|| path.display().to_string(), |name| name.to_string_lossy().into_owned())
}

/// The `storage_identifier` and `relative_file_paths` of a `metadata.yaml`.
fn parse_metadata(text: &str) -> std::result::Result<(String, Vec<String>), String> {
    let docs = YamlLoader::load_from_str(text).map_err(|err| err.to_string())?;
    let info = &docs.first().ok_or("empty document")?["rosbag2_bagfile_information"];
    if info.is_badvalue() {
        return Err("no rosbag2_bagfile_information".into());
    }
    let storage = info["storage_identifier"].as_str().unwrap_or_default().to_owned();
    let files = match &info["relative_file_paths"] {
        Yaml::Array(items) => items
            .iter()
            .map(|item| item.as_str().map(str::to_owned).ok_or("relative_file_paths holds a non-string"))
            .collect::<std::result::Result<Vec<_>, _>>()?,
        _ => return Err("no relative_file_paths list".into()),
    };
    Ok((storage, files))
}

/// Opens the bag folder `dir`.
pub(super) fn open_bag(dir: &Path, options: OpenOptions) -> Result<Recording> {
    let bad = |reason: String| Error::BadBag { path: dir.to_owned(), reason };
    let metadata_path = dir.join("metadata.yaml");
    let (storage, files, listed_by_name) = match std::fs::read_to_string(&metadata_path) {
        Ok(text) => {
            let (storage, files) =
                parse_metadata(&text).map_err(|reason| bad(format!("metadata.yaml: {reason}")))?;
            if !storage.is_empty() && storage != "mcap" {
                return Err(bad(format!(
                    "its storage is {storage:?}; hpano reads MCAP bags (convert with `ros2 bag convert`)"
                )));
            }
            (storage, files, false)
        }
        Err(err) if err.kind() == std::io::ErrorKind::NotFound => {
            let mut files: Vec<String> = std::fs::read_dir(dir)
                .map_err(|err| Error::io(dir, err))?
                .filter_map(|entry| entry.ok())
                .map(|entry| entry.file_name().to_string_lossy().into_owned())
                .filter(|name| name.ends_with(".mcap"))
                .collect();
            if files.is_empty() {
                return Err(bad("neither a metadata.yaml nor .mcap files: not a rosbag2 bag folder".into()));
            }
            files.sort();
            (String::new(), files, true)
        }
        Err(err) => return Err(Error::io(metadata_path, err)),
    };
    if files.len() > u16::MAX as usize {
        return Err(bad(format!("{} parts, more than {}", files.len(), u16::MAX)));
    }
    let mut bag = BagInfo { dir: dir.to_owned(), storage, parts: Vec::new(), listed_by_name };
    let mut indexes: Vec<PartIndex> = Vec::new();
    for file in files {
        let path = dir.join(&file);
        let (status, index) = if !path.is_file() {
            (PartStatus::Missing, None)
        } else {
            match super::index_file(&path, options, indexes.len() as u16) {
                Ok(index) => (PartStatus::Read, Some(index)),
                Err(err) if options.strict => return Err(err),
                Err(err) => (PartStatus::Unreadable { reason: err.to_string() }, None),
            }
        };
        let bytes = std::fs::metadata(&path).map_or(0, |m| m.len());
        let message_count = index.as_ref().map_or(0, |i| i.messages.values().map(|m| m.len() as u64).sum());
        // Reports name parts by file name (metadata.yaml gives bare names; a path keeps its last part).
        let name = part_name(Path::new(&file));
        bag.parts.push(PartReport {
            file: name,
            status,
            bytes,
            indexed_by: None,
            message_count,
            damage: Vec::new(),
        });
        indexes.extend(index);
    }
    if options.strict
        && let Some(missing) = bag.parts.iter().find(|p| p.status == PartStatus::Missing)
    {
        return Err(bad(format!("{}, listed in metadata.yaml, is missing", missing.file)));
    }
    if indexes.is_empty() {
        let damage: Vec<String> = bag.damage().iter().map(ToString::to_string).collect();
        return Err(bad(format!("no part could be read: {}", damage.join("; "))));
    }
    Ok(Recording::assemble(Some(dir.to_owned()), indexes, Some(bag)))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The metadata.yaml rosbag2 (Jazzy) writes, trimmed to what we read and a little more.
    const METADATA: &str = "rosbag2_bagfile_information:
  version: 9
  storage_identifier: mcap
  duration:
    nanoseconds: 2000000000
  starting_time:
    nanoseconds_since_epoch: 1700000000000000000
  message_count: 40
  topics_with_message_count:
    - topic_metadata:
        name: /livox/lidar
        type: sensor_msgs/msg/PointCloud2
        serialization_format: cdr
      message_count: 20
  compression_format: \"\"
  compression_mode: \"\"
  relative_file_paths:
    - run_0.mcap
    - run_1.mcap
  files:
    - path: run_0.mcap
      message_count: 20
";

    #[test]
    fn reads_storage_and_parts_of_a_rosbag2_metadata_file() {
        let (storage, files) = parse_metadata(METADATA).unwrap();
        assert_eq!(storage, "mcap");
        assert_eq!(files, ["run_0.mcap", "run_1.mcap"]);
        assert!(parse_metadata("just: text").is_err());
        assert!(parse_metadata("rosbag2_bagfile_information: {relative_file_paths: [1, {a: b}]}").is_err());
        assert!(parse_metadata(": : :\n\t-").is_err());
    }
}
