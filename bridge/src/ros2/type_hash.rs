//! RIHS01 type hashes (ROS Interface Hashing Standard, REP 2011), as ROS 2 Jazzy puts them in
//! key expressions and graph information.
//!
//! A hash covers the type's *type description*: its own field list and the field lists of every
//! type it references, directly or through other types. The description is written as JSON in a
//! canonical form and hashed with SHA-256:
//!
//! ```text
//! {"type_description": <T>, "referenced_type_descriptions": [<R1>, <R2>, ...]}
//! <T> = {"type_name": "pkg/msg/Name", "fields": [<F>, ...]}
//! <F> = {"name": "field", "type": {"type_id": N, "capacity": N, "string_capacity": N,
//!        "nested_type_name": "pkg/msg/Other" or ""}}
//! ```
//!
//! with exactly these keys in this order, `", "` between items and `": "` after keys, no other
//! white space, non-ASCII escaped as `\uXXXX`, the referenced types sorted by type name and each
//! listed once, and default values left out (they do not change the hash). `type_id` is the
//! number of the field's type in `type_description_interfaces/msg/FieldType` (a base type, plus
//! 48 for a fixed array, 96 for a bounded and 144 for an unbounded sequence); `capacity` is the
//! fixed array's size (0 otherwise), `string_capacity` a bounded string's bound (0 otherwise). The
//! hash is written `RIHS01_` followed by the 64 lower-case hex digits of the digest.
//!
//! The descriptions of the bridge's message types live beside the types in [`super::msg`]; the
//! tests check the hashes against published Jazzy values and against an independent script.

use std::collections::BTreeMap;
use std::fmt::{self, Write as _};

use sha2::{Digest, Sha256};

/// The type of one field's value (or of the elements of an array or sequence field).
#[derive(Debug, Clone, Copy)]
pub enum ValueType {
    /// `bool`
    Bool,
    /// `byte` (`octet`)
    Byte,
    /// `char`
    Char,
    /// `float32`
    Float32,
    /// `float64`
    Float64,
    /// `int8`
    Int8,
    /// `uint8`
    Uint8,
    /// `int16`
    Int16,
    /// `uint16`
    Uint16,
    /// `int32`
    Int32,
    /// `uint32`
    Uint32,
    /// `int64`
    Int64,
    /// `uint64`
    Uint64,
    /// unbounded `string`
    String,
    /// another message type
    Nested(&'static TypeDescription),
}

impl ValueType {
    /// The base number in `type_description_interfaces/msg/FieldType`.
    #[must_use]
    pub fn base_type_id(self) -> u8 {
        match self {
            Self::Nested(_) => 1,
            Self::Int8 => 2,
            Self::Uint8 => 3,
            Self::Int16 => 4,
            Self::Uint16 => 5,
            Self::Int32 => 6,
            Self::Uint32 => 7,
            Self::Int64 => 8,
            Self::Uint64 => 9,
            Self::Float32 => 10,
            Self::Float64 => 11,
            Self::Char => 13,
            Self::Bool => 15,
            Self::Byte => 16,
            Self::String => 17,
        }
    }

    fn nested(self) -> Option<&'static TypeDescription> {
        match self {
            Self::Nested(t) => Some(t),
            _ => None,
        }
    }
}

/// A field's shape: one value, a fixed array or an unbounded sequence.
#[derive(Debug, Clone, Copy)]
pub enum FieldType {
    /// One value.
    Single(ValueType),
    /// `T[N]`
    Array(ValueType, u64),
    /// `T[]`
    Sequence(ValueType),
}

impl FieldType {
    fn value(self) -> ValueType {
        match self {
            Self::Single(v) | Self::Array(v, _) | Self::Sequence(v) => v,
        }
    }

    /// `type_id` as written in the type description.
    #[must_use]
    pub fn type_id(self) -> u16 {
        let base = u16::from(self.value().base_type_id());
        match self {
            Self::Single(_) => base,
            Self::Array(..) => base + 48,
            Self::Sequence(_) => base + 144,
        }
    }

    /// `capacity` as written in the type description.
    #[must_use]
    pub fn capacity(self) -> u64 {
        match self {
            Self::Array(_, n) => n,
            _ => 0,
        }
    }
}

/// One field of a message definition.
#[derive(Debug, Clone, Copy)]
pub struct Field {
    /// Field name as in the `.msg` file.
    pub name: &'static str,
    /// Field type.
    pub ty: FieldType,
}

impl Field {
    /// `ValueType name`
    #[must_use]
    pub const fn single(name: &'static str, value: ValueType) -> Self {
        Self {
            name,
            ty: FieldType::Single(value),
        }
    }

    /// `ValueType[] name`
    #[must_use]
    pub const fn sequence(name: &'static str, value: ValueType) -> Self {
        Self {
            name,
            ty: FieldType::Sequence(value),
        }
    }

    /// `ValueType[len] name`
    #[must_use]
    pub const fn array(name: &'static str, value: ValueType, len: u64) -> Self {
        Self {
            name,
            ty: FieldType::Array(value, len),
        }
    }
}

/// A message type's own field list (its "individual type description").
#[derive(Debug)]
pub struct TypeDescription {
    /// `package/msg/Name`.
    pub type_name: &'static str,
    /// Fields in definition order.
    pub fields: &'static [Field],
}

/// A RIHS01 hash value.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct TypeHash(pub [u8; 32]);

impl fmt::Display for TypeHash {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("RIHS01_")?;
        for b in self.0 {
            write!(f, "{b:02x}")?;
        }
        Ok(())
    }
}

impl TypeDescription {
    /// Every type this one references, directly or indirectly, once each, sorted by name.
    #[must_use]
    pub fn referenced(&'static self) -> Vec<&'static TypeDescription> {
        let mut found: BTreeMap<&'static str, &'static TypeDescription> = BTreeMap::new();
        let mut queue: Vec<&'static TypeDescription> = self.nested_types().collect();
        while let Some(t) = queue.pop() {
            if found.insert(t.type_name, t).is_none() {
                queue.extend(t.nested_types());
            }
        }
        found.into_values().collect()
    }

    fn nested_types(&'static self) -> impl Iterator<Item = &'static TypeDescription> {
        self.fields.iter().filter_map(|f| f.ty.value().nested())
    }

    /// The canonical JSON text that the hash is taken over.
    #[must_use]
    pub fn canonical_json(&'static self) -> String {
        let mut out = String::with_capacity(1024);
        out.push_str("{\"type_description\": ");
        write_individual(&mut out, self);
        out.push_str(", \"referenced_type_descriptions\": [");
        for (i, t) in self.referenced().into_iter().enumerate() {
            if i > 0 {
                out.push_str(", ");
            }
            write_individual(&mut out, t);
        }
        out.push_str("]}");
        out
    }

    /// The RIHS01 hash of this type.
    #[must_use]
    pub fn type_hash(&'static self) -> TypeHash {
        TypeHash(Sha256::digest(self.canonical_json().as_bytes()).into())
    }
}

fn write_individual(out: &mut String, t: &TypeDescription) {
    out.push_str("{\"type_name\": ");
    write_json_string(out, t.type_name);
    out.push_str(", \"fields\": [");
    for (i, f) in t.fields.iter().enumerate() {
        if i > 0 {
            out.push_str(", ");
        }
        out.push_str("{\"name\": ");
        write_json_string(out, f.name);
        // Writing into a String cannot fail.
        let _ = write!(
            out,
            ", \"type\": {{\"type_id\": {}, \"capacity\": {}, \"string_capacity\": 0, \
             \"nested_type_name\": ",
            f.ty.type_id(),
            f.ty.capacity()
        );
        write_json_string(out, f.ty.value().nested().map_or("", |n| n.type_name));
        out.push_str("}}");
    }
    out.push_str("]}");
}

/// A JSON string literal with everything outside printable ASCII escaped.
fn write_json_string(out: &mut String, s: &str) {
    out.push('"');
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            '\n' => out.push_str("\\n"),
            '\r' => out.push_str("\\r"),
            '\t' => out.push_str("\\t"),
            '\u{8}' => out.push_str("\\b"),
            '\u{c}' => out.push_str("\\f"),
            ' '..='~' => out.push(c),
            _ => {
                let mut units = [0u16; 2];
                for u in c.encode_utf16(&mut units) {
                    let _ = write!(out, "\\u{u:04x}");
                }
            }
        }
    }
    out.push('"');
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn json_strings_escape_like_python_ensure_ascii() {
        let mut s = String::new();
        write_json_string(&mut s, "a\"b\\c\nd\u{1}é😀");
        assert_eq!(s, r#""a\"b\\c\nd\u0001\u00e9\ud83d\ude00""#);
    }

    #[test]
    fn type_ids_add_the_container_offsets() {
        assert_eq!(FieldType::Single(ValueType::String).type_id(), 17);
        assert_eq!(FieldType::Sequence(ValueType::String).type_id(), 161);
        assert_eq!(FieldType::Sequence(ValueType::Float64).type_id(), 155);
        assert_eq!(FieldType::Array(ValueType::Float64, 36).type_id(), 59);
    }
}
