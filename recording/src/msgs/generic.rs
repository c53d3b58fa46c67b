//! A generic ROS 2 decoder: parses any `ros2msg` schema text (rosbag2 format) and decodes CDR messages of it
//! into a `FieldTree` for the message inspector. Must not special-case message types (ros2.rs does that).

use std::collections::HashMap;
use std::fmt;
use std::sync::Arc;

use crate::msgs::cdr::{CdrReader, Primitive};
use crate::msgs::schemas::short_type_name;
use crate::{Error, Result};

/// Nesting deeper than this is rejected (a recursive schema would otherwise recurse without end).
pub const MAX_DEPTH: usize = 64;

/// A builtin fixed-size type.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Prim {
    Bool,
    /// `byte` (octet).
    Byte,
    /// `char` (ROS 2: an unsigned 8-bit value).
    Char,
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    I64,
    U64,
    F32,
    F64,
}

impl Prim {
    fn from_name(name: &str) -> Option<Self> {
        Some(match name {
            "bool" => Prim::Bool,
            "byte" => Prim::Byte,
            "char" => Prim::Char,
            "int8" => Prim::I8,
            "uint8" => Prim::U8,
            "int16" => Prim::I16,
            "uint16" => Prim::U16,
            "int32" => Prim::I32,
            "uint32" => Prim::U32,
            "int64" => Prim::I64,
            "uint64" => Prim::U64,
            "float32" => Prim::F32,
            "float64" => Prim::F64,
            _ => return None,
        })
    }

    pub fn size(self) -> usize {
        match self {
            Prim::Bool | Prim::Byte | Prim::Char | Prim::I8 | Prim::U8 => 1,
            Prim::I16 | Prim::U16 => 2,
            Prim::I32 | Prim::U32 | Prim::F32 => 4,
            Prim::I64 | Prim::U64 | Prim::F64 => 8,
        }
    }

    /// Arrays of these are kept as a [`ByteSummary`].
    fn is_byte_like(self) -> bool {
        matches!(self, Prim::Byte | Prim::Char | Prim::U8)
    }

    /// The value from exactly `size()` bytes.
    fn value(self, bytes: &[u8], big_endian: bool) -> Value {
        fn get<T: Primitive>(bytes: &[u8], big_endian: bool) -> T {
            T::from_bytes(bytes, big_endian)
        }
        match self {
            Prim::Bool => Value::Bool(get::<u8>(bytes, big_endian) != 0),
            Prim::Byte | Prim::Char | Prim::U8 => Value::U8(get(bytes, big_endian)),
            Prim::I8 => Value::I8(get(bytes, big_endian)),
            Prim::I16 => Value::I16(get(bytes, big_endian)),
            Prim::U16 => Value::U16(get(bytes, big_endian)),
            Prim::I32 => Value::I32(get(bytes, big_endian)),
            Prim::U32 => Value::U32(get(bytes, big_endian)),
            Prim::I64 => Value::I64(get(bytes, big_endian)),
            Prim::U64 => Value::U64(get(bytes, big_endian)),
            Prim::F32 => Value::F32(get(bytes, big_endian)),
            Prim::F64 => Value::F64(get(bytes, big_endian)),
        }
    }
}

/// The element type of a field.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum BaseType {
    Prim(Prim),
    /// `string` or `string<=N`.
    String {
        max_len: Option<usize>,
    },
    /// A nested message: index into [`MsgSchema::defs`].
    Msg(usize),
}

/// How many elements a field holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ArrayKind {
    Single,
    /// `T[N]`: exactly N, no count on the wire.
    Fixed(usize),
    /// `T[<=N]`: a sequence of at most N.
    Bounded(usize),
    /// `T[]`.
    Unbounded,
}

#[derive(Clone, Debug, PartialEq)]
pub struct FieldDef {
    pub name: Arc<str>,
    pub base: BaseType,
    pub array: ArrayKind,
    /// The default value as written in the schema (not on the wire).
    pub default: Option<String>,
}

/// `TYPE NAME=VALUE`: part of the schema, never on the wire.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ConstantDef {
    pub type_name: String,
    pub name: String,
    pub value: String,
}

#[derive(Clone, Debug, PartialEq)]
pub struct MsgDef {
    /// `pkg/Name`.
    pub name: Arc<str>,
    pub fields: Vec<FieldDef>,
    pub constants: Vec<ConstantDef>,
}

/// A parsed `ros2msg` schema: the top-level type and every definition it depends on.
#[derive(Clone, Debug, PartialEq)]
pub struct MsgSchema {
    pub defs: Vec<MsgDef>,
    /// Index of the top-level definition in `defs`.
    pub root: usize,
}

/// How much of big arrays a decoded tree keeps (the rest is read past, not stored).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Limits {
    /// Elements kept per array; [`ArrayValue::len`] still says how many there were.
    pub max_array_items: usize,
    /// Leading bytes kept of a `uint8[]` / `byte[]` / `char[]`.
    pub max_bytes_head: usize,
}

impl Default for Limits {
    fn default() -> Self {
        Self { max_array_items: 1024, max_bytes_head: 64 }
    }
}

/// A decoded message (or nested message): its fields in schema order.
#[derive(Clone, Debug, PartialEq)]
pub struct FieldTree {
    /// `pkg/Name`.
    pub type_name: Arc<str>,
    pub fields: Vec<Field>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Field {
    pub name: Arc<str>,
    pub value: Value,
}

/// A byte array, summarised: its length and its first bytes.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ByteSummary {
    pub len: usize,
    pub head: Vec<u8>,
}

/// An array: its length and its first `items.len()` elements.
#[derive(Clone, Debug, PartialEq)]
pub struct ArrayValue {
    pub len: usize,
    pub items: Vec<Value>,
}

#[derive(Clone, Debug, PartialEq)]
pub enum Value {
    Bool(bool),
    I8(i8),
    U8(u8),
    I16(i16),
    U16(u16),
    I32(i32),
    U32(u32),
    I64(i64),
    U64(u64),
    F32(f32),
    F64(f64),
    String(String),
    Bytes(ByteSummary),
    Array(ArrayValue),
    Struct(FieldTree),
}

impl Value {
    /// Any number (or bool) as f64.
    pub fn as_f64(&self) -> Option<f64> {
        Some(match *self {
            Value::Bool(v) => f64::from(u8::from(v)),
            Value::I8(v) => v.into(),
            Value::U8(v) => v.into(),
            Value::I16(v) => v.into(),
            Value::U16(v) => v.into(),
            Value::I32(v) => v.into(),
            Value::U32(v) => v.into(),
            Value::I64(v) => v as f64,
            Value::U64(v) => v as f64,
            Value::F32(v) => v.into(),
            Value::F64(v) => v,
            _ => return None,
        })
    }

    /// An integer (or bool) as i128, exact for every integer type.
    pub fn as_int(&self) -> Option<i128> {
        Some(match *self {
            Value::Bool(v) => v.into(),
            Value::I8(v) => v.into(),
            Value::U8(v) => v.into(),
            Value::I16(v) => v.into(),
            Value::U16(v) => v.into(),
            Value::I32(v) => v.into(),
            Value::U32(v) => v.into(),
            Value::I64(v) => v.into(),
            Value::U64(v) => v.into(),
            _ => return None,
        })
    }

    pub fn as_str(&self) -> Option<&str> {
        match self {
            Value::String(s) => Some(s),
            _ => None,
        }
    }

    pub fn as_struct(&self) -> Option<&FieldTree> {
        match self {
            Value::Struct(tree) => Some(tree),
            _ => None,
        }
    }
}

impl FieldTree {
    pub fn field(&self, name: &str) -> Option<&Value> {
        self.fields.iter().find(|f| &*f.name == name).map(|f| &f.value)
    }

    /// A value by path: `header.stamp.sec`, `transforms[0].child_frame_id`, `data[3]` (a byte).
    pub fn get(&self, path: &str) -> Option<&Value> {
        let mut segments = path.split('.');
        let mut value = self.get_segment(segments.next()?)?;
        for segment in segments {
            value = value.as_struct()?.get_segment(segment)?;
        }
        Some(value)
    }

    fn get_segment(&self, segment: &str) -> Option<&Value> {
        let (name, indices) = match segment.find('[') {
            Some(i) => (&segment[..i], &segment[i..]),
            None => (segment, ""),
        };
        let mut value = self.field(name)?;
        for index in indices.split_terminator(']') {
            let index: usize = index.strip_prefix('[')?.parse().ok()?;
            value = match value {
                Value::Array(array) => array.items.get(index)?,
                _ => return None,
            };
        }
        Some(value)
    }

    fn write_indented(&self, f: &mut fmt::Formatter<'_>, indent: usize) -> fmt::Result {
        for Field { name, value } in &self.fields {
            write!(f, "{:indent$}{name}:", "")?;
            value.write_indented(f, indent)?;
        }
        Ok(())
    }
}

impl Value {
    fn scalar_text(&self) -> String {
        match self {
            Value::Bool(v) => v.to_string(),
            Value::String(s) => format!("{s:?}"),
            Value::Bytes(ByteSummary { len, head }) => {
                let more = if *len > head.len() { " ..." } else { "" };
                format!("<{len} bytes: {head:02x?}{more}>")
            }
            Value::F32(v) => v.to_string(),
            Value::F64(v) => v.to_string(),
            Value::Array(ArrayValue { len, .. }) => format!("<{len} items>"),
            Value::Struct(tree) => format!("<{}>", tree.type_name),
            other => other.as_int().map(|v| v.to_string()).unwrap_or_default(),
        }
    }

    fn write_indented(&self, f: &mut fmt::Formatter<'_>, indent: usize) -> fmt::Result {
        match self {
            Value::Struct(tree) => {
                writeln!(f)?;
                tree.write_indented(f, indent + 2)
            }
            Value::Array(ArrayValue { len, items })
                if items.iter().any(|v| matches!(v, Value::Struct(_) | Value::Array(_))) =>
            {
                writeln!(f, " ({len} items)")?;
                for (i, item) in items.iter().enumerate() {
                    write!(f, "{:w$}[{i}]:", "", w = indent + 2)?;
                    item.write_indented(f, indent + 2)?;
                }
                Ok(())
            }
            Value::Array(ArrayValue { len, items }) => {
                let texts: Vec<String> = items.iter().map(Value::scalar_text).collect();
                let more = if *len > items.len() { format!(", ... ({len} total)") } else { String::new() };
                writeln!(f, " [{}{more}]", texts.join(", "))
            }
            scalar => writeln!(f, " {}", scalar.scalar_text()),
        }
    }
}

impl fmt::Display for FieldTree {
    /// YAML-like text, one field per line.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.write_indented(f, 0)
    }
}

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

    /// Decodes one CDR message (encapsulation header included) with the default [`Limits`].
    pub fn decode(&self, data: &[u8]) -> Result<FieldTree> {
        self.decode_with(data, &Limits::default())
    }

    pub fn decode_with(&self, data: &[u8], limits: &Limits) -> Result<FieldTree> {
        let mut r = CdrReader::new(data)?;
        let tree = Decoder { schema: self, limits }.read_struct(&mut r, self.root, 0, true)?;
        Ok(tree.expect("keep = true always yields a tree"))
    }
}

struct Decoder<'s> {
    schema: &'s MsgSchema,
    limits: &'s Limits,
}

impl Decoder<'_> {
    /// Reads one struct; builds it only when `keep` (otherwise just reads past it).
    fn read_struct(
        &self,
        r: &mut CdrReader<'_>,
        def: usize,
        depth: usize,
        keep: bool,
    ) -> Result<Option<FieldTree>> {
        let def = &self.schema.defs[def];
        if depth > MAX_DEPTH {
            return Err(Error::InvalidValue {
                what: format!("{} nesting (recursive schema?)", def.name),
                value: format!("deeper than {MAX_DEPTH}"),
            });
        }
        if def.fields.is_empty() {
            // rosidl gives an empty message one `uint8 structure_needs_at_least_one_member`.
            r.read_u8(&def.name)?;
        }
        let mut fields = Vec::with_capacity(if keep { def.fields.len() } else { 0 });
        for field in &def.fields {
            let value = self.read_field(r, &def.name, field, depth, keep)?;
            if let Some(value) = value {
                fields.push(Field { name: field.name.clone(), value });
            }
        }
        Ok(keep.then(|| FieldTree { type_name: def.name.clone(), fields }))
    }

    fn read_field(
        &self,
        r: &mut CdrReader<'_>,
        def_name: &str,
        field: &FieldDef,
        depth: usize,
        keep: bool,
    ) -> Result<Option<Value>> {
        let what = || format!("{def_name}.{}", field.name);
        let count = match field.array {
            ArrayKind::Single => return self.read_element(r, field, &field.name, depth, keep),
            ArrayKind::Fixed(n) => {
                let needed = n.saturating_mul(self.min_size(&field.base, 0));
                if needed > r.remaining() {
                    return Err(Error::Truncated {
                        what: what(),
                        offset: r.position() + crate::msgs::cdr::ENCAPSULATION_LEN,
                        needed,
                        len: r.position() + r.remaining() + crate::msgs::cdr::ENCAPSULATION_LEN,
                    });
                }
                n
            }
            ArrayKind::Bounded(_) | ArrayKind::Unbounded => {
                r.read_sequence_len(self.min_size(&field.base, 0), &what())?
            }
        };
        if let ArrayKind::Bounded(max) = field.array
            && count > max
        {
            return Err(Error::InvalidValue {
                what: format!("{} (bounded to {max})", what()),
                value: count.to_string(),
            });
        }
        if let BaseType::Prim(prim) = field.base {
            // Fixed-size elements: one alignment, one bounds check, convert only what is kept.
            if count > 0 {
                r.align(prim.size(), &field.name)?;
            }
            let bytes = r.take(count.saturating_mul(prim.size()), &field.name)?;
            if !keep {
                return Ok(None);
            }
            if prim.is_byte_like() {
                let head = bytes[..bytes.len().min(self.limits.max_bytes_head)].to_vec();
                return Ok(Some(Value::Bytes(ByteSummary { len: count, head })));
            }
            let items = bytes
                .chunks_exact(prim.size())
                .take(self.limits.max_array_items)
                .map(|chunk| prim.value(chunk, r.is_big_endian()))
                .collect();
            return Ok(Some(Value::Array(ArrayValue { len: count, items })));
        }
        let mut items = Vec::with_capacity(if keep { count.min(self.limits.max_array_items) } else { 0 });
        for i in 0..count {
            let keep_item = keep && i < self.limits.max_array_items;
            if let Some(item) = self.read_element(r, field, &field.name, depth, keep_item)? {
                items.push(item);
            }
        }
        Ok(keep.then_some(Value::Array(ArrayValue { len: count, items })))
    }

    fn read_element(
        &self,
        r: &mut CdrReader<'_>,
        field: &FieldDef,
        what: &str,
        depth: usize,
        keep: bool,
    ) -> Result<Option<Value>> {
        Ok(match &field.base {
            BaseType::Prim(prim) => {
                r.align(prim.size(), what)?;
                let bytes = r.take(prim.size(), what)?;
                keep.then(|| prim.value(bytes, r.is_big_endian()))
            }
            BaseType::String { max_len } => {
                let bytes = r.read_string_bytes(what)?;
                if let Some(max) = max_len
                    && bytes.len() > *max
                {
                    return Err(Error::InvalidValue {
                        what: format!("{what} (string bounded to {max})"),
                        value: format!("{} bytes", bytes.len()),
                    });
                }
                keep.then(|| Value::String(String::from_utf8_lossy(bytes).into_owned()))
            }
            BaseType::Msg(def) => self.read_struct(r, *def, depth + 1, keep)?.map(Value::Struct),
        })
    }

    /// A lower bound on the wire size of one element, ignoring padding (for capping counts). A struct
    /// counts at least 1 byte (an empty one carries a placeholder byte).
    fn min_size(&self, base: &BaseType, depth: usize) -> usize {
        match base {
            BaseType::Prim(prim) => prim.size(),
            BaseType::String { .. } => 4,
            BaseType::Msg(def) if depth < 8 => self.schema.defs[*def]
                .fields
                .iter()
                .map(|f| match f.array {
                    ArrayKind::Single => self.min_size(&f.base, depth + 1),
                    ArrayKind::Fixed(n) => n.saturating_mul(self.min_size(&f.base, depth + 1)),
                    ArrayKind::Bounded(_) | ArrayKind::Unbounded => 4,
                })
                .fold(0, usize::saturating_add)
                .max(1),
            BaseType::Msg(_) => 1,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msgs::cdr::CdrWriter;
    use crate::msgs::schemas;

    #[test]
    fn parses_every_schema_we_write() {
        for (name, text) in schemas::ALL {
            let schema = MsgSchema::parse(name, text).unwrap_or_else(|e| panic!("{name}: {e}"));
            assert_eq!(*schema.root_def().name, *short_type_name(name));
            assert!(!schema.root_def().fields.is_empty(), "{name}");
        }
        let cloud = MsgSchema::parse("sensor_msgs/msg/PointCloud2", schemas::POINT_CLOUD2).unwrap();
        let point_field = cloud.defs.iter().find(|d| &*d.name == "sensor_msgs/PointField").unwrap();
        assert_eq!(point_field.constants.len(), 8);
        assert_eq!(
            point_field.constants[6],
            ConstantDef { type_name: "uint8".into(), name: "FLOAT32".into(), value: "7".into() }
        );
        assert_eq!(point_field.fields.len(), 4);
        let root = cloud.root_def();
        let names: Vec<&str> = root.fields.iter().map(|f| &*f.name).collect();
        assert_eq!(
            names,
            [
                "header",
                "height",
                "width",
                "fields",
                "is_bigendian",
                "point_step",
                "row_step",
                "data",
                "is_dense"
            ]
        );
        assert_eq!(root.fields[3].array, ArrayKind::Unbounded);

        let tf = MsgSchema::parse("tf2_msgs/msg/TFMessage", schemas::TF_MESSAGE).unwrap();
        let quaternion = tf.defs.iter().find(|d| &*d.name == "geometry_msgs/Quaternion").unwrap();
        assert_eq!(quaternion.fields[3].default.as_deref(), Some("1"));
        let bev = MsgSchema::parse("humanoidpano_msgs/msg/BevMap", schemas::BEV_MAP).unwrap();
        assert_eq!(bev.root_def().constants.len(), 21);
        let camera = MsgSchema::parse("sensor_msgs/msg/CameraInfo", schemas::CAMERA_INFO).unwrap();
        assert_eq!(camera.root_def().fields[5].array, ArrayKind::Fixed(9));
    }

    const CUSTOM: &str = "\
# a test type
Header header
string<=4 name        # bounded string
int16[<=3] small      # bounded sequence
char[2] letters
byte flag
float64[2] pair
Inner inner
my_pkg/msg/Inner[] inners
bool ok true
string GREETING = hello # a constant
================================================================================
MSG: my_pkg/Inner
int8 a
uint64 b
================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
";

    fn custom_message(small: &[i16], name: &str) -> Vec<u8> {
        let mut w = CdrWriter::new();
        w.write_i32(-5);
        w.write_u32(7);
        w.write_string("odom", "f").unwrap();
        w.write_string(name, "n").unwrap();
        w.write_sequence(small, "s").unwrap();
        w.write_raw(b"hi");
        w.write_u8(0xFF);
        w.write_array(&[0.5f64, -2.0]);
        w.write_i8(-3);
        w.write_u64(1 << 40);
        w.write_sequence_len(2, "inners").unwrap();
        for (a, b) in [(1i8, 2u64), (3, 4)] {
            w.write_i8(a);
            w.write_u64(b);
        }
        w.write_bool(true);
        w.into_bytes()
    }

    #[test]
    fn decodes_bounded_fixed_nested_and_short_names() {
        let schema = MsgSchema::parse("my_pkg/msg/Custom", CUSTOM).unwrap();
        assert_eq!(schema.root_def().constants[0].value, "hello");
        let tree = schema.decode(&custom_message(&[10, -20], "ab")).unwrap();
        assert_eq!(&*tree.type_name, "my_pkg/Custom");
        assert_eq!(tree.get("header.stamp.sec"), Some(&Value::I32(-5)));
        assert_eq!(tree.get("header.stamp.nanosec"), Some(&Value::U32(7)));
        assert_eq!(tree.get("header.frame_id").and_then(Value::as_str), Some("odom"));
        assert_eq!(tree.get("name").and_then(Value::as_str), Some("ab"));
        assert_eq!(tree.get("small[1]"), Some(&Value::I16(-20)));
        assert_eq!(tree.get("letters"), Some(&Value::Bytes(ByteSummary { len: 2, head: b"hi".to_vec() })));
        assert_eq!(tree.get("flag"), Some(&Value::U8(0xFF)));
        assert_eq!(tree.get("pair[1]"), Some(&Value::F64(-2.0)));
        assert_eq!(tree.get("inner.b"), Some(&Value::U64(1 << 40)));
        assert_eq!(tree.get("inners[1].a"), Some(&Value::I8(3)));
        assert_eq!(tree.get("inners[2].a"), None);
        assert_eq!(tree.get("ok"), Some(&Value::Bool(true)));
        let text = tree.to_string();
        assert!(text.contains("frame_id: \"odom\""), "{text}");
        assert!(text.contains("small: [10, -20]"), "{text}");
    }

    #[test]
    fn bounds_are_enforced() {
        let schema = MsgSchema::parse("my_pkg/Custom", CUSTOM).unwrap();
        let too_many = schema.decode(&custom_message(&[1, 2, 3, 4], "ab"));
        assert!(matches!(too_many, Err(Error::InvalidValue { .. })), "{too_many:?}");
        let too_long = schema.decode(&custom_message(&[1], "abcde"));
        assert!(matches!(too_long, Err(Error::InvalidValue { .. })), "{too_long:?}");
        let bytes = custom_message(&[1], "ab");
        for cut in [0, 5, 20, bytes.len() - 1] {
            assert!(schema.decode(&bytes[..cut]).is_err(), "cut at {cut}");
        }
    }

    #[test]
    fn bad_schemas_are_typed_errors() {
        let missing = MsgSchema::parse("a/B", "Missing m\n");
        assert!(matches!(missing, Err(Error::BadSchemaText { .. })), "{missing:?}");
        let wide = MsgSchema::parse("a/B", "wstring w\n");
        assert!(matches!(wide, Err(Error::BadSchemaText { .. })), "{wide:?}");
        assert!(MsgSchema::parse("a/B", "int32[x] v\n").is_err());
        assert!(MsgSchema::parse("a/B", "int32\n").is_err());
        assert!(MsgSchema::parse("a/B", "int32 v\n====\nnot a header\n").is_err());
    }

    #[test]
    fn recursion_and_huge_counts_fail_without_exhausting_anything() {
        let recursive = MsgSchema::parse("a/Node", "Node child\n").unwrap();
        let data = [0u8, 1, 0, 0, 0, 0, 0, 0];
        assert!(matches!(recursive.decode(&data), Err(Error::InvalidValue { .. } | Error::Truncated { .. })));
        let huge = MsgSchema::parse("a/Big", "float64[4000000000] v\n").unwrap();
        assert!(matches!(huge.decode(&data), Err(Error::Truncated { .. })));
        let seq = MsgSchema::parse("a/Seq", "a/Empty[] v\n====\nMSG: a/Empty\n").unwrap();
        let data = [0u8, 1, 0, 0, 0xFF, 0xFF, 0xFF, 0xFF, 0];
        assert!(matches!(seq.decode(&data), Err(Error::Truncated { .. })));
    }

    #[test]
    fn big_arrays_are_summarised() {
        let schema = MsgSchema::parse("a/Blob", "uint8[] data\nfloat32[] values\n").unwrap();
        let mut w = CdrWriter::new();
        let data: Vec<u8> = (0..10_000).map(|i| i as u8).collect();
        w.write_byte_sequence(&data, "d").unwrap();
        let values: Vec<f32> = (0..5000).map(|i| i as f32).collect();
        w.write_sequence(&values, "v").unwrap();
        let limits = Limits { max_array_items: 10, max_bytes_head: 4 };
        let tree = schema.decode_with(w.as_bytes(), &limits).unwrap();
        assert_eq!(
            tree.get("data"),
            Some(&Value::Bytes(ByteSummary { len: 10_000, head: vec![0, 1, 2, 3] }))
        );
        let Some(Value::Array(array)) = tree.get("values") else { panic!() };
        assert_eq!(array.len, 5000);
        assert_eq!(array.items.len(), 10);
        assert_eq!(array.items[9], Value::F32(9.0));
    }

    #[test]
    fn empty_message_carries_one_placeholder_byte() {
        let schema = MsgSchema::parse("std_msgs/msg/Empty", "").unwrap();
        let tree = schema.decode(&[0, 1, 0, 0, 0]).unwrap();
        assert!(tree.fields.is_empty());
        assert!(matches!(schema.decode(&[0, 1, 0, 0]), Err(Error::Truncated { .. })));
    }
}
