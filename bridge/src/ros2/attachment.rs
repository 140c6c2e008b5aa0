//! The attachment rmw_zenoh (Jazzy, 0.2.x) puts on every published sample, and that its
//! subscriptions require (a sample without one is dropped).
//!
//! It is written with zenoh's own serialisation (`zenoh-ext`): the sequence number as `i64`
//! little endian, the source time stamp as `i64` little endian (nanoseconds since the Unix epoch,
//! system clock), then the publisher's 16-byte GID as a sequence of bytes, i.e. its length as an
//! LEB128 varint (one byte `0x10`) followed by the bytes — 33 bytes in all.

use sha2::{Digest, Sha256};
use thiserror::Error;

/// Bytes in a GID (`RMW_GID_STORAGE_SIZE` since ROS 2 Iron).
pub const GID_LEN: usize = 16;

/// Encoded length of an [`Attachment`].
pub const ATTACHMENT_LEN: usize = 8 + 8 + 1 + GID_LEN;

/// Why an attachment was refused.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum AttachmentError {
    /// Shorter than a complete attachment.
    #[error("attachment of {len} bytes is truncated")]
    Truncated {
        /// Length received.
        len: usize,
    },
    /// The GID's length prefix is not 16.
    #[error("attachment GID length prefix is {0:#04x}, expected 0x10")]
    BadGidLength(u8),
    /// Bytes after the GID.
    #[error("attachment has {0} bytes after the GID")]
    TrailingBytes(usize),
}

/// Per-sample metadata of an rmw_zenoh publication.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Attachment {
    /// Per-publisher counter, starting at 1.
    pub sequence_number: i64,
    /// Publication time, ns since the Unix epoch.
    pub source_timestamp_ns: i64,
    /// The publisher's GID.
    pub source_gid: [u8; GID_LEN],
}

impl Attachment {
    /// The 33 attachment bytes.
    #[must_use]
    pub fn encode(&self) -> [u8; ATTACHMENT_LEN] {
        let mut out = [0u8; ATTACHMENT_LEN];
        let (seq, rest) = out.split_at_mut(8);
        seq.copy_from_slice(&self.sequence_number.to_le_bytes());
        let (ts, rest) = rest.split_at_mut(8);
        ts.copy_from_slice(&self.source_timestamp_ns.to_le_bytes());
        let (len, gid) = rest.split_at_mut(1);
        len.copy_from_slice(&[GID_LEN as u8]);
        gid.copy_from_slice(&self.source_gid);
        out
    }

    /// Reads an attachment.
    ///
    /// # Errors
    /// [`AttachmentError`] for short input, a GID length other than 16 or extra bytes.
    pub fn decode(bytes: &[u8]) -> Result<Self, AttachmentError> {
        let truncated = AttachmentError::Truncated { len: bytes.len() };
        let (seq, rest) = bytes.split_first_chunk::<8>().ok_or(truncated.clone())?;
        let (ts, rest) = rest.split_first_chunk::<8>().ok_or(truncated.clone())?;
        let (&len, rest) = rest.split_first().ok_or(truncated.clone())?;
        if usize::from(len) != GID_LEN {
            return Err(AttachmentError::BadGidLength(len));
        }
        let (gid, rest) = rest.split_first_chunk::<GID_LEN>().ok_or(truncated)?;
        if !rest.is_empty() {
            return Err(AttachmentError::TrailingBytes(rest.len()));
        }
        Ok(Self {
            sequence_number: i64::from_le_bytes(*seq),
            source_timestamp_ns: i64::from_le_bytes(*ts),
            source_gid: *gid,
        })
    }
}

/// A GID for the endpoint that holds `liveliness_token`: the first 16 bytes of its SHA-256.
///
/// rmw_zenoh derives its own GIDs from the token with XXH3-128; readers only compare GIDs for
/// equality, so any stable value unique per endpoint serves.
#[must_use]
pub fn gid_for_token(liveliness_token: &str) -> [u8; GID_LEN] {
    let digest: [u8; 32] = Sha256::digest(liveliness_token.as_bytes()).into();
    let mut gid = [0u8; GID_LEN];
    for (g, d) in gid.iter_mut().zip(digest) {
        *g = d;
    }
    gid
}
