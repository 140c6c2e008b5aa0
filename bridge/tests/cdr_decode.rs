//! Every decoder error arm, each from a small hand-made payload.

use lbrgrasp_bridge::ros2::cdr::{CdrReader, DecodeError, Limits};
use lbrgrasp_bridge::ros2::msg::builtin_interfaces::Time;
use lbrgrasp_bridge::ros2::msg::sensor_msgs::JointState;
use lbrgrasp_bridge::ros2::msg::std_msgs::StringMsg;
use lbrgrasp_bridge::ros2::msg::vision_msgs::Detection3DArray;
use lbrgrasp_bridge::ros2::msg::{decode, encode};

const HDR: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

fn with_header(payload: &[u8]) -> Vec<u8> {
    let mut v = HDR.to_vec();
    v.extend_from_slice(payload);
    v
}

fn string_payload(len: u32, bytes: &[u8]) -> Vec<u8> {
    let mut p = len.to_le_bytes().to_vec();
    p.extend_from_slice(bytes);
    with_header(&p)
}

#[test]
fn missing_header() {
    for len in 0..4 {
        let bytes = vec![0u8; len];
        assert_eq!(
            decode::<Time>(&bytes, Limits::DEFAULT),
            Err(DecodeError::MissingHeader { len })
        );
    }
}

#[test]
fn bad_header() {
    // Big-endian CDR, XCDR2 little endian, an unknown option bit.
    for header in [[0, 0, 0, 0], [0, 0x07, 0, 0], [0, 1, 1, 0], [0, 1, 0, 0x10]] {
        let mut bytes = header.to_vec();
        bytes.extend_from_slice(&[0; 8]);
        assert_eq!(
            decode::<Time>(&bytes, Limits::DEFAULT),
            Err(DecodeError::BadHeader { header })
        );
    }
}

#[test]
fn truncated_field() {
    // Time needs 8 payload bytes; 7 are there. The nanosec field starts at buffer offset 8.
    let bytes = with_header(&[1, 0, 0, 0, 2, 0, 0]);
    assert_eq!(
        decode::<Time>(&bytes, Limits::DEFAULT),
        Err(DecodeError::Truncated {
            offset: 8,
            needed: 4,
            available: 3
        })
    );
}

#[test]
fn truncated_string_bytes() {
    // Length 10 claimed, 3 bytes present.
    let bytes = string_payload(10, b"abc");
    assert_eq!(
        decode::<StringMsg>(&bytes, Limits::DEFAULT),
        Err(DecodeError::Truncated {
            offset: 8,
            needed: 10,
            available: 3
        })
    );
}

#[test]
fn every_prefix_of_a_valid_message_is_refused() {
    let full = encode(&JointState {
        name: vec!["A1".into(), "A2".into()],
        position: vec![0.1, 0.2],
        velocity: vec![0.0, 0.0],
        effort: vec![1.0, 2.0],
        ..JointState::default()
    });
    // The last field is data, not padding, so every shorter buffer must fail.
    for cut in 0..full.len() {
        assert!(
            decode::<JointState>(full.get(..cut).unwrap(), Limits::DEFAULT).is_err(),
            "prefix of {cut} bytes decoded"
        );
    }
}

#[test]
fn bad_utf8() {
    let bytes = string_payload(3, &[0xff, 0xfe, 0x00]);
    assert_eq!(
        decode::<StringMsg>(&bytes, Limits::DEFAULT),
        Err(DecodeError::BadUtf8 { offset: 8 })
    );
}

#[test]
fn missing_nul() {
    let bytes = string_payload(2, b"ab");
    assert_eq!(
        decode::<StringMsg>(&bytes, Limits::DEFAULT),
        Err(DecodeError::MissingNul { offset: 8 })
    );
}

#[test]
fn interior_nul() {
    let bytes = string_payload(3, b"a\0\0");
    assert_eq!(
        decode::<StringMsg>(&bytes, Limits::DEFAULT),
        Err(DecodeError::InteriorNul { offset: 8 })
    );
}

#[test]
fn string_over_the_cap_is_refused_before_reading() {
    // A claimed length of u32::MAX with no bytes behind it: refused by the cap, not allocated.
    let bytes = string_payload(u32::MAX, b"");
    assert_eq!(
        decode::<StringMsg>(&bytes, Limits::DEFAULT),
        Err(DecodeError::StringTooLong {
            offset: 4,
            len: u64::from(u32::MAX) - 1,
            max: Limits::DEFAULT.max_string_len
        })
    );
    let tight = Limits {
        max_string_len: 2,
        ..Limits::DEFAULT
    };
    assert!(decode::<StringMsg>(&string_payload(3, b"ab\0"), tight).is_ok());
    assert_eq!(
        decode::<StringMsg>(&string_payload(4, b"abc\0"), tight),
        Err(DecodeError::StringTooLong {
            offset: 4,
            len: 3,
            max: 2
        })
    );
}

/// A JointState payload up to its `name` count, with `count` as the name count.
fn joint_state_with_name_count(count: u32) -> Vec<u8> {
    // 0: sec, 4: nanosec, 8: frame_id length 1, 12: NUL, 13: pad, 16: name count.
    let mut p = vec![0u8; 8];
    p.extend_from_slice(&[1, 0, 0, 0, 0, 0, 0, 0]);
    p.extend_from_slice(&count.to_le_bytes());
    with_header(&p)
}

#[test]
fn sequence_over_the_cap() {
    let bytes = joint_state_with_name_count(u32::MAX);
    assert_eq!(
        decode::<JointState>(&bytes, Limits::DEFAULT),
        Err(DecodeError::SequenceTooLong {
            offset: 20,
            len: u32::MAX,
            max: Limits::DEFAULT.max_sequence_len
        })
    );
}

#[test]
fn sequence_longer_than_the_payload() {
    // 100 names claimed, each at least 4 bytes, with 8 bytes left.
    let mut bytes = joint_state_with_name_count(100);
    bytes.extend_from_slice(&[0; 8]);
    assert_eq!(
        decode::<JointState>(&bytes, Limits::DEFAULT),
        Err(DecodeError::SequenceExceedsPayload {
            offset: 20,
            len: 100,
            available: 8
        })
    );
}

#[test]
fn nested_sequence_longer_than_the_payload() {
    // Detection3DArray: header (stamp, empty frame), then 1000 detections claimed.
    let mut p = vec![0u8; 8];
    p.extend_from_slice(&[1, 0, 0, 0, 0, 0, 0, 0]);
    p.extend_from_slice(&1000u32.to_le_bytes());
    p.extend_from_slice(&[0; 64]);
    assert!(matches!(
        decode::<Detection3DArray>(&with_header(&p), Limits::DEFAULT),
        Err(DecodeError::SequenceExceedsPayload { len: 1000, .. })
    ));
}

#[test]
fn trailing_bytes_beyond_padding() {
    let mut bytes = encode(&Time { sec: 1, nanosec: 2 });
    bytes.extend_from_slice(&[0; 3]);
    assert!(decode::<Time>(&bytes, Limits::DEFAULT).is_ok());
    bytes.push(0);
    assert_eq!(
        decode::<Time>(&bytes, Limits::DEFAULT),
        Err(DecodeError::TrailingBytes {
            offset: 12,
            count: 4
        })
    );
}

#[test]
fn errors_say_where_and_what() {
    let e = decode::<StringMsg>(&string_payload(2, b"ab"), Limits::DEFAULT).unwrap_err();
    assert_eq!(e.to_string(), "string at byte 8 does not end in NUL");
    let r = CdrReader::new(&HDR, Limits::DEFAULT).unwrap();
    assert_eq!(r.remaining(), 0);
}
