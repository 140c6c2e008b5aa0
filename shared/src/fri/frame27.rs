//! FRI 2.7 datagram framing: `[u32 LE length][protobuf (length bytes)][u32 LE CRC-32]`
//! (docs/fri-protocol.md §2.1).
//!
//! The CRC is the standard reflected CRC-32 (zlib, `crc32fast`) over the protobuf bytes only.
//! The protobuf inside is the same message as in FRI 1.x as far as this project uses it (the 2.x
//! additions are optional fields that the decoder skips).
//!
//! Stricter than the SDK, which does not check that `4 + length + 4` equals the datagram size:
//! extra bytes after the trailer are rejected with [`FriError::TrailingBytes`], because a
//! datagram that disagrees with its own frame is corrupt.

use super::{
    command_from_pb, command_to_pb, decode_pb, encode_pb, monitoring_from_pb, monitoring_to_pb,
    Command, FriError, Monitoring, MAX_DATAGRAM_LEN,
};

/// Bytes the frame adds around the protobuf message: length prefix + CRC trailer.
pub const FRAME_OVERHEAD: usize = 8;
/// Largest protobuf payload inside a frame, in bytes (1500 − 8 = 1492).
pub const MAX_PAYLOAD_LEN: usize = MAX_DATAGRAM_LEN - FRAME_OVERHEAD;

/// Split a frame into its protobuf payload after checking length and CRC.
fn unframe(buf: &[u8]) -> Result<&[u8], FriError> {
    if buf.len() > MAX_DATAGRAM_LEN {
        return Err(FriError::Oversize {
            len: buf.len(),
            max: MAX_DATAGRAM_LEN,
        });
    }
    let (len_bytes, rest) = buf.split_first_chunk::<4>().ok_or(FriError::Truncated)?;
    let len = u32::from_le_bytes(*len_bytes) as usize;
    if len > MAX_PAYLOAD_LEN {
        return Err(FriError::Oversize {
            len,
            max: MAX_PAYLOAD_LEN,
        });
    }
    let payload = rest.get(..len).ok_or(FriError::Truncated)?;
    let tail = rest.get(len..).ok_or(FriError::Truncated)?;
    let (crc_bytes, extra) = tail.split_first_chunk::<4>().ok_or(FriError::Truncated)?;
    if !extra.is_empty() {
        return Err(FriError::TrailingBytes { extra: extra.len() });
    }
    let expected = u32::from_le_bytes(*crc_bytes);
    let computed = crc32fast::hash(payload);
    if expected != computed {
        return Err(FriError::BadCrc { expected, computed });
    }
    Ok(payload)
}

/// Write prefix and trailer around a payload that `encode` writes at `out[4..]`.
fn frame(
    out: &mut [u8],
    encode: impl FnOnce(&mut [u8]) -> Result<usize, FriError>,
) -> Result<usize, FriError> {
    let available = out.len();
    let body = out.get_mut(4..).ok_or(FriError::BufferTooSmall {
        needed: FRAME_OVERHEAD,
        available,
    })?;
    // Leave room for the CRC so that a failed encode writes nothing at all.
    let room = body.len().saturating_sub(4);
    let n = encode(body.get_mut(..room).unwrap_or_default()).map_err(|e| match e {
        FriError::BufferTooSmall { needed, .. } => FriError::BufferTooSmall {
            needed: needed + FRAME_OVERHEAD,
            available,
        },
        other => other,
    })?;
    let payload = body.get(..n).ok_or(FriError::Truncated)?;
    let crc = crc32fast::hash(payload);
    let len = u32::try_from(n).map_err(|_| FriError::Oversize {
        len: n,
        max: MAX_PAYLOAD_LEN,
    })?;
    out.get_mut(..4)
        .ok_or(FriError::Truncated)?
        .copy_from_slice(&len.to_le_bytes());
    out.get_mut(4 + n..FRAME_OVERHEAD + n)
        .ok_or(FriError::Truncated)?
        .copy_from_slice(&crc.to_le_bytes());
    Ok(n + FRAME_OVERHEAD)
}

/// Decode one FRI 2.7 monitoring datagram (frame + protobuf). Same checks as
/// [`super::decode_monitoring`] plus length and CRC.
pub fn decode_monitoring(buf: &[u8]) -> Result<Monitoring, FriError> {
    let payload = unframe(buf)?;
    monitoring_from_pb(&decode_pb(payload, MAX_PAYLOAD_LEN)?)
}

/// Encode `m` as one FRI 2.7 monitoring datagram into `out`; returns the length in bytes.
pub fn encode_monitoring(m: &Monitoring, out: &mut [u8]) -> Result<usize, FriError> {
    frame(out, |body| {
        encode_pb(&monitoring_to_pb(m), body, MAX_PAYLOAD_LEN)
    })
}

/// Decode one FRI 2.7 command datagram (frame + protobuf). Same checks as
/// [`super::decode_command`] plus length and CRC.
pub fn decode_command(buf: &[u8]) -> Result<Command, FriError> {
    let payload = unframe(buf)?;
    command_from_pb(&decode_pb(payload, MAX_PAYLOAD_LEN)?)
}

/// Encode `c` as one FRI 2.7 command datagram into `out`; returns the length in bytes.
pub fn encode_command(c: &Command, out: &mut [u8]) -> Result<usize, FriError> {
    frame(out, |body| {
        encode_pb(&command_to_pb(c), body, MAX_PAYLOAD_LEN)
    })
}
