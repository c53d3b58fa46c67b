//! A generic ROS 2 decoder: parses any `ros2msg` schema text (rosbag2 format) and decodes CDR messages of it
//! into a `FieldTree` for the message inspector. Must not special-case message types (ros2.rs does that).
//! Schema text parsing is `parse`, CDR decoding `decode`; this module holds the schema and value types.

mod decode;
mod parse;
#[cfg(test)]
mod tests;

use std::fmt;
use std::sync::Arc;

use crate::msgs::cdr::Primitive;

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
