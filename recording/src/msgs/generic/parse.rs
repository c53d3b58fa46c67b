//! Parsing `ros2msg` schema text (rosbag2's concatenated format) into a [`MsgSchema`]: definitions, array
//! suffixes, constants and defaults, nested type resolution. Must not read message bytes.

use std::{collections::HashMap, sync::Arc};

use super::{ArrayKind, BaseType, ConstantDef, FieldDef, MsgDef, MsgSchema, Prim};
use crate::msgs::schemas::short_type_name;
use crate::{Error, Result};

fn bad(schema: &str, reason: impl Into<String>) -> Error {
    Error::BadSchemaText { schema: schema.to_owned(), reason: reason.into() }
}

/// A field line before its nested type names are resolved.
struct RawField {
    name: Arc<str>,
    type_name: String,
    array: ArrayKind,
    default: Option<String>,
    line: usize,
}

struct RawDef {
    name: String,
    fields: Vec<RawField>,
    constants: Vec<ConstantDef>,
}

fn is_separator(line: &str) -> bool {
    let line = line.trim();
    line.len() >= 3 && line.bytes().all(|b| b == b'=')
}

fn parse_array_suffix(schema: &str, token: &str, line: usize) -> Result<(String, ArrayKind)> {
    let Some(open) = token.find('[') else {
        return Ok((token.to_owned(), ArrayKind::Single));
    };
    let inner = token[open + 1..]
        .strip_suffix(']')
        .ok_or_else(|| bad(schema, format!("line {line}: malformed array type {token:?}")))?;
    let parse_n = |s: &str| {
        s.trim()
            .parse::<usize>()
            .map_err(|_| bad(schema, format!("line {line}: bad array size in {token:?}")))
    };
    let kind = if inner.is_empty() {
        ArrayKind::Unbounded
    } else if let Some(n) = inner.strip_prefix("<=") {
        ArrayKind::Bounded(parse_n(n)?)
    } else {
        ArrayKind::Fixed(parse_n(inner)?)
    };
    Ok((token[..open].to_owned(), kind))
}

fn is_identifier(s: &str) -> bool {
    let mut chars = s.chars();
    chars.next().is_some_and(|c| c.is_ascii_alphabetic())
        && chars.all(|c| c.is_ascii_alphanumeric() || c == '_')
}

fn parse_def(schema: &str, name: String, lines: &[(usize, &str)]) -> Result<RawDef> {
    let mut def = RawDef { name, fields: Vec::new(), constants: Vec::new() };
    for &(line_no, line) in lines {
        let text = match line.find('#') {
            Some(i) => &line[..i],
            None => line,
        }
        .trim();
        if text.is_empty() {
            continue;
        }
        let (type_token, rest) = text.split_once(char::is_whitespace).ok_or_else(|| {
            bad(schema, format!("line {line_no} of {}: {text:?} has a type but no name", def.name))
        })?;
        let rest = rest.trim();
        if let Some((name, value)) = rest.split_once('=')
            && is_identifier(name.trim())
        {
            def.constants.push(ConstantDef {
                type_name: type_token.to_owned(),
                name: name.trim().to_owned(),
                value: value.trim().to_owned(),
            });
            continue;
        }
        let (name, default) = match rest.split_once(char::is_whitespace) {
            Some((name, default)) => (name, Some(default.trim().to_owned())),
            None => (rest, None),
        };
        if !is_identifier(name) {
            return Err(bad(schema, format!("line {line_no} of {}: bad field name {name:?}", def.name)));
        }
        let (type_name, array) = parse_array_suffix(schema, type_token, line_no)?;
        def.fields.push(RawField { name: name.into(), type_name, array, default, line: line_no });
    }
    Ok(def)
}

impl MsgSchema {
    /// Parses the schema text of `schema_name` (`pkg/msg/Name` or `pkg/Name`): the top-level definition,
    /// then dependency blocks each introduced by a line of `=` and `MSG: pkg/Name`.
    pub fn parse(schema_name: &str, text: &str) -> Result<Self> {
        let mut blocks: Vec<(String, Vec<(usize, &str)>)> =
            vec![(short_type_name(schema_name).into_owned(), vec![])];
        let mut lines = text.lines().enumerate().map(|(i, l)| (i + 1, l)).peekable();
        while let Some((line_no, line)) = lines.next() {
            if is_separator(line) {
                let Some((header_no, header)) = lines.next() else { break };
                let header = header.trim();
                let Some(name) = header.strip_prefix("MSG:") else {
                    return Err(bad(
                        schema_name,
                        format!("line {header_no}: expected `MSG: pkg/Name`, found {header:?}"),
                    ));
                };
                blocks.push((short_type_name(name.trim()).into_owned(), vec![]));
            } else if let Some(block) = blocks.last_mut() {
                block.1.push((line_no, line));
            }
        }
        let raw: Vec<RawDef> = blocks
            .into_iter()
            .map(|(name, lines)| parse_def(schema_name, name, &lines))
            .collect::<Result<_>>()?;

        let index: HashMap<&str, usize> = raw.iter().enumerate().map(|(i, d)| (d.name.as_str(), i)).collect();
        let resolve = |def: &RawDef, type_name: &str| -> Option<usize> {
            if type_name.contains('/') {
                return index.get(short_type_name(type_name).as_ref()).copied();
            }
            let package = def.name.split_once('/').map_or("", |(p, _)| p);
            if let Some(&i) = index.get(format!("{package}/{type_name}").as_str()) {
                return Some(i);
            }
            if type_name == "Header"
                && let Some(&i) = index.get("std_msgs/Header")
            {
                return Some(i);
            }
            let mut matches =
                raw.iter().enumerate().filter(|(_, d)| d.name.rsplit('/').next() == Some(type_name));
            match (matches.next(), matches.next()) {
                (Some((i, _)), None) => Some(i),
                _ => None,
            }
        };

        let mut defs = Vec::with_capacity(raw.len());
        for def in &raw {
            let mut fields = Vec::with_capacity(def.fields.len());
            for field in &def.fields {
                let base = if let Some(prim) = Prim::from_name(&field.type_name) {
                    BaseType::Prim(prim)
                } else if field.type_name == "string" {
                    BaseType::String { max_len: None }
                } else if let Some(bound) = field.type_name.strip_prefix("string<=") {
                    let max_len = bound.parse().map_err(|_| {
                        bad(
                            schema_name,
                            format!("line {}: bad string bound {:?}", field.line, field.type_name),
                        )
                    })?;
                    BaseType::String { max_len: Some(max_len) }
                } else if field.type_name == "wstring" || field.type_name.starts_with("wstring<=") {
                    return Err(bad(
                        schema_name,
                        format!("line {}: wstring fields are not supported", field.line),
                    ));
                } else {
                    let i = resolve(def, &field.type_name).ok_or_else(|| {
                        bad(
                            schema_name,
                            format!(
                                "type {:?} of field {}.{} is not defined",
                                field.type_name, def.name, field.name
                            ),
                        )
                    })?;
                    BaseType::Msg(i)
                };
                fields.push(FieldDef {
                    name: field.name.clone(),
                    base,
                    array: field.array,
                    default: field.default.clone(),
                });
            }
            defs.push(MsgDef { name: def.name.as_str().into(), fields, constants: def.constants.clone() });
        }
        Ok(Self { defs, root: 0 })
    }

    pub fn root_def(&self) -> &MsgDef {
        &self.defs[self.root]
    }
}
