//! Decoding CDR bytes with a parsed [`MsgSchema`] into a [`FieldTree`], within [`Limits`] and
//! [`MAX_DEPTH`]. Must not parse schema text or special-case message types.

use super::{
    ArrayKind, ArrayValue, BaseType, ByteSummary, Field, FieldDef, FieldTree, Limits, MAX_DEPTH, MsgSchema,
    Value,
};
use crate::msgs::cdr::CdrReader;
use crate::{Error, Result};

impl MsgSchema {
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
