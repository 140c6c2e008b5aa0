//! Vision stand-in: query handling, first-detection delay, rate, latency, error bounds,
//! dropouts, outliers, per-trial detection failure (miss or segmentation error), determinism.

use lbrgrasp_hil::world::scene::{MotionKind, ObjectKind, Scene, SceneConfig};
use lbrgrasp_hil::world::vision::{
    DetectionFailure, PoseObservation, QueryOutcome, VisionConfig, VisionSim,
};

/// Polls every millisecond from `t0` to `t1` and collects what is published.
fn collect(v: &mut VisionSim, scene: &Scene, t0: f64, t1: f64) -> Vec<(f64, PoseObservation)> {
    let mut out = Vec::new();
    let n = ((t1 - t0) / 0.001).round() as usize;
    for k in 0..=n {
        let now = t0 + k as f64 * 0.001;
        while let Some(o) = v.poll(now, scene) {
            out.push((now, o));
        }
    }
    out
}

fn scene(motion: MotionKind, seed: u64) -> Scene {
    Scene::single(
        &SceneConfig::default(),
        ObjectKind::BlueBlock,
        motion,
        None,
        seed,
    )
}

fn no_failure() -> VisionConfig {
    VisionConfig {
        detection_failure_probability: 0.0,
        ..VisionConfig::default()
    }
}

#[test]
fn unknown_and_absent_phrases_get_no_answer() {
    let s = scene(MotionKind::Static, 1);
    let mut v = VisionSim::new(no_failure(), 1);
    assert_eq!(
        v.query(0.0, "purple unicorn", 1, &s),
        QueryOutcome::UnknownPhrase
    );
    assert!(collect(&mut v, &s, 0.0, 3.0).is_empty());
    // "hammer" is a known object, but not in this scene.
    assert_eq!(v.query(3.0, "hammer", 2, &s), QueryOutcome::NotInView);
    assert!(collect(&mut v, &s, 3.0, 6.0).is_empty());
    assert!(matches!(
        v.query(6.0, "Blue Block", 3, &s),
        QueryOutcome::Tracking { object: 0, .. }
    ));
    let obs = collect(&mut v, &s, 6.0, 8.0);
    assert!(!obs.is_empty());
    assert!(obs
        .iter()
        .all(|(_, o)| o.label == "blue block" && o.query_id == 3));
}

#[test]
fn timing_matches_owlv2_and_foundationpose() {
    let cfg = no_failure();
    let mut first_delays = Vec::new();
    let mut latencies = Vec::new();
    let mut rates = Vec::new();
    for seed in 0..10 {
        let s = scene(MotionKind::Linear, seed);
        let mut v = VisionSim::new(cfg, seed);
        let QueryOutcome::Tracking {
            first_pose_at_s, ..
        } = v.query(1.0, "blue block", 7, &s)
        else {
            panic!("expected tracking");
        };
        let obs = collect(&mut v, &s, 1.0, 21.0);
        let (t_first, o_first) = &obs[0];
        let delay = o_first.publish_time_s - 1.0;
        assert!(
            (cfg.first_detection_s[0]..=cfg.first_detection_s[1]).contains(&delay),
            "first pose after {delay} s"
        );
        assert!(
            o_first.publish_time_s >= first_pose_at_s - 1e-9 && *t_first >= first_pose_at_s - 1e-9,
            "published before its time"
        );
        first_delays.push(delay);
        // Nothing is handed out before its publish time, and publish times never go back.
        let mut last = 0.0;
        for (now, o) in &obs {
            assert!(o.publish_time_s <= *now + 1e-12);
            assert!(*now - o.publish_time_s < 0.0011, "handed out late");
            assert!(o.publish_time_s >= last);
            last = o.publish_time_s;
            latencies.push(o.publish_time_s - o.capture_time_s);
        }
        let span = obs.last().map_or(0.0, |(_, o)| o.capture_time_s) - o_first.capture_time_s;
        // Count captured frames including dropped ones from the capture time stamps' spacing.
        let frames = obs
            .windows(2)
            .map(|w| ((w[1].1.capture_time_s - w[0].1.capture_time_s) * cfg.rate_hz).round())
            .sum::<f64>();
        rates.push(frames / span);
        assert!(
            obs.len() as f64 > 0.85 * frames,
            "too many dropped: {} of {frames}",
            obs.len()
        );
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let lat = mean(&latencies);
    assert!((lat - 0.033).abs() < 0.002, "mean latency {lat}");
    assert!(latencies
        .iter()
        .all(|l| *l >= 0.028 - 1e-9 && *l <= 0.038 + 0.004));
    let rate = mean(&rates);
    assert!((rate - 30.0).abs() < 0.5, "rate {rate} Hz");
    let d = mean(&first_delays);
    assert!((0.25..0.55).contains(&d), "mean first delay {d}");
}

fn errors(obs: &[(f64, PoseObservation)]) -> (Vec<f64>, Vec<f64>) {
    obs.iter()
        .filter(|(_, o)| !o.outlier)
        .map(|(_, o)| {
            let dp = (o.position_m - o.truth.translation.vector).norm();
            let dr = o.orientation.angle_to(&o.truth.rotation);
            (dp, dr)
        })
        .unzip()
}

#[test]
fn errors_stay_within_the_seeds_bounds_and_grow_with_motion() {
    let cfg = no_failure();
    let rms = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
    let mut static_rms = Vec::new();
    let mut moving_rms = Vec::new();
    for seed in 0..6 {
        for (motion, sink) in [
            (MotionKind::Static, &mut static_rms),
            (MotionKind::RandomWalk, &mut moving_rms),
        ] {
            let s = scene(motion, seed);
            let mut v = VisionSim::new(cfg, 100 + seed);
            v.query(0.0, "blue block", 1, &s);
            let obs = collect(&mut v, &s, 0.0, 20.0);
            let (dp, dr) = errors(&obs);
            assert!(dp.iter().all(|e| *e <= cfg.position_max_m + 1e-12));
            assert!(dr.iter().all(|e| *e <= cfg.rotation_max_rad + 1e-9));
            sink.push((rms(&dp), rms(&dr)));
        }
    }
    for ((sp, sr), (mp, mr)) in static_rms.iter().zip(&moving_rms) {
        assert!(mp > sp && mr > sr, "static {sp} {sr} vs moving {mp} {mr}");
    }
    // At rest: per-axis sigma 2 mm -> norm RMS about 3.5 mm.
    let (sp, _) = static_rms[0];
    assert!((0.002..0.006).contains(&sp), "static position RMS {sp}");
}

#[test]
fn outliers_and_dropouts_happen_at_their_rates() {
    let cfg = VisionConfig {
        outlier_probability: 0.05,
        dropout_probability: 0.02,
        ..no_failure()
    };
    let s = scene(MotionKind::Circular, 3);
    let mut v = VisionSim::new(cfg, 3);
    v.query(0.0, "blue block", 1, &s);
    let obs = collect(&mut v, &s, 0.0, 60.0);
    let outliers: Vec<_> = obs.iter().filter(|(_, o)| o.outlier).collect();
    let share = outliers.len() as f64 / obs.len() as f64;
    assert!((0.03..0.07).contains(&share), "outlier share {share}");
    for (_, o) in &outliers {
        let d = (o.position_m - o.truth.translation.vector).norm();
        assert!(d >= cfg.outlier_distance_m[0] - cfg.position_max_m);
        assert!(d <= cfg.outlier_distance_m[1] + cfg.position_max_m);
    }
    // Gaps longer than 1.5 frame periods are dropout bursts; expected about 0.02 × 1800 = 36.
    let gaps = obs
        .windows(2)
        .filter(|w| w[1].1.capture_time_s - w[0].1.capture_time_s > 1.5 / cfg.rate_hz)
        .count();
    assert!((15..70).contains(&gaps), "{gaps} dropout bursts");
    // With both off: no outlier, no gap.
    let clean = VisionConfig {
        outlier_probability: 0.0,
        dropout_probability: 0.0,
        ..cfg
    };
    let mut v = VisionSim::new(clean, 3);
    v.query(0.0, "blue block", 1, &s);
    let obs = collect(&mut v, &s, 0.0, 20.0);
    assert!(obs.iter().all(|(_, o)| !o.outlier));
    assert!(obs
        .windows(2)
        .all(|w| w[1].1.capture_time_s - w[0].1.capture_time_s < 1.5 / cfg.rate_hz));
}

#[test]
fn detection_fails_in_the_configured_share_of_trials() {
    // Half of the failures misses, half segmentation errors.
    let cfg = VisionConfig {
        detection_failure_probability: 0.08,
        segmentation_error_share: 0.5,
        ..VisionConfig::default()
    };
    let s = scene(MotionKind::Static, 1);
    let (mut missed, mut wrong) = (0, 0);
    for seed in 0..2000 {
        let mut v = VisionSim::new(cfg, seed);
        match (v.query(0.0, "blue block", 1, &s), v.detection_failure()) {
            (QueryOutcome::NotDetected, Some(DetectionFailure::Missed)) => {
                missed += 1;
                assert_eq!(v.poll(5.0, &s), None);
            }
            (QueryOutcome::Tracking { .. }, Some(DetectionFailure::SegmentationError { .. })) => {
                wrong += 1;
                assert!(v.poll(5.0, &s).is_some());
            }
            (QueryOutcome::Tracking { .. }, None) => {}
            other => panic!("{other:?}"),
        }
    }
    let share = (missed + wrong) as f64 / 2000.0;
    assert!((0.06..0.10).contains(&share), "failure share {share}");
    assert!(
        missed * 3 > wrong && wrong * 3 > missed,
        "{missed} misses, {wrong} segmentation errors"
    );
    // By default every failure is a segmentation error (the seed's failure).
    let all_wrong = VisionConfig {
        detection_failure_probability: 0.08,
        ..VisionConfig::default()
    };
    assert!((0..2000).all(|seed| !matches!(
        VisionSim::new(all_wrong, seed).detection_failure(),
        Some(DetectionFailure::Missed)
    )));
}

#[test]
fn a_segmentation_error_follows_the_moving_object_off_by_its_offset() {
    let cfg = VisionConfig {
        detection_failure_probability: 1.0,
        ..VisionConfig::default()
    };
    let s = scene(MotionKind::Linear, 4);
    for seed in 0..20 {
        let mut v = VisionSim::new(cfg, seed);
        let Some(DetectionFailure::SegmentationError { offset_m, yaw_rad }) = v.detection_failure()
        else {
            panic!("no segmentation error with probability 1");
        };
        let r = offset_m.norm();
        assert!((0.03..=0.08).contains(&r), "offset {r}");
        let text = v
            .detection_failure()
            .map(|f| f.to_string())
            .unwrap_or_default();
        assert!(
            text.starts_with("segmentation error, pose ") && text.ends_with(" rad off"),
            "{text}"
        );
        assert_eq!(offset_m.z, 0.0);
        assert!(yaw_rad.abs() <= 0.3);
        assert!(matches!(
            v.query(0.0, "blue block", 1, &s),
            QueryOutcome::Tracking { .. }
        ));
        let obs = collect(&mut v, &s, 0.0, 3.0);
        assert!(obs.len() > 60, "{} poses", obs.len());
        let first = obs[0].1.truth.translation.vector;
        let last = obs[obs.len() - 1].1.truth.translation.vector;
        assert!((last - first).norm() > 0.1, "the object moved");
        for (_, o) in obs.iter().filter(|(_, o)| !o.outlier) {
            // The reported pose is the wrong region's, which moves with the object.
            let wrong = o.truth.translation.vector + o.truth.rotation * offset_m;
            assert!((o.position_m - wrong).norm() <= 0.02 + 1e-9);
            let off_truth = (o.position_m - o.truth.translation.vector).norm();
            assert!(off_truth >= r - 0.02 - 1e-9, "{off_truth} from the object");
        }
    }
}

#[test]
fn same_seed_same_stream() {
    let s = scene(MotionKind::RandomWalk, 9);
    let run = |seed: u64| {
        let mut v = VisionSim::new(no_failure(), seed);
        v.query(0.5, "blue block", 4, &s);
        collect(&mut v, &s, 0.5, 5.0)
            .into_iter()
            .map(|(_, o)| o)
            .collect::<Vec<_>>()
    };
    let a = run(5);
    assert_eq!(a, run(5));
    assert_ne!(a, run(6));
    // Polling coarsely (every 20 ms) yields the same observations, just later.
    let mut v = VisionSim::new(no_failure(), 5);
    v.query(0.5, "blue block", 4, &s);
    let mut coarse = Vec::new();
    for k in 0..=225 {
        while let Some(o) = v.poll(0.5 + k as f64 * 0.02, &s) {
            coarse.push(o);
        }
    }
    assert_eq!(a, coarse);
}

#[test]
fn a_new_query_replaces_the_old_one() {
    let cfg = SceneConfig::default();
    let mut s = Scene::single(&cfg, ObjectKind::Hammer, MotionKind::Static, None, 2);
    let plier = s.add_static(ObjectKind::Plier, 77);
    let mut v = VisionSim::new(no_failure(), 2);
    v.query(0.0, "hammer", 1, &s);
    let _ = collect(&mut v, &s, 0.0, 2.0);
    assert!(matches!(
        v.query(2.0, "the plier", 2, &s),
        QueryOutcome::Tracking { object, .. } if object == plier
    ));
    let obs = collect(&mut v, &s, 2.0, 4.0);
    assert!(!obs.is_empty());
    assert!(obs
        .iter()
        .all(|(_, o)| o.label == "plier" && o.query_id == 2));
    assert!(obs.iter().all(|(_, o)| o.capture_time_s >= 2.0));
    let truth = s.object_pose(plier, 3.0).map(|p| p.translation.vector);
    assert!(obs
        .iter()
        .filter(|(_, o)| !o.outlier)
        .all(|(_, o)| Some((o.position_m - truth.unwrap_or_default()).norm()) <= Some(0.02)));
    v.cancel();
    assert!(collect(&mut v, &s, 4.0, 5.0).is_empty());
}

#[test]
fn scene_and_vision_share_a_seed_without_sharing_numbers() {
    // With one trial seed for both, the detection-failure draw must not follow the scene's
    // first draw (the trial speed): the failures are spread over the speed range.
    let cfg = VisionConfig {
        detection_failure_probability: 0.3,
        ..VisionConfig::default()
    };
    let scfg = SceneConfig::default();
    let spec = ObjectKind::BlueBlock.spec();
    let mut speeds_of_failures = Vec::new();
    for seed in 0..400 {
        if VisionSim::new(cfg, seed).detection_failure().is_some() {
            let m = lbrgrasp_hil::world::scene::ObjectMotion::new(
                &scfg,
                spec,
                MotionKind::Linear,
                None,
                seed,
            );
            speeds_of_failures.push(m.speed_mps());
        }
    }
    let n = speeds_of_failures.len();
    assert!((80..160).contains(&n), "{n} failures");
    let fast = speeds_of_failures.iter().filter(|v| **v > 0.075).count();
    assert!(
        fast * 3 > n && fast * 3 < 2 * n,
        "{fast} of {n} failures at high speed"
    );
}
