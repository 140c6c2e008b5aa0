//! Fuzzing the incoming path: whatever bytes arrive, decoding and checking never panic, and
//! every pose that would be forwarded passes `ObjectPose::validate`.

mod common;

use lbrgrasp_bridge::clock::UtcClock;
use lbrgrasp_bridge::inbound::{
    command_text, decode_detections, detections_to_poses, DetectionContext,
};
use lbrgrasp_bridge::ros2::msg::encode;
use lbrgrasp_shared::msg::VisionQuery;
use lbrgrasp_shared::time::MonoNs;
use proptest::prelude::*;

fn check(bytes: &[u8]) {
    let clock = UtcClock::measure();
    let query = VisionQuery::track(3, "orange drill").unwrap();
    let ctx = DetectionContext {
        query: Some(&query),
        base_frame: "lbr_link_0",
        clock: &clock,
        now: MonoNs::now(),
        max_lead_ns: 1_000_000_000,
        max_age_ns: 10_000_000_000,
        max_detections: 64,
    };
    if let Ok(array) = decode_detections(bytes, ctx.max_detections) {
        let (poses, _) = detections_to_poses(&array, &ctx);
        for p in poses {
            assert_eq!(p.validate(), Ok(()));
            assert_eq!(p.query_id, 3);
        }
    }
    if let Ok(text) = command_text(bytes) {
        assert!(!text.is_empty() && text.len() <= 255);
    }
}

proptest! {
    #[test]
    fn arbitrary_bytes_are_refused_or_valid(bytes in proptest::collection::vec(any::<u8>(), 0..600)) {
        check(&bytes);
    }

    #[test]
    fn a_mutated_detection_is_refused_or_valid(
        flips in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..8),
        cut in any::<prop::sample::Index>(),
    ) {
        let mut bytes = encode(&common::detections(0.5, common::utc_now()));
        for (at, v) in flips {
            let i = at.index(bytes.len());
            bytes[i] = v;
        }
        check(&bytes);
        let n = cut.index(bytes.len());
        check(&bytes[..n]);
    }
}
