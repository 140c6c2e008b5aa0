//! Every decoder error case of `shared::fri`, and the interop leniencies (packed joint arrays,
//! unknown fields) that decoders must accept.

use lbrgrasp_shared::fri::testing::push_varint;
use lbrgrasp_shared::fri::{
    self, frame27, Command, ConnectionQuality, FriError, Monitoring, SessionState,
    COMMAND_MESSAGE_ID, MAX_DATAGRAM_LEN, MONITORING_MESSAGE_ID,
};

fn hex(s: &str) -> Vec<u8> {
    s.split_whitespace()
        .map(|b| u8::from_str_radix(b, 16).expect("hex"))
        .collect()
}

fn field_len(tag: u8, body: &[u8]) -> Vec<u8> {
    let mut v = vec![tag];
    push_varint(&mut v, body.len() as u64);
    v.extend_from_slice(body);
    v
}

fn header(id: u32, seq: u32, refl: u32) -> Vec<u8> {
    let mut h = vec![0x08];
    push_varint(&mut h, id.into());
    h.push(0x10);
    push_varint(&mut h, seq.into());
    h.push(0x18);
    push_varint(&mut h, refl.into());
    field_len(0x0a, &h)
}

const MIN_CI: &[u8] = &[0x22, 0x04, 0x08, 0x01, 0x10, 0x00];

fn min_monitoring() -> Vec<u8> {
    let mut v = header(MONITORING_MESSAGE_ID, 0, 0);
    v.extend_from_slice(MIN_CI);
    v
}

fn joints_unpacked(n: usize) -> Vec<u8> {
    let mut v = Vec::new();
    for i in 0..n {
        v.push(0x09);
        v.extend_from_slice(&(i as f64).to_le_bytes());
    }
    v
}

fn joints_packed(n: usize) -> Vec<u8> {
    let mut body = Vec::new();
    for i in 0..n {
        body.extend_from_slice(&(i as f64).to_le_bytes());
    }
    field_len(0x0a, &body)
}

/// A command whose commandData holds one JointValues with the given encoding at `tag`.
fn command_with(tag: u8, joint_values: &[u8]) -> Vec<u8> {
    let mut v = header(COMMAND_MESSAGE_ID, 1, 2);
    v.extend(field_len(0x12, &field_len(tag, joint_values)));
    v
}

#[test]
fn empty_and_truncated_inputs() {
    assert_eq!(fri::decode_monitoring(&[]), Err(FriError::Truncated));
    assert_eq!(fri::decode_command(&[]), Err(FriError::Truncated));
    let full = min_monitoring();
    for n in 1..full.len() {
        let r = fri::decode_monitoring(&full[..n]);
        assert!(r.is_err(), "prefix {n} decoded: {r:?}");
    }
    // Cut inside a length-delimited field: the header announces 9 bytes, 3 follow.
    assert_eq!(fri::decode_monitoring(&full[..5]), Err(FriError::Truncated));
    let cmd = command_with(0x0a, &joints_unpacked(7));
    let header_len = header(COMMAND_MESSAGE_ID, 1, 2).len();
    for n in 1..cmd.len() {
        // Cut exactly after the header, the rest is a valid header-only command.
        let r = fri::decode_command(&cmd[..n]);
        assert_eq!(r.is_ok(), n == header_len, "prefix {n}: {r:?}");
    }
}

#[test]
fn oversize_rejected() {
    let mut big = min_monitoring();
    // Pad with an unknown field so the message would otherwise decode.
    let pad = vec![0u8; MAX_DATAGRAM_LEN];
    big.extend(field_len(0x3a, &pad)); // field 7, LEN: unknown
    assert!(matches!(
        fri::decode_monitoring(&big),
        Err(FriError::Oversize { max: 1500, .. })
    ));
    assert!(matches!(
        fri::decode_command(&vec![0u8; 1501]),
        Err(FriError::Oversize { len: 1501, .. })
    ));
    // 1500 exactly is allowed through to the protobuf decoder.
    let mut ok = min_monitoring();
    let pad_len = MAX_DATAGRAM_LEN - ok.len() - 3;
    ok.extend(field_len(0x3a, &vec![0u8; pad_len]));
    assert_eq!(ok.len(), MAX_DATAGRAM_LEN);
    assert!(fri::decode_monitoring(&ok).is_ok());
}

#[test]
fn wrong_message_ids() {
    let mut m = header(COMMAND_MESSAGE_ID, 0, 0);
    m.extend_from_slice(MIN_CI);
    assert_eq!(
        fri::decode_monitoring(&m),
        Err(FriError::WrongMessageId {
            expected: MONITORING_MESSAGE_ID,
            got: COMMAND_MESSAGE_ID
        })
    );
    let c = header(MONITORING_MESSAGE_ID, 0, 0);
    assert_eq!(
        fri::decode_command(&c),
        Err(FriError::WrongMessageId {
            expected: COMMAND_MESSAGE_ID,
            got: MONITORING_MESSAGE_ID
        })
    );
}

#[test]
fn missing_required_fields() {
    // No header at all.
    assert_eq!(
        fri::decode_monitoring(MIN_CI),
        Err(FriError::MissingField("header"))
    );
    // Header without reflectedSequenceCounter (nanopb rejects this, §2.2).
    let mut m = hex("0a 07 08 c2 a2 91 01 10 00");
    m.extend_from_slice(MIN_CI);
    assert_eq!(
        fri::decode_monitoring(&m),
        Err(FriError::MissingField("header.reflectedSequenceCounter"))
    );
    let m = hex("0a 07 08 c2 a2 91 01 18 00 22 04 08 01 10 00");
    assert_eq!(
        fri::decode_monitoring(&m),
        Err(FriError::MissingField("header.sequenceCounter"))
    );
    let m = hex("0a 04 10 00 18 00 22 04 08 01 10 00");
    assert_eq!(
        fri::decode_monitoring(&m),
        Err(FriError::MissingField("header.messageIdentifier"))
    );
    // connectionInfo absent / without quality / without sessionState.
    let h = header(MONITORING_MESSAGE_ID, 0, 0);
    assert_eq!(
        fri::decode_monitoring(&h),
        Err(FriError::MissingField("connectionInfo"))
    );
    let mut m = h.clone();
    m.extend_from_slice(&[0x22, 0x02, 0x08, 0x01]);
    assert_eq!(
        fri::decode_monitoring(&m),
        Err(FriError::MissingField("connectionInfo.quality"))
    );
    let mut m = h.clone();
    m.extend_from_slice(&[0x22, 0x02, 0x10, 0x01]);
    assert_eq!(
        fri::decode_monitoring(&m),
        Err(FriError::MissingField("connectionInfo.sessionState"))
    );
    // Timestamp without nanosec.
    let mut m = min_monitoring();
    m.extend(field_len(0x1a, &hex("7a 02 08 05")));
    assert_eq!(
        fri::decode_monitoring(&m),
        Err(FriError::MissingField("monitorData.timestamp.nanosec"))
    );
    // Command without header.
    assert_eq!(
        fri::decode_command(&hex("12 00")),
        Err(FriError::MissingField("header"))
    );
}

#[test]
fn joint_counts_enforced() {
    for n in [0usize, 1, 6] {
        assert_eq!(
            fri::decode_command(&command_with(0x0a, &joints_unpacked(n))),
            Err(FriError::WrongJointCount {
                field: "commandData.jointPosition",
                got: n
            })
        );
    }
    assert_eq!(
        fri::decode_command(&command_with(0x1a, &joints_packed(3))),
        Err(FriError::WrongJointCount {
            field: "commandData.jointTorque",
            got: 3
        })
    );
    assert_eq!(
        fri::decode_command(&command_with(0x0a, &joints_unpacked(8))),
        Err(FriError::Capacity)
    );
    assert_eq!(
        fri::decode_command(&command_with(0x0a, &joints_packed(8))),
        Err(FriError::Capacity)
    );
    // Wrench must have 6 elements.
    let mut w = Vec::new();
    for x in [1.0f64, 2.0, 3.0] {
        w.extend_from_slice(&x.to_le_bytes());
    }
    let c = command_with(0x12, &field_len(0x0a, &w));
    assert_eq!(
        fri::decode_command(&c),
        Err(FriError::WrongElementCount {
            field: "commandData.cartesianWrenchFeedForward",
            expected: 6,
            got: 3
        })
    );
    // numberOfJoints must be 7 when present; driveState must have 7 entries.
    let mut m = min_monitoring();
    m.extend(field_len(0x12, &[0x08, 0x06]));
    assert_eq!(
        fri::decode_monitoring(&m),
        Err(FriError::WrongJointCount {
            field: "robotInfo.numberOfJoints",
            got: 6
        })
    );
    let mut m = min_monitoring();
    m.extend(field_len(0x12, &[0x28, 0x02, 0x28, 0x02]));
    assert_eq!(
        fri::decode_monitoring(&m),
        Err(FriError::WrongJointCount {
            field: "robotInfo.driveState",
            got: 2
        })
    );
}

#[test]
fn packed_joint_values_and_unknown_fields_accepted() {
    let c = fri::decode_command(&command_with(0x0a, &joints_packed(7))).expect("packed");
    assert_eq!(c.joint_position, Some([0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0]));
    // Packed driveState too.
    let mut m = min_monitoring();
    m.extend(field_len(0x12, &field_len(0x2a, &[2, 2, 2, 2, 2, 2, 1])));
    let d = fri::decode_monitoring(&m).expect("packed drive states");
    assert_eq!(
        d.drive_state.map(|s| s[6]),
        Some(lbrgrasp_shared::fri::DriveState::Transitioning)
    );
    // Unknown fields of every wire type at top level and inside submessages are skipped:
    // requestedTransformations (6), endOfMessageData (15), varint 20, fixed32 21, fixed64 22,
    // readIORequest (monitorData.8).
    let mut m = min_monitoring();
    m.extend(field_len(0x32, &field_len(0x0a, b"tool")));
    m.extend(field_len(0x7a, &[0x08, 0x10]));
    m.extend_from_slice(&[0xa0, 0x01, 0x96, 0x01]);
    m.extend_from_slice(&[0xad, 0x01, 1, 2, 3, 4]);
    m.extend_from_slice(&[0xb1, 0x01, 1, 2, 3, 4, 5, 6, 7, 8]);
    m.extend(field_len(0x1a, &field_len(0x42, &field_len(0x0a, b"io.x"))));
    let d = fri::decode_monitoring(&m).expect("unknown fields skipped");
    assert_eq!(d.session_state, SessionState::MonitoringWait);
    assert_eq!(d.quality, ConnectionQuality::Poor);
}

#[test]
fn invalid_enums_and_malformed() {
    let mut m = header(MONITORING_MESSAGE_ID, 0, 0);
    m.extend_from_slice(&[0x22, 0x04, 0x08, 0x07, 0x10, 0x00]);
    assert_eq!(
        fri::decode_monitoring(&m),
        Err(FriError::InvalidEnum {
            field: "connectionInfo.sessionState",
            value: 7
        })
    );
    let mut m = header(MONITORING_MESSAGE_ID, 0, 0);
    m.extend_from_slice(&[0x22, 0x04, 0x08, 0x01, 0x10, 0x04]);
    assert_eq!(
        fri::decode_monitoring(&m),
        Err(FriError::InvalidEnum {
            field: "connectionInfo.quality",
            value: 4
        })
    );
    let mut m = min_monitoring();
    m.extend(field_len(0x2a, &[0x50, 0x09]));
    assert_eq!(
        fri::decode_monitoring(&m),
        Err(FriError::InvalidEnum {
            field: "ipoData.clientCommandMode",
            value: 9
        })
    );
    // Field number 0, wrong wire type, over-long varint, submessage length beyond its parent.
    assert_eq!(fri::decode_command(&[0x00, 0x00]), Err(FriError::Malformed));
    assert_eq!(
        fri::decode_command(&hex("09 00 00 00 00 00 00 00 00")),
        Err(FriError::Malformed)
    );
    assert_eq!(
        fri::decode_command(&hex("08 ff ff ff ff ff ff ff ff ff ff 01")),
        Err(FriError::Malformed)
    );
    let mut c = header(COMMAND_MESSAGE_ID, 0, 0);
    // commandData says 2 bytes, but its jointPosition says 9.
    c.extend_from_slice(&[0x12, 0x02, 0x0a, 0x09]);
    c.extend(joints_unpacked(1));
    assert!(fri::decode_command(&c).is_err());
}

#[test]
fn frame27_errors() {
    let c = Command::header_only(3, 4);
    let mut buf = [0u8; 64];
    let n = frame27::encode_command(&c, &mut buf).expect("encode");
    let good = &buf[..n];
    assert_eq!(frame27::decode_command(good), Ok(c));
    for k in 0..n {
        assert_eq!(
            frame27::decode_command(&good[..k]),
            Err(FriError::Truncated),
            "prefix {k}"
        );
    }
    let mut bad = good.to_vec();
    bad[6] ^= 0x01;
    assert!(matches!(
        frame27::decode_command(&bad),
        Err(FriError::BadCrc { .. })
    ));
    let mut extra = good.to_vec();
    extra.push(0);
    assert_eq!(
        frame27::decode_command(&extra),
        Err(FriError::TrailingBytes { extra: 1 })
    );
    let mut huge = good.to_vec();
    huge[..4].copy_from_slice(&1493u32.to_le_bytes());
    assert!(matches!(
        frame27::decode_command(&huge),
        Err(FriError::Oversize {
            len: 1493,
            max: 1492
        })
    ));
    assert!(matches!(
        frame27::decode_monitoring(&vec![0u8; 1501]),
        Err(FriError::Oversize { len: 1501, .. })
    ));
    // A raw (unframed) datagram is not a 2.7 frame.
    let mut raw = [0u8; 64];
    let n = fri::encode_command(&c, &mut raw).expect("encode");
    assert!(frame27::decode_command(&raw[..n]).is_err());
}

#[test]
fn buffer_too_small_writes_nothing() {
    let m = Monitoring {
        measured_position: Some([0.5; 7]),
        ..Monitoring::default()
    };
    let mut full = [0u8; 256];
    let n = fri::encode_monitoring(&m, &mut full).expect("encode");
    for avail in 0..n {
        let mut buf = vec![0xAAu8; avail];
        assert_eq!(
            fri::encode_monitoring(&m, &mut buf),
            Err(FriError::BufferTooSmall {
                needed: n,
                available: avail
            })
        );
        assert!(buf.iter().all(|&b| b == 0xAA), "wrote into a short buffer");
    }
    let c = Command {
        joint_position: Some([0.1; 7]),
        joint_torque: Some([0.2; 7]),
        ..Command::default()
    };
    let n27 = frame27::encode_command(&c, &mut full).expect("encode");
    for avail in 0..n27 {
        let mut buf = vec![0xAAu8; avail];
        assert!(matches!(
            frame27::encode_command(&c, &mut buf),
            Err(FriError::BufferTooSmall { .. })
        ));
        assert!(
            buf.iter().all(|&b| b == 0xAA),
            "frame wrote into a short buffer"
        );
    }
}

#[test]
fn error_codes_are_distinct() {
    let all = [
        FriError::Truncated,
        FriError::Oversize { len: 0, max: 0 },
        FriError::WrongMessageId {
            expected: 0,
            got: 0,
        },
        FriError::MissingField(""),
        FriError::WrongJointCount { field: "", got: 0 },
        FriError::WrongElementCount {
            field: "",
            expected: 0,
            got: 0,
        },
        FriError::Capacity,
        FriError::InvalidEnum {
            field: "",
            value: 0,
        },
        FriError::Malformed,
        FriError::BufferTooSmall {
            needed: 0,
            available: 0,
        },
        FriError::BadCrc {
            expected: 0,
            computed: 0,
        },
        FriError::TrailingBytes { extra: 0 },
    ];
    let mut codes: Vec<u16> = all.iter().map(FriError::code).collect();
    codes.sort_unstable();
    codes.dedup();
    assert_eq!(codes.len(), all.len());
    assert!(!codes.contains(&0));
    for e in all {
        assert!(!e.to_string().is_empty());
    }
}
