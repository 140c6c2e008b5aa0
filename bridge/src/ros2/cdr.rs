//! CDR (OMG DDS-XTypes XCDR1, "plain CDR"), little endian, as ROS 2 Jazzy writes it.
//!
//! A serialised message is the 4-byte encapsulation header `00 01 00 00` (representation
//! identifier `CDR_LE`, options zero) followed by the payload. Every primitive is aligned to its own
//! size (1, 2, 4 or 8 bytes) counted from the first payload byte, i.e. from just after the header;
//! padding bytes are zero. Strings are a `u32` length that counts the terminating NUL, the UTF-8
//! bytes, then the NUL. Unbounded sequences are a `u32` element count followed by the elements;
//! fixed arrays (`float64[36]`) are the elements alone. Structs add no alignment of their own.
//!
//! The decoder is meant for bytes from the network: it never panics, every failure is a
//! [`DecodeError`], and it allocates only for elements that the input actually has room for and
//! that stay within the [`Limits`] given by the caller (a claimed length of four billion costs a
//! length check, not an allocation).
//!
//! This is written here rather than taken from the `cdr` crate (0.2): that crate allocates the
//! full claimed length of a byte sequence before it checks its size limit, drops the last byte of
//! a string without checking that it is a NUL, has no per-sequence caps, and goes through serde,
//! which would make the caps and error arms above hard to express. The format needed for the
//! handful of message types in [`super::msg`] is small enough to keep exact by hand.

use thiserror::Error;

/// The encapsulation header of a little-endian XCDR1 payload (`CDR_LE`, options zero).
pub const ENCAPSULATION_CDR_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// Length of the encapsulation header.
pub const HEADER_LEN: usize = 4;

/// Trailing bytes tolerated after the last field: alignment padding some writers add so that the
/// payload length is a multiple of four.
pub const MAX_TRAILING_PADDING: usize = 3;

/// Caps the decoder enforces on untrusted input.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Limits {
    /// Largest element count accepted for any one sequence.
    pub max_sequence_len: u32,
    /// Largest string accepted, in bytes without the terminating NUL.
    pub max_string_len: u32,
}

impl Limits {
    /// Caps for the bridge's topics: a few hundred detections or joints and command texts of a
    /// few kilobytes pass; anything larger is refused before it is allocated.
    pub const DEFAULT: Self = Self {
        max_sequence_len: 1024,
        max_string_len: 4096,
    };
}

impl Default for Limits {
    fn default() -> Self {
        Self::DEFAULT
    }
}

/// Why a payload was refused. `offset` values count from the first byte of the whole buffer
/// (header included).
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum DecodeError {
    /// The buffer is shorter than the 4-byte encapsulation header.
    #[error("payload of {len} bytes has no complete encapsulation header")]
    MissingHeader {
        /// Length of the buffer.
        len: usize,
    },
    /// The encapsulation header is not little-endian plain CDR.
    #[error("unsupported encapsulation header {header:02x?} (expected 00 01 00 00)")]
    BadHeader {
        /// The four header bytes.
        header: [u8; 4],
    },
    /// A field needs more bytes than are left.
    #[error("truncated at byte {offset}: {needed} more bytes needed, {available} available")]
    Truncated {
        /// Where the field starts.
        offset: usize,
        /// Bytes the field needs (padding included).
        needed: usize,
        /// Bytes left in the buffer.
        available: usize,
    },
    /// A string's bytes are not UTF-8.
    #[error("string at byte {offset} is not valid UTF-8")]
    BadUtf8 {
        /// Where the string's bytes start.
        offset: usize,
    },
    /// A string's last byte is not the NUL terminator.
    #[error("string at byte {offset} does not end in NUL")]
    MissingNul {
        /// Where the string's bytes start.
        offset: usize,
    },
    /// A string holds a NUL before its end.
    #[error("string at byte {offset} holds a NUL before its end")]
    InteriorNul {
        /// Where the string's bytes start.
        offset: usize,
    },
    /// A string is longer than [`Limits::max_string_len`].
    #[error("string at byte {offset} of {len} bytes exceeds the cap of {max}")]
    StringTooLong {
        /// Where the length prefix starts.
        offset: usize,
        /// Claimed length without the NUL.
        len: u64,
        /// The cap.
        max: u32,
    },
    /// A sequence is longer than [`Limits::max_sequence_len`].
    #[error("sequence at byte {offset} of {len} elements exceeds the cap of {max}")]
    SequenceTooLong {
        /// Where the length prefix starts.
        offset: usize,
        /// Claimed element count.
        len: u32,
        /// The cap.
        max: u32,
    },
    /// A sequence claims more elements than the remaining bytes can hold.
    #[error("sequence at byte {offset} claims {len} elements, only {available} bytes remain")]
    SequenceExceedsPayload {
        /// Where the length prefix starts.
        offset: usize,
        /// Claimed element count.
        len: u32,
        /// Bytes left after the prefix.
        available: usize,
    },
    /// Bytes remain after the last field beyond alignment padding.
    #[error("{count} bytes left over after the message at byte {offset}")]
    TrailingBytes {
        /// Where the left-over bytes start.
        offset: usize,
        /// How many there are.
        count: usize,
    },
}

/// Appends a CDR payload to a byte buffer, header first.
#[derive(Debug, Clone)]
pub struct CdrWriter {
    buf: Vec<u8>,
}

impl Default for CdrWriter {
    fn default() -> Self {
        Self::new()
    }
}

impl CdrWriter {
    /// A writer holding just the encapsulation header.
    #[must_use]
    pub fn new() -> Self {
        let mut buf = Vec::with_capacity(64);
        buf.extend_from_slice(&ENCAPSULATION_CDR_LE);
        Self { buf }
    }

    /// The finished bytes, header included.
    #[must_use]
    pub fn finish(self) -> Vec<u8> {
        self.buf
    }

    fn align(&mut self, n: usize) {
        let pos = self.buf.len() - HEADER_LEN;
        let pad = (n - pos % n) % n;
        self.buf.resize(self.buf.len() + pad, 0);
    }

    /// Writes a `uint8`/`octet`.
    pub fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }

    /// Writes a `boolean` as one byte 0 or 1.
    pub fn bool(&mut self, v: bool) {
        self.buf.push(u8::from(v));
    }

    /// Writes an `int32`.
    pub fn i32(&mut self, v: i32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// Writes a `uint32`.
    pub fn u32(&mut self, v: u32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// Writes an `int64`.
    pub fn i64(&mut self, v: i64) {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// Writes a `float64`.
    pub fn f64(&mut self, v: f64) {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// Writes a `string`: length with NUL, bytes, NUL.
    ///
    /// A string too long for a `u32` length is cut at the largest length that fits on a
    /// character boundary (no ROS 2 reader accepts more, and a message never carries that much).
    pub fn string(&mut self, s: &str) {
        let s = clip_to_u32(s);
        self.u32(u32::try_from(s.len() + 1).unwrap_or(u32::MAX));
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
    }

    /// Writes an unbounded sequence's element count. Counts above `u32::MAX` are written as
    /// `u32::MAX`; callers keep sequences far below that.
    pub fn seq_len(&mut self, len: usize) {
        self.u32(u32::try_from(len).unwrap_or(u32::MAX));
    }

    /// Writes a `float64[]`.
    pub fn f64_seq(&mut self, v: &[f64]) {
        self.seq_len(v.len());
        for x in v {
            self.f64(*x);
        }
    }

    /// Writes a `string[]`.
    pub fn string_seq(&mut self, v: &[String]) {
        self.seq_len(v.len());
        for s in v {
            self.string(s);
        }
    }
}

fn clip_to_u32(s: &str) -> &str {
    const MAX: usize = u32::MAX as usize - 1;
    if s.len() <= MAX {
        return s;
    }
    let mut end = MAX;
    while !s.is_char_boundary(end) {
        end -= 1;
    }
    s.get(..end).unwrap_or_default()
}

/// Reads a CDR payload field by field.
#[derive(Debug, Clone)]
pub struct CdrReader<'a> {
    buf: &'a [u8],
    pos: usize,
    limits: Limits,
}

impl<'a> CdrReader<'a> {
    /// Checks the encapsulation header and positions the reader at the first payload byte.
    ///
    /// The options bytes may carry the count of trailing padding bytes in their two low bits (as
    /// DDS-XTypes allows); any other option bit, and any other representation, is refused.
    ///
    /// # Errors
    /// [`DecodeError::MissingHeader`] or [`DecodeError::BadHeader`].
    pub fn new(buf: &'a [u8], limits: Limits) -> Result<Self, DecodeError> {
        let Some(header) = buf.first_chunk::<HEADER_LEN>() else {
            return Err(DecodeError::MissingHeader { len: buf.len() });
        };
        if header[..3] != ENCAPSULATION_CDR_LE[..3] || header[3] & !0x03 != 0 {
            return Err(DecodeError::BadHeader { header: *header });
        }
        Ok(Self {
            buf,
            pos: HEADER_LEN,
            limits,
        })
    }

    /// The caps this reader enforces.
    #[must_use]
    pub fn limits(&self) -> Limits {
        self.limits
    }

    /// Bytes not yet read.
    #[must_use]
    pub fn remaining(&self) -> usize {
        self.buf.len().saturating_sub(self.pos)
    }

    /// Fails unless at most [`MAX_TRAILING_PADDING`] bytes remain.
    ///
    /// # Errors
    /// [`DecodeError::TrailingBytes`].
    pub fn finish(&self) -> Result<(), DecodeError> {
        let count = self.remaining();
        if count > MAX_TRAILING_PADDING {
            return Err(DecodeError::TrailingBytes {
                offset: self.pos,
                count,
            });
        }
        Ok(())
    }

    /// Takes `n` bytes after aligning to `align`.
    fn take(&mut self, align: usize, n: usize) -> Result<&'a [u8], DecodeError> {
        let rel = self.pos - HEADER_LEN;
        let pad = (align - rel % align) % align;
        let needed = pad.saturating_add(n);
        let available = self.remaining();
        let truncated = DecodeError::Truncated {
            offset: self.pos,
            needed,
            available,
        };
        if needed > available {
            return Err(truncated);
        }
        let start = self.pos + pad;
        let bytes = self.buf.get(start..start + n).ok_or(truncated)?;
        self.pos = start + n;
        Ok(bytes)
    }

    fn array<const N: usize>(&mut self) -> Result<[u8; N], DecodeError> {
        let offset = self.pos;
        let bytes = self.take(N, N)?;
        bytes.try_into().map_err(|_| DecodeError::Truncated {
            offset,
            needed: N,
            available: bytes.len(),
        })
    }

    /// Reads a `uint8`/`octet`.
    ///
    /// # Errors
    /// [`DecodeError::Truncated`].
    pub fn u8(&mut self) -> Result<u8, DecodeError> {
        Ok(u8::from_le_bytes(self.array()?))
    }

    /// Reads an `int32`.
    ///
    /// # Errors
    /// [`DecodeError::Truncated`].
    pub fn i32(&mut self) -> Result<i32, DecodeError> {
        Ok(i32::from_le_bytes(self.array()?))
    }

    /// Reads a `uint32`.
    ///
    /// # Errors
    /// [`DecodeError::Truncated`].
    pub fn u32(&mut self) -> Result<u32, DecodeError> {
        Ok(u32::from_le_bytes(self.array()?))
    }

    /// Reads an `int64`.
    ///
    /// # Errors
    /// [`DecodeError::Truncated`].
    pub fn i64(&mut self) -> Result<i64, DecodeError> {
        Ok(i64::from_le_bytes(self.array()?))
    }

    /// Reads a `float64`.
    ///
    /// # Errors
    /// [`DecodeError::Truncated`].
    pub fn f64(&mut self) -> Result<f64, DecodeError> {
        Ok(f64::from_le_bytes(self.array()?))
    }

    /// Reads a `string`. A zero length (no NUL at all) is read as the empty string, as Fast-CDR
    /// does; otherwise the last byte must be the NUL and none may come before it.
    ///
    /// # Errors
    /// [`DecodeError::Truncated`], [`DecodeError::StringTooLong`], [`DecodeError::MissingNul`],
    /// [`DecodeError::InteriorNul`], [`DecodeError::BadUtf8`].
    pub fn string(&mut self) -> Result<String, DecodeError> {
        let len = self.u32()?;
        let offset = self.pos - 4;
        if len == 0 {
            return Ok(String::new());
        }
        let text_len = u64::from(len) - 1;
        if text_len > u64::from(self.limits.max_string_len) {
            return Err(DecodeError::StringTooLong {
                offset,
                len: text_len,
                max: self.limits.max_string_len,
            });
        }
        let start = self.pos;
        let bytes = self.take(1, len as usize)?;
        let Some((&last, text)) = bytes.split_last() else {
            return Err(DecodeError::MissingNul { offset: start });
        };
        if last != 0 {
            return Err(DecodeError::MissingNul { offset: start });
        }
        if text.contains(&0) {
            return Err(DecodeError::InteriorNul { offset: start });
        }
        match std::str::from_utf8(text) {
            Ok(s) => Ok(s.to_owned()),
            Err(_) => Err(DecodeError::BadUtf8 { offset: start }),
        }
    }

    /// Reads a sequence's element count and checks it against the cap and against the bytes
    /// left, given that one element takes at least `min_element_size` bytes.
    ///
    /// # Errors
    /// [`DecodeError::Truncated`], [`DecodeError::SequenceTooLong`],
    /// [`DecodeError::SequenceExceedsPayload`].
    pub fn seq_len(&mut self, min_element_size: usize) -> Result<usize, DecodeError> {
        let len = self.u32()?;
        let offset = self.pos - 4;
        if len > self.limits.max_sequence_len {
            return Err(DecodeError::SequenceTooLong {
                offset,
                len,
                max: self.limits.max_sequence_len,
            });
        }
        let count = len as usize;
        let available = self.remaining();
        if count.saturating_mul(min_element_size.max(1)) > available {
            return Err(DecodeError::SequenceExceedsPayload {
                offset,
                len,
                available,
            });
        }
        Ok(count)
    }

    /// Reads a sequence whose elements `read_one` decodes; `min_element_size` as for
    /// [`Self::seq_len`].
    ///
    /// # Errors
    /// As [`Self::seq_len`], and whatever `read_one` returns.
    pub fn seq<T>(
        &mut self,
        min_element_size: usize,
        mut read_one: impl FnMut(&mut Self) -> Result<T, DecodeError>,
    ) -> Result<Vec<T>, DecodeError> {
        let count = self.seq_len(min_element_size)?;
        let mut out = Vec::with_capacity(count);
        for _ in 0..count {
            out.push(read_one(self)?);
        }
        Ok(out)
    }

    /// Reads a `float64[]`.
    ///
    /// # Errors
    /// As [`Self::seq`].
    pub fn f64_seq(&mut self) -> Result<Vec<f64>, DecodeError> {
        self.seq(8, Self::f64)
    }

    /// Reads a `string[]`.
    ///
    /// # Errors
    /// As [`Self::seq`] and [`Self::string`].
    pub fn string_seq(&mut self) -> Result<Vec<String>, DecodeError> {
        self.seq(4, Self::string)
    }

    /// Reads a `float64[N]`.
    ///
    /// # Errors
    /// [`DecodeError::Truncated`].
    pub fn f64_array<const N: usize>(&mut self) -> Result<[f64; N], DecodeError> {
        let mut out = [0.0; N];
        for x in &mut out {
            *x = self.f64()?;
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn alignment_counts_from_the_payload_start() {
        // u8 at payload 0, then f64 padded to payload offset 8 (buffer offset 12).
        let mut w = CdrWriter::new();
        w.u8(7);
        w.f64(1.0);
        let b = w.finish();
        assert_eq!(b.len(), 4 + 8 + 8);
        assert_eq!(&b[..5], &[0, 1, 0, 0, 7]);
        assert_eq!(&b[5..12], &[0; 7]);
        assert_eq!(&b[12..], &1.0f64.to_le_bytes());
    }

    #[test]
    fn empty_string_is_length_one_and_a_nul() {
        let mut w = CdrWriter::new();
        w.string("");
        assert_eq!(w.finish(), vec![0, 1, 0, 0, 1, 0, 0, 0, 0]);
    }

    #[test]
    fn zero_length_string_reads_as_empty() {
        let bytes = [0, 1, 0, 0, 0, 0, 0, 0];
        let mut r = CdrReader::new(&bytes, Limits::DEFAULT).unwrap();
        assert_eq!(r.string().unwrap(), "");
    }

    #[test]
    fn padding_bits_in_the_options_are_accepted() {
        assert!(CdrReader::new(&[0, 1, 0, 3], Limits::DEFAULT).is_ok());
        assert_eq!(
            CdrReader::new(&[0, 1, 0, 4], Limits::DEFAULT).unwrap_err(),
            DecodeError::BadHeader {
                header: [0, 1, 0, 4]
            }
        );
    }
}
