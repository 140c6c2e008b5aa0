//! Golden vectors of docs/fri-protocol.md §2.8 (produced with the KUKA SDK's own nanopb encoder),
//! copied here as figures: each encodes byte for byte and decodes back.

use lbrgrasp_shared::fri::testing::full_monitoring;
use lbrgrasp_shared::fri::{self, frame27, Command, ConnectionQuality, Monitoring, SessionState};

/// q_i = 0.1·(i+1) computed in floating point, as the SDK vectors were (§10 pitfall 6).
fn q_golden() -> [f64; 7] {
    core::array::from_fn(|i| 0.1 * (i as f64 + 1.0))
}

/// Encode with a buffer pre-filled with 0xAA and check that nothing past the message was touched.
fn encode_checked(f: impl FnOnce(&mut [u8]) -> Result<usize, fri::FriError>) -> Vec<u8> {
    let mut buf = [0xAAu8; fri::MAX_DATAGRAM_LEN];
    let n = f(&mut buf).expect("encode");
    assert!(
        buf[n..].iter().all(|&b| b == 0xAA),
        "wrote past the message"
    );
    buf[..n].to_vec()
}

fn hex(s: &str) -> Vec<u8> {
    s.split_whitespace()
        .map(|b| u8::from_str_radix(b, 16).expect("hex"))
        .collect()
}

#[test]
fn minimal_monitoring_17_bytes() {
    let m = Monitoring {
        session_state: SessionState::MonitoringWait,
        quality: ConnectionQuality::Poor,
        ..Monitoring::default()
    };
    let golden = hex("0a 09 08 c2 a2 91 01 10 00 18 00 22 04 08 01 10 00");
    let bytes = encode_checked(|b| fri::encode_monitoring(&m, b));
    assert_eq!(bytes, golden);
    assert_eq!(bytes.len(), 17);
    assert_eq!(fri::decode_monitoring(&golden), Ok(m));
}

#[test]
fn header_only_command_10_bytes_and_27_frame() {
    let c = Command::header_only(0, 0);
    let golden = hex("0a 08 08 81 80 0d 10 00 18 00");
    assert_eq!(encode_checked(|b| fri::encode_command(&c, b)), golden);
    assert_eq!(fri::decode_command(&golden), Ok(c));

    let golden27 = hex("0a 00 00 00 0a 08 08 81 80 0d 10 00 18 00 fb bf d6 86");
    assert_eq!(encode_checked(|b| frame27::encode_command(&c, b)), golden27);
    assert_eq!(frame27::decode_command(&golden27), Ok(c));
}

fn position_torque_command_golden() -> Vec<u8> {
    let mut g = hex("0a 09 08 81 80 0d 10 05 18 e8 07 12 82 01 0a 3f");
    for q in q_golden() {
        g.push(0x09);
        g.extend_from_slice(&q.to_le_bytes());
    }
    g.extend_from_slice(&[0x1a, 0x3f]);
    for _ in 0..7 {
        g.push(0x09);
        g.extend_from_slice(&0.0f64.to_le_bytes());
    }
    g
}

#[test]
fn position_torque_command_144_bytes() {
    let c = Command {
        sequence_counter: 5,
        reflected_sequence_counter: 1000,
        joint_position: Some(q_golden()),
        joint_torque: Some([0.0; 7]),
        wrench: None,
    };
    let golden = position_torque_command_golden();
    assert_eq!(golden.len(), 144);
    assert_eq!(encode_checked(|b| fri::encode_command(&c, b)), golden);
    assert_eq!(fri::decode_command(&golden), Ok(c));

    // 2.7 framing: prefix 90 00 00 00, trailer d1 0d 94 8c, 152 B.
    let mut golden27 = hex("90 00 00 00");
    golden27.extend_from_slice(&golden);
    golden27.extend_from_slice(&hex("d1 0d 94 8c"));
    assert_eq!(golden27.len(), 152);
    assert_eq!(encode_checked(|b| frame27::encode_command(&c, b)), golden27);
    assert_eq!(frame27::decode_command(&golden27), Ok(c));
}

#[test]
fn wrench_only_command_is_packed() {
    let w = [1.0, -2.0, 3.5, 0.25, -0.5, 0.125];
    let c = Command {
        wrench: Some(w),
        ..Command::header_only(0, 0)
    };
    let mut golden = hex("0a 08 08 81 80 0d 10 00 18 00 12 34 12 32 0a 30");
    for x in w {
        golden.extend_from_slice(&x.to_le_bytes());
    }
    assert_eq!(encode_checked(|b| fri::encode_command(&c, b)), golden);
    assert_eq!(fri::decode_command(&golden), Ok(c));
}

#[test]
fn full_monitoring_468_bytes_layout() {
    let m = full_monitoring();
    let bytes = encode_checked(|b| fri::encode_monitoring(&m, b));
    assert_eq!(bytes.len(), 468);
    // header + robotInfo, as in §2.8.
    let mut head = hex("0a 0b 08 c2 a2 91 01 10 e8 07 18 e7 07 12 16 08 07 10 00");
    for _ in 0..7 {
        head.extend_from_slice(&[0x28, 0x02]);
    }
    head.extend_from_slice(&hex("30 02 38 02 1a d2 02"));
    assert_eq!(&bytes[..head.len()], &head[..]);
    // monitorData: five 65-byte unpacked joint arrays (tags 1..5) then timestamp at tag 15.
    let md = &bytes[head.len()..head.len() + 338];
    for (k, tag) in [0x0au8, 0x12, 0x1a, 0x22, 0x2a].into_iter().enumerate() {
        let a = &md[k * 65..(k + 1) * 65];
        assert_eq!(&a[..2], &[tag, 0x3f]);
        assert!(a[2..].chunks(9).all(|e| e[0] == 0x09));
    }
    assert_eq!(&md[325..328], &[0x7a, 0x0b, 0x08]);
    let rest = &bytes[head.len() + 338..];
    assert_eq!(&rest[..10], &hex("22 08 08 04 10 03 18 01 20 01")[..]);
    assert_eq!(&rest[10..14], &hex("2a 4e 0a 3f")[..]);
    let mut ipo_tail = hex("50 03 58 01 61");
    ipo_tail.extend_from_slice(&1.0f64.to_le_bytes());
    assert_eq!(&rest[rest.len() - ipo_tail.len()..], &ipo_tail[..]);
    assert_eq!(fri::decode_monitoring(&bytes), Ok(m));

    // And through the 2.7 frame.
    let framed = encode_checked(|b| frame27::encode_monitoring(&m, b));
    assert_eq!(framed.len(), 476);
    assert_eq!(&framed[..4], &468u32.to_le_bytes());
    assert_eq!(&framed[4..472], &bytes[..]);
    assert_eq!(&framed[472..], &crc32_reference(&bytes).to_le_bytes());
    assert_eq!(frame27::decode_monitoring(&framed), Ok(m));
}

/// Bitwise CRC-32 (reflected 0xEDB88320), independent of crc32fast.
fn crc32_reference(data: &[u8]) -> u32 {
    let mut crc = 0xFFFF_FFFFu32;
    for &b in data {
        crc ^= u32::from(b);
        for _ in 0..8 {
            crc = if crc & 1 != 0 {
                (crc >> 1) ^ 0xEDB8_8320
            } else {
                crc >> 1
            };
        }
    }
    !crc
}

#[test]
fn crc_reference_check_value() {
    assert_eq!(crc32_reference(b"123456789"), 0xCBF4_3926);
}
