//! Bad FRI monitoring datagrams for the garbage scenario: random bytes,
//! a truncated message, a wrong message id, a 6-joint measured position, NaN positions, and an
//! oversize datagram. Every kind except [`Garbage::NonFinite`] must fail the project's decoder
//! (checked by the tests below); the NaN one decodes and must be dropped by the controller.
//!
//! Field numbers follow the reconstructed schema of docs/fri-protocol.md §2.6.

use lbrgrasp_shared::fri::testing::{push_len_field, push_varint_field};
use lbrgrasp_shared::fri::{encode_monitoring, Monitoring, SessionState, MAX_DATAGRAM_LEN};
use rand::Rng;

/// One kind of bad datagram.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Garbage {
    /// 1..=200 random bytes.
    Random,
    /// A valid monitoring message cut short.
    Truncated,
    /// A valid monitoring message with `messageIdentifier` 0x245143 instead of 0x245142.
    WrongId,
    /// A monitoring message whose measured position has 6 values.
    SixJoints,
    /// A valid monitoring message with NaN measured and ipo positions.
    NonFinite,
    /// More than `MAX_DATAGRAM_LEN` bytes (an unknown field padding a valid message).
    Oversize,
}

impl Garbage {
    /// All kinds, in the order the scenario cycles through them.
    pub const ALL: [Garbage; 6] = [
        Garbage::Random,
        Garbage::Truncated,
        Garbage::WrongId,
        Garbage::SixJoints,
        Garbage::NonFinite,
        Garbage::Oversize,
    ];

    /// Stable name (JSON key).
    pub fn name(self) -> &'static str {
        match self {
            Self::Random => "random",
            Self::Truncated => "truncated",
            Self::WrongId => "wrong_id",
            Self::SixJoints => "six_joints",
            Self::NonFinite => "nan",
            Self::Oversize => "oversize",
        }
    }
}

/// A plausible COMMANDING_ACTIVE monitoring message at joint positions `q` (rad).
fn template(q: [f64; 7], seq: u32) -> Monitoring {
    let t_ns = 1_800_000_000 * 1_000_000_000;
    lbrgrasp_shared::fri::testing::torque_monitoring(seq, SessionState::CommandingActive, t_ns, q)
}

fn encoded(m: &Monitoring) -> Vec<u8> {
    let mut buf = [0u8; MAX_DATAGRAM_LEN];
    let n = encode_monitoring(m, &mut buf).unwrap_or(0);
    buf.get(..n).unwrap_or_default().to_vec()
}

/// A monitoring message with 6 measured joint values, written field by field (the project's
/// encoder cannot produce it: its arrays have 7 elements).
fn six_joints(q: [f64; 7], seq: u32) -> Vec<u8> {
    let mut header = Vec::new();
    push_varint_field(&mut header, 1, 0x245142);
    push_varint_field(&mut header, 2, u64::from(seq));
    push_varint_field(&mut header, 3, 0);
    let mut joints = Vec::new();
    for v in q.iter().take(6) {
        joints.push(1 << 3 | 1); // field 1, 64-bit
        joints.extend_from_slice(&v.to_le_bytes());
    }
    let mut monitor = Vec::new();
    push_len_field(&mut monitor, 1, &joints);
    let mut conn = Vec::new();
    push_varint_field(&mut conn, 1, 4);
    push_varint_field(&mut conn, 2, 3);
    push_varint_field(&mut conn, 3, 1);
    push_varint_field(&mut conn, 4, 1);
    let mut out = Vec::new();
    push_len_field(&mut out, 1, &header);
    push_len_field(&mut out, 3, &monitor);
    push_len_field(&mut out, 4, &conn);
    out
}

/// One datagram of kind `g` around joint positions `q` (rad).
pub fn make(g: Garbage, q: [f64; 7], seq: u32, rng: &mut impl Rng) -> Vec<u8> {
    match g {
        Garbage::Random => {
            let n = rng.random_range(1..=200);
            (0..n).map(|_| rng.random()).collect()
        }
        Garbage::Truncated => {
            let full = encoded(&template(q, seq));
            let cut = rng.random_range(1..full.len().max(2));
            full.get(..cut).unwrap_or_default().to_vec()
        }
        Garbage::WrongId => {
            let mut b = encoded(&template(q, seq));
            // messageIdentifier 0x245142 is the varint c2 a2 91 01; 0x245143 has the same length.
            if let Some(i) = b.windows(4).position(|w| w == [0xc2, 0xa2, 0x91, 0x01]) {
                if let Some(x) = b.get_mut(i) {
                    *x = 0xc3;
                }
            }
            b
        }
        Garbage::SixJoints => six_joints(q, seq),
        Garbage::NonFinite => {
            let mut m = template(q, seq);
            m.measured_position = Some([f64::NAN; 7]);
            m.ipo_position = Some([f64::NAN; 7]);
            encoded(&m)
        }
        Garbage::Oversize => {
            // An unknown length-delimited field (14) first, then the message: the whole is
            // longer than any FRI datagram, and a receiver's buffer cuts it inside the padding.
            let mut out = Vec::new();
            push_len_field(&mut out, 14, &vec![0u8; MAX_DATAGRAM_LEN + 500]);
            out.extend_from_slice(&encoded(&template(q, seq)));
            out
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use lbrgrasp_shared::fri::decode_monitoring;
    use rand::SeedableRng;

    #[test]
    fn every_kind_but_nan_fails_the_decoder_and_nan_decodes() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let q = [0.1, 0.5, 0.0, -1.2, 0.0, 0.9, 0.0];
        // The template itself is a valid message (so the faults are the only difference).
        let ok = encoded(&template(q, 7));
        assert!(!ok.is_empty());
        assert!(decode_monitoring(&ok).is_ok());
        for _ in 0..50 {
            for g in Garbage::ALL {
                let b = make(g, q, 7, &mut rng);
                // What a receiver with a MAX_DATAGRAM_LEN buffer sees.
                let seen = b.get(..b.len().min(MAX_DATAGRAM_LEN)).unwrap_or_default();
                let r = decode_monitoring(seen);
                if g == Garbage::NonFinite {
                    let m = r.expect("NaN message decodes");
                    assert!(m.measured_position.is_some_and(|p| p[0].is_nan()));
                } else if g == Garbage::Random {
                    // Random bytes can, rarely, be a valid message only if they carry the
                    // header with the right id: practically never; require the error.
                    assert!(r.is_err(), "{g:?} decoded: {b:02x?}");
                } else {
                    assert!(r.is_err(), "{g:?} decoded");
                }
            }
        }
        assert!(make(Garbage::Oversize, q, 1, &mut rng).len() > MAX_DATAGRAM_LEN);
    }
}
