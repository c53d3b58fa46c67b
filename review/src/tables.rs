//! `runs.parquet` and `frames.parquet` (schema version 1, docs/review.md): the columns, in the order of the
//! fields of `RunRow` and `FrameRow`, written with the parquet crate's column writer and read back. Files only.

use std::path::Path;
use std::sync::Arc;

use parquet::basic::{Compression, ZstdLevel};
use parquet::data_type::{ByteArray, ByteArrayType, DoubleType, Int32Type, Int64Type};
use parquet::file::properties::WriterProperties;
use parquet::file::reader::FileReader as _;
use parquet::file::serialized_reader::SerializedFileReader;
use parquet::file::writer::SerializedFileWriter;
use parquet::record::Field;
use parquet::schema::parser::parse_message_type;
use serde::Serialize;
use serde::de::DeserializeOwned;
use serde_json::{Map, Value};

use crate::parts::write_atomically;
use crate::run::{FrameRow, RunRow};
use crate::{Error, Result};

/// A column's physical type, and how a row's JSON field maps onto it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    /// u32 -> INT32.
    Int32,
    /// u64 -> INT64 (ns stamps fit until 2262).
    Int64,
    Double,
    Utf8,
    /// A list of strings, joined by this separator into one UTF8 value ("" for none).
    Joined(char),
}

/// One column: its name (the struct field's), type, and whether it may be null (an `Option` field).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Column {
    pub name: &'static str,
    pub kind: Kind,
    pub nullable: bool,
}

const fn col(name: &'static str, kind: Kind, nullable: bool) -> Column {
    Column { name, kind, nullable }
}

use Kind::{Double, Int32, Int64, Joined, Utf8};

/// The columns of `runs.parquet`.
pub const RUN_COLUMNS: &[Column] = &[
    col("schema_version", Int32, false),
    col("run_id", Utf8, false),
    col("path", Utf8, false),
    col("file_bytes", Int64, false),
    col("error", Utf8, true),
    col("damage", Joined('\n'), false),
    col("indexed_by", Utf8, true),
    col("bag_parts", Int32, true),
    col("start_ns", Int64, true),
    col("duration_s", Double, false),
    col("frames", Int32, false),
    col("scans", Int32, false),
    col("pano_topic", Utf8, true),
    col("lidar_topic", Utf8, true),
    col("pano_rate_hz", Double, true),
    col("lidar_rate_hz", Double, true),
    col("pano_max_gap_ms", Double, true),
    col("lidar_max_gap_ms", Double, true),
    col("pano_dropped", Int64, false),
    col("lidar_dropped", Int64, false),
    col("offset_ms_median", Double, true),
    col("offset_ms_max_abs", Double, true),
    col("points_per_scan_median", Double, true),
    col("nid_median", Double, true),
    col("extrinsic_offset_deg", Double, true),
    col("drift_deg", Double, true),
    col("refine_rotation_deg", Double, true),
    col("refine_translation_m", Double, true),
    col("refine_rotation_sd_deg", Double, true),
    col("refine_translation_sd_m", Double, true),
    col("refine_nid_before", Double, true),
    col("refine_nid_after", Double, true),
    col("model", Utf8, true),
    col("accuracy", Double, true),
    col("miou", Double, true),
    col("flags", Joined(','), false),
    col("review_seconds", Double, false),
    col("hpano_version", Utf8, false),
];

/// The columns of `frames.parquet`.
pub const FRAME_COLUMNS: &[Column] = &[
    col("run_id", Utf8, false),
    col("frame", Int32, false),
    col("stamp_ns", Int64, false),
    col("time_s", Double, false),
    col("gap_before_ms", Double, true),
    col("dropped_before", Int32, false),
    col("offset_ms", Double, true),
    col("points", Int32, true),
    col("nid", Double, true),
    col("extrinsic_offset_deg", Double, true),
    col("drift_deg", Double, true),
    col("accuracy", Double, true),
    col("miou", Double, true),
    col("flags", Joined(','), false),
];

/// The Parquet message type of `columns`, e.g. `message runs { REQUIRED INT32 schema_version; ... }`.
pub fn schema_text(name: &str, columns: &[Column]) -> String {
    let mut text = format!("message {name} {{\n");
    for c in columns {
        let repetition = if c.nullable { "OPTIONAL" } else { "REQUIRED" };
        let physical = match c.kind {
            Int32 => "INT32",
            Int64 => "INT64",
            Double => "DOUBLE",
            Utf8 | Joined(_) => "BINARY",
        };
        let logical = if matches!(c.kind, Utf8 | Joined(_)) { " (STRING)" } else { "" };
        text.push_str(&format!("  {repetition} {physical} {}{logical};\n", c.name));
    }
    text.push('}');
    text
}

/// Writes `runs` to `path` (atomically), one row group.
pub fn write_runs(path: &Path, runs: &[RunRow]) -> Result<()> {
    write_table(path, "runs", RUN_COLUMNS, &[runs])
}

/// Writes `frames` to `path` (atomically), one row group per run.
pub fn write_frames(path: &Path, frames_by_run: &[&[FrameRow]]) -> Result<()> {
    write_table(path, "frames", FRAME_COLUMNS, frames_by_run)
}

pub fn read_runs(path: &Path) -> Result<Vec<RunRow>> {
    read_table(path, RUN_COLUMNS)
}

pub fn read_frames(path: &Path) -> Result<Vec<FrameRow>> {
    read_table(path, FRAME_COLUMNS)
}

fn write_table<T: Serialize>(path: &Path, name: &str, columns: &[Column], groups: &[&[T]]) -> Result<()> {
    let parquet_err = |source| Error::Parquet { path: path.to_owned(), source };
    let schema = Arc::new(parse_message_type(&schema_text(name, columns)).map_err(parquet_err)?);
    let props = Arc::new(
        WriterProperties::builder()
            .set_compression(Compression::ZSTD(ZstdLevel::try_new(3).map_err(parquet_err)?))
            .set_created_by(format!("hpano {} review", env!("CARGO_PKG_VERSION")))
            .build(),
    );
    let mut rows_json: Vec<Vec<Map<String, Value>>> = Vec::with_capacity(groups.len());
    for group in groups {
        let mut rows = Vec::with_capacity(group.len());
        for row in *group {
            match serde_json::to_value(row) {
                Ok(Value::Object(map)) => rows.push(map),
                Ok(_) => return Err(bad(path, "a row is not a JSON object")),
                Err(source) => return Err(Error::Json { path: path.to_owned(), source }),
            }
        }
        rows_json.push(rows);
    }
    let mut failure: Option<Error> = None;
    write_atomically(path, |file| {
        let result = (|| -> Result<()> {
            let mut writer = SerializedFileWriter::new(file, schema, props).map_err(parquet_err)?;
            for rows in rows_json.iter().filter(|r| !r.is_empty()) {
                let mut group = writer.next_row_group().map_err(parquet_err)?;
                for column in columns {
                    let mut out = group
                        .next_column()
                        .map_err(parquet_err)?
                        .ok_or_else(|| bad(path, "schema ended early"))?;
                    write_column(&mut out, column, rows).map_err(|e| match e {
                        ColumnError::Parquet(source) => parquet_err(source),
                        ColumnError::Value(what) => bad(path, &format!("column {}: {what}", column.name)),
                    })?;
                    out.close().map_err(parquet_err)?;
                }
                group.close().map_err(parquet_err)?;
            }
            writer.close().map_err(parquet_err)?;
            Ok(())
        })();
        result.map_err(|e| {
            failure = Some(e);
            std::io::Error::other("writing the table")
        })
    })
    .map_err(|e| failure.take().unwrap_or(e))
}

fn bad(path: &Path, what: &str) -> Error {
    Error::BadTable { path: path.to_owned(), what: what.to_owned() }
}

enum ColumnError {
    Parquet(parquet::errors::ParquetError),
    Value(String),
}

impl From<parquet::errors::ParquetError> for ColumnError {
    fn from(e: parquet::errors::ParquetError) -> Self {
        ColumnError::Parquet(e)
    }
}

fn write_column(
    out: &mut parquet::file::writer::SerializedColumnWriter<'_>,
    column: &Column,
    rows: &[Map<String, Value>],
) -> std::result::Result<(), ColumnError> {
    let values: Vec<&Value> = rows.iter().map(|r| r.get(column.name).unwrap_or(&Value::Null)).collect();
    let defs: Vec<i16> = values.iter().map(|v| i16::from(!v.is_null())).collect();
    let defs = column.nullable.then_some(defs.as_slice());
    // The values written: a nullable column's nulls are only definition levels.
    let present: Vec<&Value> = values.iter().copied().filter(|v| !(column.nullable && v.is_null())).collect();
    let missing = |v: &Value| ColumnError::Value(format!("{v} does not fit"));
    match column.kind {
        Int32 => {
            let data = present
                .iter()
                .map(|v| v.as_u64().and_then(|n| i32::try_from(n).ok()).ok_or_else(|| missing(v)))
                .collect::<std::result::Result<Vec<i32>, _>>()?;
            out.typed::<Int32Type>().write_batch(&data, defs, None)?;
        }
        Int64 => {
            let data = present
                .iter()
                .map(|v| v.as_u64().and_then(|n| i64::try_from(n).ok()).ok_or_else(|| missing(v)))
                .collect::<std::result::Result<Vec<i64>, _>>()?;
            out.typed::<Int64Type>().write_batch(&data, defs, None)?;
        }
        Double => {
            // serde_json writes a non-finite f64 as null: in a required column that is NaN.
            let data: Vec<f64> = present.iter().map(|v| v.as_f64().unwrap_or(f64::NAN)).collect();
            out.typed::<DoubleType>().write_batch(&data, defs, None)?;
        }
        Utf8 => {
            let data = present
                .iter()
                .map(|v| v.as_str().map(ByteArray::from).ok_or_else(|| missing(v)))
                .collect::<std::result::Result<Vec<ByteArray>, _>>()?;
            out.typed::<ByteArrayType>().write_batch(&data, defs, None)?;
        }
        Joined(separator) => {
            let data = present
                .iter()
                .map(|v| {
                    let items = v.as_array().ok_or_else(|| missing(v))?;
                    let texts: Option<Vec<&str>> = items.iter().map(Value::as_str).collect();
                    let texts = texts.ok_or_else(|| missing(v))?;
                    Ok(ByteArray::from(texts.join(&separator.to_string()).as_str()))
                })
                .collect::<std::result::Result<Vec<ByteArray>, ColumnError>>()?;
            out.typed::<ByteArrayType>().write_batch(&data, defs, None)?;
        }
    }
    Ok(())
}

fn read_table<T: DeserializeOwned>(path: &Path, columns: &[Column]) -> Result<Vec<T>> {
    let parquet_err = |source| Error::Parquet { path: path.to_owned(), source };
    let file = std::fs::File::open(path).map_err(Error::io(path))?;
    let reader = SerializedFileReader::new(file).map_err(parquet_err)?;
    let mut out = Vec::new();
    for row in reader.get_row_iter(None).map_err(parquet_err)? {
        let row = row.map_err(parquet_err)?;
        let mut map = Map::new();
        for (name, field) in row.get_column_iter() {
            let Some(column) = columns.iter().find(|c| c.name == name) else { continue };
            let value = match (field, column.kind) {
                (Field::Null, _) => Value::Null,
                (Field::Int(v), _) => Value::from(*v),
                (Field::Long(v), _) => Value::from(*v),
                (Field::Double(v), _) => Value::from(*v),
                (Field::Str(s), Joined(separator)) => {
                    Value::Array(s.split(separator).filter(|t| !t.is_empty()).map(Value::from).collect())
                }
                (Field::Str(s), _) => Value::from(s.as_str()),
                (other, _) => return Err(bad(path, &format!("column {name}: unexpected value {other}"))),
            };
            map.insert(name.clone(), value);
        }
        let row = serde_json::from_value(Value::Object(map))
            .map_err(|source| Error::Json { path: path.to_owned(), source })?;
        out.push(row);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::run::Flag;

    /// The column lists name exactly the rows' fields.
    #[test]
    fn columns_are_the_fields_of_the_rows() {
        let names = |v: Value| -> Vec<String> {
            let mut keys: Vec<String> = v.as_object().unwrap().keys().cloned().collect();
            keys.sort();
            keys
        };
        let sorted = |columns: &[Column]| {
            let mut n: Vec<String> = columns.iter().map(|c| c.name.to_owned()).collect();
            n.sort();
            n
        };
        assert_eq!(names(serde_json::to_value(RunRow::default()).unwrap()), sorted(RUN_COLUMNS));
        assert_eq!(names(serde_json::to_value(FrameRow::default()).unwrap()), sorted(FRAME_COLUMNS));
    }

    #[test]
    fn both_tables_round_trip_with_nulls_lists_and_extremes() {
        let dir = tempfile::tempdir().unwrap();
        let runs = vec![
            RunRow {
                schema_version: 1,
                run_id: "a.mcap-00000001".into(),
                path: "/data/a <1>.mcap".into(),
                file_bytes: u64::from(u32::MAX) * 4,
                damage: vec!["truncated at 10 of 20 bytes".into(), "chunk 3: bad CRC".into()],
                start_ns: Some(1_700_000_000_123_456_789),
                duration_s: 9.9,
                frames: 100,
                pano_rate_hz: Some(10.0),
                offset_ms_median: Some(-12.5),
                flags: vec![Flag::Damaged, Flag::ClockOffset],
                hpano_version: "0.1.0".into(),
                ..Default::default()
            },
            RunRow {
                schema_version: 1,
                run_id: "b-00000002".into(),
                error: Some("not an MCAP file".into()),
                flags: vec![Flag::Unreadable],
                ..Default::default()
            },
        ];
        let path = dir.path().join("runs.parquet");
        write_runs(&path, &runs).unwrap();
        assert_eq!(read_runs(&path).unwrap(), runs);

        let frames_a = vec![
            FrameRow { run_id: "a".into(), frame: 0, stamp_ns: 5, ..Default::default() },
            FrameRow {
                run_id: "a".into(),
                frame: 1,
                stamp_ns: 100_000_005,
                time_s: 0.1,
                gap_before_ms: Some(100.0),
                offset_ms: Some(25.0),
                points: Some(20_000),
                drift_deg: Some(0.4),
                flags: vec![Flag::ClockOffset, Flag::Drift],
                ..Default::default()
            },
        ];
        let frames_b = vec![FrameRow { run_id: "b".into(), frame: 0, ..Default::default() }];
        let path = dir.path().join("frames.parquet");
        write_frames(&path, &[&frames_a, &[], &frames_b]).unwrap();
        let back = read_frames(&path).unwrap();
        assert_eq!(back, [frames_a, frames_b].concat());
    }

    #[test]
    fn a_value_that_does_not_fit_is_an_error_and_leaves_no_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("runs.parquet");
        let run = RunRow { file_bytes: u64::MAX, ..Default::default() };
        let err = write_runs(&path, &[run]).unwrap_err();
        assert!(err.to_string().contains("file_bytes"), "{err}");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
    }

    #[test]
    fn the_schema_text_parses() {
        for (name, columns) in [("runs", RUN_COLUMNS), ("frames", FRAME_COLUMNS)] {
            let text = schema_text(name, columns);
            assert!(parse_message_type(&text).is_ok(), "{text}");
        }
        assert!(schema_text("frames", FRAME_COLUMNS).contains("OPTIONAL DOUBLE offset_ms;"));
    }
}
