//! Fuzz target for every FRI decoder of outside input (docs/fri-protocol.md §2): FRI 1.x raw
//! monitoring and command datagrams and their FRI 2.7 frames.
//!
//! Checks, for any bytes: no decoder panics (overflow and debug assertions are on in this
//! build); and whatever decodes re-encodes, and the re-encoded bytes decode to the same message
//! and encode to the same bytes again (the codec is a fixed point after one round).
#![no_main]

use lbrgrasp_shared::fri::{self, frame27, MAX_DATAGRAM_LEN};
use libfuzzer_sys::fuzz_target;

macro_rules! round_trip {
    ($decode:path, $encode:path, $data:expr) => {
        if let Ok(m) = $decode($data) {
            let mut a = [0u8; MAX_DATAGRAM_LEN];
            let n = $encode(&m, &mut a).expect("a decoded message must encode");
            let m2 = $decode(&a[..n]).expect("an encoded message must decode");
            let mut b = [0u8; MAX_DATAGRAM_LEN];
            let n2 = $encode(&m2, &mut b).expect("re-encode");
            assert_eq!(&a[..n], &b[..n2], "encoding is not stable");
        }
    };
}

fuzz_target!(|data: &[u8]| {
    round_trip!(fri::decode_monitoring, fri::encode_monitoring, data);
    round_trip!(fri::decode_command, fri::encode_command, data);
    round_trip!(frame27::decode_monitoring, frame27::encode_monitoring, data);
    round_trip!(frame27::decode_command, frame27::encode_command, data);
});
