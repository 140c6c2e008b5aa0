//! The ROS 2 message types the bridge sends and receives, with their CDR encoding and their
//! type descriptions (field lists as in the Jazzy `.msg` files: `builtin_interfaces` from
//! rcl_interfaces; `std_msgs`, `sensor_msgs` and `geometry_msgs` from common_interfaces;
//! `vision_msgs` 4.x).
//!
//! Every type implements [`Message`]: [`encode`] gives the full payload (encapsulation header
//! first) and [`decode`] reads one back under [`Limits`], refusing trailing garbage.

use super::cdr::{CdrReader, CdrWriter, DecodeError, Limits};
use super::keyexpr::dds_type_name;
use super::type_hash::{TypeDescription, TypeHash};

pub mod builtin_interfaces;
pub mod geometry_msgs;
pub mod sensor_msgs;
pub mod std_msgs;
pub mod vision_msgs;

/// A ROS 2 message type with a CDR encoding and a type description.
pub trait Message: Sized {
    /// The type's field list; its `type_name` is `package/msg/Name`.
    const DESCRIPTION: &'static TypeDescription;

    /// The fewest payload bytes one value can take (used to refuse sequences that claim more
    /// elements than the remaining bytes could hold).
    const MIN_CDR_SIZE: usize;

    /// Appends the fields, in definition order.
    fn write(&self, w: &mut CdrWriter);

    /// Reads the fields, in definition order.
    ///
    /// # Errors
    /// Any [`DecodeError`] of the fields.
    fn read(r: &mut CdrReader<'_>) -> Result<Self, DecodeError>;

    /// `package/msg/Name`.
    #[must_use]
    fn type_name() -> &'static str {
        Self::DESCRIPTION.type_name
    }

    /// The RIHS01 hash of the type.
    #[must_use]
    fn type_hash() -> TypeHash {
        Self::DESCRIPTION.type_hash()
    }

    /// The DDS type name used in rmw_zenoh key expressions, `package::msg::dds_::Name_`.
    #[must_use]
    fn dds_type_name() -> String {
        // The descriptions' names are fixed and well formed.
        dds_type_name(Self::DESCRIPTION.type_name).unwrap_or_default()
    }
}

/// The full CDR payload of `msg`, encapsulation header first.
#[must_use]
pub fn encode<M: Message>(msg: &M) -> Vec<u8> {
    let mut w = CdrWriter::new();
    msg.write(&mut w);
    w.finish()
}

/// Reads one `M` from a full CDR payload.
///
/// # Errors
/// Any [`DecodeError`]: bad header, truncation, over-long strings or sequences, bad strings, or
/// more than alignment padding left after the message.
pub fn decode<M: Message>(bytes: &[u8], limits: Limits) -> Result<M, DecodeError> {
    let mut r = CdrReader::new(bytes, limits)?;
    let msg = M::read(&mut r)?;
    r.finish()?;
    Ok(msg)
}

/// Reads a sequence of nested messages.
pub(crate) fn read_seq<M: Message>(r: &mut CdrReader<'_>) -> Result<Vec<M>, DecodeError> {
    r.seq(M::MIN_CDR_SIZE, M::read)
}

/// Writes a sequence of nested messages.
pub(crate) fn write_seq<M: Message>(w: &mut CdrWriter, items: &[M]) {
    w.seq_len(items.len());
    for item in items {
        item.write(w);
    }
}
