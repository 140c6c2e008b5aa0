//! Vision stand-in over real iceoryx2: a peer publishes `vision/query` and reads
//! `vision/object_pose` exactly as the planner (or a Python node) would.
// A test here is one scenario that reads best top to bottom, step after step.
#![allow(clippy::too_many_lines)]

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use lbrgrasp_hil::world::scene::{MotionKind, ObjectKind, Scene, SceneConfig};
use lbrgrasp_hil::world::vision::{spawn_ipc, SceneClock, VisionConfig, VisionSim};
use lbrgrasp_shared::ipc::{open_service, Factory};
use lbrgrasp_shared::msg::{
    ObjectPose, ServiceSpec, VisionQuery, SERVICE_OBJECT_POSE, SERVICE_VISION_QUERY,
};
use lbrgrasp_shared::time::MonoNs;

fn open<T: lbrgrasp_shared::ipc::Payload>(
    node: &Node<ipc::Service>,
    prefix: &str,
    spec: &ServiceSpec,
) -> Factory<T> {
    open_service::<T>(node, prefix, spec)
        .map(|s| s.into_parts().1)
        .unwrap_or_else(|e| panic!("{e}"))
}

#[test]
fn answers_known_phrases_and_ignores_unknown_ones() {
    let prefix = format!("test-vision-ipc-{}", std::process::id());
    let cfg = SceneConfig::default();
    let scene = Arc::new(Mutex::new(Scene::single(
        &cfg,
        ObjectKind::OrangeDrill,
        MotionKind::Linear,
        None,
        3,
    )));
    let vcfg = VisionConfig {
        detection_failure_probability: 0.0,
        ..VisionConfig::default()
    };
    let clock = SceneClock::start_now();
    let vision = spawn_ipc(
        &prefix,
        VisionSim::new(vcfg, 3),
        Arc::clone(&scene),
        clock.clone(),
    )
    .unwrap_or_else(|e| panic!("{e}"));

    let node = NodeBuilder::new()
        .create::<ipc::Service>()
        .unwrap_or_else(|e| panic!("{e:?}"));
    let qsvc = open::<VisionQuery>(&node, &prefix, &SERVICE_VISION_QUERY);
    let psvc = open::<ObjectPose>(&node, &prefix, &SERVICE_OBJECT_POSE);
    let publisher = qsvc
        .publisher_builder()
        .create()
        .unwrap_or_else(|e| panic!("{e:?}"));
    let sub = psvc
        .subscriber_builder()
        .create()
        .unwrap_or_else(|e| panic!("{e:?}"));

    let drain = |for_s: f64| {
        let mut got = Vec::new();
        let end = Instant::now() + Duration::from_secs_f64(for_s);
        while Instant::now() < end {
            while let Ok(Some(s)) = sub.receive() {
                got.push((MonoNs::now().as_nanos(), *s.payload()));
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        got
    };

    let q = VisionQuery::track(5, "orange drill").unwrap_or_else(|e| panic!("{e}"));
    let sent_ns = MonoNs::now().as_nanos();
    publisher.send_copy(q).unwrap_or_else(|e| panic!("{e:?}"));
    let poses = drain(2.5);
    // About 57 expected (first after 0.2-0.6 s, then 30 Hz); generous for a loaded machine.
    assert!(poses.len() >= 30, "only {} poses in 2.5 s", poses.len());
    let first_ns = poses.first().map_or(0, |(t, _)| *t);
    let first_delay = (first_ns - sent_ns) as f64 * 1e-9;
    assert!(
        (0.2..1.5).contains(&first_delay),
        "first pose {first_delay} s after the query"
    );
    for (recv_ns, p) in &poses {
        assert_eq!(p.validate(), Ok(()));
        assert_eq!(p.query_id, 5);
        assert_eq!(p.label.as_str(), Ok("orange drill"));
        // Received after capture plus (nearly) the configured latency, never before capture.
        let age = (*recv_ns as f64 - p.capture_ns as f64) * 1e-9;
        assert!(age > 0.025 && age < 1.0, "age {age} s");
        // Position near the true pose at capture time.
        let t = (p.capture_ns - clock.origin_ns) as f64 * 1e-9;
        let truth = scene
            .lock()
            .map(|s| s.object_pose(0, t))
            .ok()
            .flatten()
            .map(|x| x.translation.vector)
            .unwrap_or_default();
        let d = ((p.position[0] - truth.x).powi(2)
            + (p.position[1] - truth.y).powi(2)
            + (p.position[2] - truth.z).powi(2))
        .sqrt();
        assert!(d < 0.35, "pose {d} m from the truth");
    }
    let span = (poses.last().map_or(0, |p| p.1.capture_ns) - poses[0].1.capture_ns) as f64 * 1e-9;
    let rate = (poses.len() - 1) as f64 / span;
    assert!((24.0..32.0).contains(&rate), "rate {rate} Hz");

    // Unknown phrase: the current track is dropped and nothing answers.
    let q = VisionQuery::track(6, "purple unicorn").unwrap_or_else(|e| panic!("{e}"));
    publisher.send_copy(q).unwrap_or_else(|e| panic!("{e:?}"));
    // Poses already in flight before the worker saw the new query still arrive.
    let in_flight = drain(0.5);
    let after = drain(1.0);
    assert!(
        after.is_empty(),
        "{} poses after an unknown phrase",
        after.len()
    );

    // A malformed query (reserved field set) is rejected, not obeyed.
    let mut bad = VisionQuery::track(7, "orange drill").unwrap_or_else(|e| panic!("{e}"));
    bad.reserved = 1;
    publisher.send_copy(bad).unwrap_or_else(|e| panic!("{e:?}"));
    let after = drain(1.0);
    assert!(after.is_empty(), "obeyed an invalid query");

    let stats = vision.stop().unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(stats.queries, 2);
    assert_eq!(stats.unknown_phrases, 1);
    assert_eq!(stats.rejected_queries, 1);
    assert_eq!(stats.published as usize, poses.len() + in_flight.len());
    assert_eq!(stats.invalid_poses, 0);
}
