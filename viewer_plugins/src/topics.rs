//! Topics view: every channel with its type, encodings, count and rate, and the current message of the
//! selected topic as a field tree (the generic `ros2msg` decoder's). The app decodes; this only shows.

use std::sync::Arc;

use egui::Ui;
use recording::msgs::generic::{FieldTree, Value};
use serde::{Deserialize, Serialize};

use crate::context::{RecordingInfo, ViewerContext};
use crate::{ViewerPlugin, serde_settings};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct TopicsSettings {
    /// Array items shown per array before "...".
    pub max_items: usize,
    pub filter: String,
}

impl Default for TopicsSettings {
    fn default() -> Self {
        Self { max_items: 16, filter: String::new() }
    }
}

/// One line of the channel table.
#[derive(Clone, Debug, PartialEq)]
pub struct TopicLine {
    pub topic: String,
    pub type_name: String,
    pub encodings: String,
    pub count: u64,
    pub rate: String,
}

/// One line of a flattened field tree.
#[derive(Clone, Debug, PartialEq)]
pub struct TreeLine {
    pub depth: usize,
    pub name: String,
    /// Leaf value, or a summary (`[3 items]`, `pkg/Type`) for containers.
    pub value: String,
}

#[derive(Clone, Debug, Default)]
pub struct TopicsDrawables {
    pub lines: Vec<TopicLine>,
    pub inspected: Option<Result<Vec<TreeLine>, Arc<recording::Error>>>,
}

/// A leaf's text, or a container's summary.
pub fn value_text(value: &Value) -> String {
    match value {
        Value::Bool(v) => v.to_string(),
        Value::String(s) => format!("{s:?}"),
        Value::Bytes(b) => {
            let head: Vec<String> = b.head.iter().take(8).map(|x| format!("{x:02x}")).collect();
            format!("{} bytes [{}{}]", b.len, head.join(" "), if b.len > 8 { " ..." } else { "" })
        }
        Value::Array(a) => format!("[{} items]", a.len),
        Value::Struct(t) => t.type_name.to_string(),
        Value::F32(v) => format!("{v}"),
        Value::F64(v) => format!("{v}"),
        other => other.as_int().map_or_else(|| format!("{other:?}"), |i| i.to_string()),
    }
}

/// The tree as indented lines, arrays cut at `max_items`.
pub fn flatten(tree: &FieldTree, max_items: usize) -> Vec<TreeLine> {
    fn walk(name: String, value: &Value, depth: usize, max_items: usize, out: &mut Vec<TreeLine>) {
        out.push(TreeLine { depth, name, value: value_text(value) });
        match value {
            Value::Struct(t) => {
                for f in &t.fields {
                    walk(f.name.to_string(), &f.value, depth + 1, max_items, out);
                }
            }
            Value::Array(a) => {
                for (k, item) in a.items.iter().take(max_items).enumerate() {
                    walk(format!("[{k}]"), item, depth + 1, max_items, out);
                }
                if a.len > max_items.min(a.items.len()) {
                    out.push(TreeLine {
                        depth: depth + 1,
                        name: "...".into(),
                        value: format!("{} more", a.len - max_items.min(a.items.len())),
                    });
                }
            }
            _ => {}
        }
    }
    let mut out = Vec::new();
    for f in &tree.fields {
        walk(f.name.to_string(), &f.value, 0, max_items, &mut out);
    }
    out
}

/// Table lines (filtered by topic substring) and the inspected message's lines (pure).
pub fn prepare(info: &RecordingInfo, settings: &TopicsSettings) -> TopicsDrawables {
    let filter = settings.filter.to_lowercase();
    let lines = info
        .topics
        .iter()
        .filter(|t| filter.is_empty() || t.topic.to_lowercase().contains(&filter))
        .map(|t| TopicLine {
            topic: t.topic.clone(),
            type_name: if t.schema_name.is_empty() { "(no schema)".into() } else { t.schema_name.clone() },
            encodings: format!(
                "{} / {}",
                t.message_encoding,
                if t.schema_encoding.is_empty() { "-" } else { &t.schema_encoding }
            ),
            count: t.message_count,
            rate: t.rate_hz.map_or_else(|| "-".into(), |r| format!("{r:.1} Hz")),
        })
        .collect();
    let inspected = info
        .inspected
        .as_ref()
        .map(|m| m.tree.as_ref().map(|t| flatten(t, settings.max_items)).map_err(Clone::clone));
    TopicsDrawables { lines, inspected }
}

#[derive(Debug, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct TopicsPlugin {
    pub settings: TopicsSettings,
}

fn tree_ui(ui: &mut Ui, name: &str, value: &Value, max_items: usize, id: egui::Id) {
    match value {
        Value::Struct(t) => {
            egui::CollapsingHeader::new(format!("{name}: {}", t.type_name))
                .id_salt(id)
                .default_open(id_depth(name))
                .show(ui, |ui| {
                    for (k, f) in t.fields.iter().enumerate() {
                        tree_ui(ui, &f.name, &f.value, max_items, id.with(k));
                    }
                });
        }
        Value::Array(a) if !a.items.is_empty() => {
            egui::CollapsingHeader::new(format!("{name}: [{} items]", a.len)).id_salt(id).show(ui, |ui| {
                for (k, item) in a.items.iter().take(max_items).enumerate() {
                    tree_ui(ui, &format!("[{k}]"), item, max_items, id.with(k));
                }
                if a.len > max_items {
                    ui.label(format!("... {} more", a.len - max_items));
                }
            });
        }
        leaf => {
            ui.label(format!("{name}: {}", value_text(leaf)));
        }
    }
}

fn id_depth(name: &str) -> bool {
    name == "header"
}

impl ViewerPlugin for TopicsPlugin {
    fn id(&self) -> &'static str {
        "topics"
    }

    fn name(&self) -> &'static str {
        "Topics"
    }

    serde_settings!();

    fn ui(&mut self, ui: &mut Ui, ctx: &mut ViewerContext<'_>) {
        ui.horizontal(|ui| {
            let label = ui.label("filter");
            ui.text_edit_singleline(&mut self.settings.filter).labelled_by(label.id);
        });
        let d = prepare(ctx.recording, &self.settings);
        if d.lines.is_empty() {
            ui.label("no topics");
        }
        egui::ScrollArea::vertical().id_salt("topics_table").max_height(ui.available_height() * 0.45).show(
            ui,
            |ui| {
                egui::Grid::new("topics_grid").striped(true).num_columns(4).show(ui, |ui| {
                    for header in ["topic", "type", "count", "rate"] {
                        ui.strong(header);
                    }
                    ui.end_row();
                    for line in &d.lines {
                        let selected = ctx.selection.inspect_topic.as_deref() == Some(line.topic.as_str());
                        if ui.selectable_label(selected, &line.topic).on_hover_text(&line.encodings).clicked()
                        {
                            ctx.selection.inspect_topic = (!selected).then(|| line.topic.clone());
                        }
                        ui.label(&line.type_name).on_hover_text(&line.encodings);
                        ui.label(line.count.to_string());
                        ui.label(&line.rate);
                        ui.end_row();
                    }
                });
            },
        );
        ui.separator();
        match (&ctx.selection.inspect_topic, &ctx.recording.inspected) {
            (None, _) => {
                ui.label("select a topic to inspect its current message");
            }
            (Some(topic), Some(m)) if &m.topic == topic => {
                let first_ns = ctx.timeline.stamps_ns.first().copied().unwrap_or(m.log_time_ns);
                let seconds = (m.log_time_ns as i128 - first_ns as i128) as f64 * 1e-9;
                ui.label(format!("{topic}: message at {seconds:.3} s"));
                egui::ScrollArea::vertical().id_salt("topics_tree").show(ui, |ui| match &m.tree {
                    Ok(tree) => {
                        for (k, f) in tree.fields.iter().enumerate() {
                            tree_ui(
                                ui,
                                &f.name,
                                &f.value,
                                self.settings.max_items,
                                ui.scope_id().with("topic_tree").with(k),
                            );
                        }
                    }
                    Err(err) => {
                        ui.colored_label(egui::Color32::LIGHT_RED, err.to_string());
                    }
                });
            }
            (Some(topic), _) => {
                ui.label(format!("{topic}: no message at or before this time"));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::context::{InspectedMessage, TopicRow};
    use recording::msgs::generic::{ArrayValue, Field};

    fn tree() -> FieldTree {
        let header = FieldTree {
            type_name: Arc::from("std_msgs/Header"),
            fields: vec![Field { name: Arc::from("frame_id"), value: Value::String("pano".into()) }],
        };
        FieldTree {
            type_name: Arc::from("pkg/Thing"),
            fields: vec![
                Field { name: Arc::from("header"), value: Value::Struct(header) },
                Field {
                    name: Arc::from("xs"),
                    value: Value::Array(ArrayValue {
                        len: 5,
                        items: vec![Value::U32(1), Value::U32(2), Value::U32(3)],
                    }),
                },
                Field { name: Arc::from("ok"), value: Value::Bool(true) },
            ],
        }
    }

    #[test]
    fn flattens_with_depth_and_truncates_arrays() {
        let lines = flatten(&tree(), 2);
        let text: Vec<String> =
            lines.iter().map(|l| format!("{}{}={}", " ".repeat(l.depth), l.name, l.value)).collect();
        assert_eq!(
            text,
            [
                "header=std_msgs/Header",
                " frame_id=\"pano\"",
                "xs=[5 items]",
                " [0]=1",
                " [1]=2",
                " ...=3 more",
                "ok=true"
            ]
        );
    }

    #[test]
    fn table_filters_and_formats() {
        let row = |topic: &str, rate| TopicRow {
            topic: topic.into(),
            schema_name: "sensor_msgs/msg/PointCloud2".into(),
            schema_encoding: "ros2msg".into(),
            message_encoding: "cdr".into(),
            message_count: 3,
            rate_hz: rate,
            stamps_ns: vec![],
        };
        let info = RecordingInfo {
            topics: vec![row("/livox/lidar", Some(10.0)), row("/tf_static", None)],
            inspected: Some(InspectedMessage {
                topic: "/tf_static".into(),
                log_time_ns: 0,
                tree: Err(Arc::new(recording::Error::InvalidValue {
                    what: "tf".into(),
                    value: "bad".into(),
                })),
            }),
            ..Default::default()
        };
        let d = prepare(&info, &TopicsSettings { filter: "LIVOX".into(), ..Default::default() });
        assert_eq!(d.lines.len(), 1);
        assert_eq!(d.lines[0].rate, "10.0 Hz");
        assert_eq!(d.lines[0].encodings, "cdr / ros2msg");
        let inspected = d.inspected.map(|tree| tree.map_err(|e| e.to_string()));
        assert_eq!(inspected, Some(Err("tf: invalid value bad".into())));
        assert_eq!(prepare(&info, &TopicsSettings::default()).lines[1].rate, "-");
    }
}
