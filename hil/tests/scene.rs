//! Scene: catalogue, seeded motions (determinism, bounds, velocity), grasp frames, config.

use std::f64::consts::PI;

use lbrgrasp_hil::world::scene::{
    symmetric_yaw_error, MotionKind, ObjectKind, ObjectMotion, Scene, SceneConfig, CATALOGUE,
};
use lbrgrasp_hil::world::{ConfigError, SceneFileConfig};
use nalgebra::{Isometry3, UnitQuaternion, Vector3};

fn times(until_s: f64, dt_s: f64) -> impl DoubleEndedIterator<Item = f64> {
    (0..=((until_s / dt_s) as usize)).map(move |k| k as f64 * dt_s)
}

#[test]
fn catalogue_has_the_seeds_ten_objects_once_each() {
    assert_eq!(CATALOGUE.len(), 10);
    for (k, s) in ObjectKind::ALL.iter().zip(CATALOGUE.iter()) {
        assert_eq!(k.spec().kind, *k);
        assert_eq!(s.kind, *k);
        assert_eq!(ObjectKind::from_phrase(s.phrase), Some(*k));
        assert!(s.mass_kg > 0.0 && s.mass_kg < 14.0, "{}", s.phrase);
        assert!(s.size_m.iter().all(|v| *v > 0.0));
        assert!(
            s.grasp.width_m > 0.0 && s.grasp.width_m < 0.085,
            "{}",
            s.phrase
        );
        // The grasp point lies inside the bounding box.
        for (o, sz) in s.grasp.offset_m.iter().zip(s.size_m.iter()) {
            assert!(o.abs() <= 0.5 * sz, "{}", s.phrase);
        }
    }
    let phrases: Vec<&str> = CATALOGUE.iter().map(|s| s.phrase).collect();
    for p in [
        "orange drill",
        "blue block",
        "orange block",
        "green block",
        "plier",
        "scissors",
        "screwdriver",
        "hammer",
        "black tool",
        "scale",
    ] {
        assert!(phrases.contains(&p), "{p}");
    }
    assert_eq!(
        ObjectKind::from_phrase("  The Orange Drill "),
        Some(ObjectKind::OrangeDrill)
    );
    assert_eq!(ObjectKind::from_phrase("purple drill"), None);
    assert_eq!(ObjectKind::from_phrase(""), None);
}

#[test]
fn motions_are_deterministic_from_the_seed() {
    let cfg = SceneConfig::default();
    for kind in MotionKind::ALL {
        let spec = ObjectKind::Hammer.spec();
        let a = ObjectMotion::new(&cfg, spec, kind, None, 42);
        let b = ObjectMotion::new(&cfg, spec, kind, None, 42);
        let c = ObjectMotion::new(&cfg, spec, kind, None, 43);
        // Query b in reverse order: no hidden state.
        let ta: Vec<_> = times(20.0, 0.37).map(|t| a.pose_at(t)).collect();
        let mut tb: Vec<_> = times(20.0, 0.37).rev().map(|t| b.pose_at(t)).collect();
        tb.reverse();
        assert_eq!(ta, tb, "{kind:?}");
        assert_ne!(a.pose_at(0.0), c.pose_at(0.0), "{kind:?}");
    }
}

#[test]
fn objects_stay_in_the_workspace_on_the_table() {
    let cfg = SceneConfig::default();
    let w = cfg.workspace;
    for spec in &CATALOGUE {
        for kind in MotionKind::ALL {
            for seed in 0..3 {
                let m = ObjectMotion::new(&cfg, spec, kind, None, seed);
                let r = 0.0;
                for t in times(130.0, 0.1) {
                    let p = spec.grasp.grasp_pose(&m.pose_at(t)).translation.vector;
                    assert!(
                        p.x >= w.x_m[0] + r - 1e-9 && p.x <= w.x_m[1] - r + 1e-9,
                        "{} {kind:?} seed {seed} t {t}: x {}",
                        spec.phrase,
                        p.x
                    );
                    assert!(
                        p.y >= w.y_m[0] + r - 1e-9 && p.y <= w.y_m[1] - r + 1e-9,
                        "{} {kind:?} seed {seed} t {t}: y {}",
                        spec.phrase,
                        p.y
                    );
                    let z = m.pose_at(t).translation.z;
                    assert!((z - (cfg.table.top_z_m + 0.5 * spec.size_m[2])).abs() < 1e-12);
                }
            }
        }
    }
}

#[test]
fn velocity_is_the_derivative_of_the_pose() {
    let cfg = SceneConfig::default();
    let spec = ObjectKind::BlueBlock.spec();
    for kind in MotionKind::ALL {
        for seed in 0..4 {
            let m = ObjectMotion::new(&cfg, spec, kind, None, seed);
            let h = 1e-4;
            let mut checked = 0;
            for t in times(30.0, 0.113).skip(1) {
                // The walk is piecewise linear between 10 ms samples: test inside a piece.
                let t = if kind == MotionKind::RandomWalk {
                    (t / 0.01).floor() * 0.01 + 0.005
                } else {
                    t
                };
                let p0 = m.pose_at(t - h).translation.vector;
                let p1 = m.pose_at(t + h).translation.vector;
                let fd = (p1 - p0) / (2.0 * h);
                let v = m.velocity_at(t).linear_mps;
                // Skip the instants where the shuttle reverses or a walk reflects at an edge.
                let v_minus = m.velocity_at(t - h).linear_mps;
                let v_plus = m.velocity_at(t + h).linear_mps;
                if kind != MotionKind::MovedOnce && (v_minus - v_plus).norm() > 1e-3 {
                    continue;
                }
                assert!(
                    (fd - v).norm() < 1e-4,
                    "{kind:?} seed {seed} t {t}: fd {fd:?} v {v:?}"
                );
                let y0 = lbrgrasp_hil::world::scene::yaw_of(&m.pose_at(t - h));
                let y1 = lbrgrasp_hil::world::scene::yaw_of(&m.pose_at(t + h));
                let w = lbrgrasp_hil::world::scene::wrap_pi(y1 - y0) / (2.0 * h);
                assert!((w - m.velocity_at(t).yaw_rate_rad_s).abs() < 1e-3);
                checked += 1;
            }
            assert!(checked > 100, "{kind:?}: only {checked} points checked");
        }
    }
}

#[test]
fn speeds_follow_the_configuration() {
    let cfg = SceneConfig::default();
    let spec = ObjectKind::GreenBlock.spec();
    for seed in 0..20 {
        let m = ObjectMotion::new(&cfg, spec, MotionKind::Linear, None, seed);
        assert!((0.05..=0.10).contains(&m.speed_mps()));
        // Constant speed along y, reversing at the edges.
        let v = m.velocity_at(1.234).linear_mps;
        assert!((v.norm() - m.speed_mps()).abs() < 1e-12);
        assert!(v.x.abs() < 1e-12);
        let c = ObjectMotion::new(&cfg, spec, MotionKind::Circular, None, seed);
        assert!((c.velocity_at(3.0).linear_mps.norm() - c.speed_mps()).abs() < 1e-12);
    }
    let fixed = ObjectMotion::new(&cfg, spec, MotionKind::Linear, Some(0.2), 1);
    assert!((fixed.velocity_at(0.5).linear_mps.norm() - 0.2).abs() < 1e-12);
    assert_eq!(
        ObjectMotion::new(&cfg, spec, MotionKind::Static, None, 1)
            .velocity_at(3.0)
            .linear_mps,
        Vector3::zeros()
    );
}

#[test]
fn linear_shuttle_covers_the_workspace_width() {
    let cfg = SceneConfig::default();
    let spec = ObjectKind::OrangeBlock.spec();
    let m = ObjectMotion::new(&cfg, spec, MotionKind::Linear, Some(0.1), 5);
    let ys: Vec<f64> = times(30.0, 0.01)
        .map(|t| m.pose_at(t).translation.y)
        .collect();
    let lo = ys.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = ys.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let r = 0.0; // the block is grasped at its centre
    assert!((lo - (cfg.workspace.y_m[0] + r)).abs() < 2e-3, "{lo}");
    assert!((hi - (cfg.workspace.y_m[1] - r)).abs() < 2e-3, "{hi}");
}

#[test]
fn random_walk_moves_like_a_hand() {
    let cfg = SceneConfig::default();
    let spec = ObjectKind::BlueBlock.spec();
    let mut rms_ratios = Vec::new();
    let mut jerks = 0;
    for seed in 0..8 {
        let m = ObjectMotion::new(&cfg, spec, MotionKind::RandomWalk, Some(0.07), seed);
        let vs: Vec<Vector3<f64>> = times(60.0, 0.01)
            .map(|t| m.velocity_at(t).linear_mps)
            .collect();
        let rms = (vs.iter().map(|v| v.norm_squared()).sum::<f64>() / vs.len() as f64).sqrt();
        rms_ratios.push(rms / 0.07);
        // A jerk: velocity change of >= 0.08 m/s within one 10 ms sample.
        jerks += vs
            .windows(2)
            .filter(|w| (w[1] - w[0]).norm() > 0.08)
            .count();
    }
    let mean = rms_ratios.iter().sum::<f64>() / rms_ratios.len() as f64;
    assert!(
        (0.7..1.6).contains(&mean),
        "RMS speed ratio {mean} ({rms_ratios:?})"
    );
    // Expected ~0.3 Hz × 60 s × 8 = 144 jerks (some hidden by wall reflections).
    assert!(jerks > 50, "{jerks} jerks");
}

#[test]
fn moved_once_moves_once_mid_approach() {
    let cfg = SceneConfig::default();
    let mc = cfg.motion;
    let spec = ObjectKind::Scale.spec();
    for seed in 0..10 {
        let m = ObjectMotion::new(&cfg, spec, MotionKind::MovedOnce, None, seed);
        let p0 = m.pose_at(0.0);
        assert_eq!(m.pose_at(mc.moved_once_at_s - 1e-9), p0);
        let end = mc.moved_once_at_s + mc.moved_once_duration_s;
        let p1 = m.pose_at(end);
        assert_eq!(m.pose_at(end + 10.0), p1);
        let d = (p1.translation.vector - p0.translation.vector).norm();
        assert!(
            d > 0.02 && d <= mc.moved_once_distance_m + 1e-12,
            "seed {seed}: {d}"
        );
        let mid = m.velocity_at(mc.moved_once_at_s + 0.5 * mc.moved_once_duration_s);
        // Minimum-jerk peak speed is 1.875 × mean speed.
        assert!((mid.linear_mps.norm() - 1.875 * d / mc.moved_once_duration_s).abs() < 1e-9);
    }
}

#[test]
fn grasp_frames_are_top_down_and_gripper_symmetric() {
    let cfg = SceneConfig::default();
    for kind in ObjectKind::ALL {
        let scene = Scene::single(&cfg, kind, MotionKind::Circular, None, 3);
        for t in [0.0, 1.0, 7.5] {
            let g = scene.grasp_pose(0, t).unwrap_or_else(Isometry3::identity);
            let z = g.rotation * Vector3::z();
            assert!((z + Vector3::z()).norm() < 1e-12, "approach axis {z:?}");
            let o = scene.object_pose(0, t).unwrap_or_else(Isometry3::identity);
            let off = o.inverse() * g;
            let [x, y, zz] = kind.spec().grasp.offset_m;
            assert!((off.translation.vector - Vector3::new(x, y, zz)).norm() < 1e-12);
            let flipped = g * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), PI);
            assert!(symmetric_yaw_error(&flipped, &g).abs() < 1e-9);
            let turned = g * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.3);
            assert!((symmetric_yaw_error(&turned, &g).abs() - 0.3).abs() < 1e-9);
        }
    }
}

#[test]
fn place_check_uses_box_and_tolerance() {
    let cfg = SceneConfig::default();
    let scene = Scene::single(&cfg, ObjectKind::BlueBlock, MotionKind::Static, None, 1);
    let spec = ObjectKind::BlueBlock.spec();
    let [x, y, z] = cfg.place.center_m;
    let at = |dx: f64, dy: f64, h: f64| {
        Isometry3::translation(x + dx, y + dy, z + h + 0.5 * spec.size_m[2])
    };
    assert!(scene.check_place(spec, &at(0.0, 0.0, 0.05)).placed);
    assert!(scene.check_place(spec, &at(0.05, 0.0, 0.0)).placed);
    assert!(
        !scene.check_place(spec, &at(0.14, 0.0, 0.05)).placed,
        "outside the walls"
    );
    assert!(
        !scene.check_place(spec, &at(0.0, 0.0, 0.3)).placed,
        "dropped from too high"
    );
    assert!(
        !scene.check_place(spec, &at(0.0, 0.0, -0.01)).placed,
        "below the floor"
    );
    // The whole footprint must fit inside the walls: a 0.30 m hammer 6 cm off-centre fits
    // across the box but not along it.
    let hammer = ObjectKind::Hammer.spec();
    let yawed = |a: f64| {
        Isometry3::translation(x + 0.06, y, z + 0.02 + 0.5 * hammer.size_m[2])
            * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), a)
    };
    assert!(scene.check_place(hammer, &yawed(PI / 2.0)).placed);
    assert!(!scene.check_place(hammer, &yawed(0.0)).placed);
    assert!(!scene.check_place(hammer, &yawed(PI / 4.0)).placed);
}

#[test]
fn shipped_config_equals_the_defaults() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/scene.toml");
    let cfg = SceneFileConfig::load(std::path::Path::new(path));
    assert!(cfg.is_ok(), "{cfg:?}");
    assert_eq!(cfg.ok(), Some(SceneFileConfig::default()));
}

#[test]
fn config_errors_name_the_key() {
    let text =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../config/scene.toml"))
            .unwrap_or_default();
    let unknown = text.replace(
        "close_time_s = 0.4",
        "close_time_s = 0.4\nclose_speed = 1.0",
    );
    let e = SceneFileConfig::from_toml_str(&unknown)
        .err()
        .map(|e| e.to_string());
    assert!(
        e.as_deref().is_some_and(|m| m.contains("close_speed")),
        "{e:?}"
    );
    let negative = text.replace("close_time_s = 0.4", "close_time_s = -0.4");
    match SceneFileConfig::from_toml_str(&negative) {
        Err(ConfigError::Invalid { key, .. }) => assert_eq!(key, "gripper.close_time_s"),
        other => panic!("expected Invalid, got {other:?}"),
    }
    let prob = text.replace("outlier_probability = 0.005", "outlier_probability = 1.5");
    match SceneFileConfig::from_toml_str(&prob) {
        Err(ConfigError::Invalid { key, .. }) => assert_eq!(key, "vision.outlier_probability"),
        other => panic!("expected Invalid, got {other:?}"),
    }
    for (from, to, key) in [
        (
            "segmentation_error_share = 1.0",
            "segmentation_error_share = -0.1",
            "vision.segmentation_error_share",
        ),
        (
            "segmentation_offset_m = [0.03, 0.08]",
            "segmentation_offset_m = [0.08, 0.03]",
            "vision.segmentation_offset_m",
        ),
        (
            "segmentation_yaw_rad = 0.3",
            "segmentation_yaw_rad = -0.3",
            "vision.segmentation_yaw_rad",
        ),
    ] {
        assert!(text.contains(from), "{from}");
        match SceneFileConfig::from_toml_str(&text.replace(from, to)) {
            Err(ConfigError::Invalid { key: k, .. }) => assert_eq!(k, key),
            other => panic!("expected Invalid for {key}, got {other:?}"),
        }
    }
    let missing = text.replace("rate_hz = 30.0", "");
    let e = SceneFileConfig::from_toml_str(&missing)
        .err()
        .map(|e| e.to_string());
    assert!(e.as_deref().is_some_and(|m| m.contains("rate_hz")), "{e:?}");
    let r = text.replace("circular_radius_m = 0.10", "circular_radius_m = 0.5");
    match SceneFileConfig::from_toml_str(&r) {
        Err(ConfigError::Invalid { key, .. }) => assert_eq!(key, "scene.motion.circular_radius_m"),
        other => panic!("expected Invalid, got {other:?}"),
    }
    let io = SceneFileConfig::load(std::path::Path::new("/nonexistent/scene.toml"));
    assert!(matches!(io, Err(ConfigError::Io { .. })));
}

#[test]
fn motion_names_round_trip() {
    for m in MotionKind::ALL {
        assert_eq!(m.name().parse::<MotionKind>(), Ok(m));
    }
    assert_eq!(
        "Random-Walk".parse::<MotionKind>(),
        Ok(MotionKind::RandomWalk)
    );
    assert!("teleport".parse::<MotionKind>().is_err());
}

#[test]
fn a_grasp_aimed_at_the_object_origin_lands_on_the_handle() {
    // A planner that knows only the grasp height (not the horizontal offset) aims at the origin;
    // the offset must then stay inside the across-jaw allowance with 15 mm to spare.
    let g = lbrgrasp_hil::world::gripper::GripperConfig::default();
    for s in &CATALOGUE {
        let [x, y, _] = s.grasp.offset_m;
        assert_eq!(y, 0.0, "{}", s.phrase);
        let allowance = g.across_jaw_tolerance_m + s.grasp.handle_half_length_m;
        assert!(allowance - x.abs() >= 0.015 - 1e-12, "{}", s.phrase);
        assert!(
            s.grasp.handle_half_length_m <= 0.5 * s.size_m[0],
            "{}",
            s.phrase
        );
    }
}

#[test]
fn workspace_and_place_box_are_reachable_top_down() {
    // iiwa 14 R820 (shared docs, iiwa14-model): shoulder 0.36 m above the base, d_se 0.42 m,
    // d_ew 0.40 m, wrist centre to flange 0.126 m; TCP 0.15 m beyond the flange (planner.toml).
    let (d_bs, reach, wrist_above_tcp) = (0.36, 0.42 + 0.40, 0.126 + 0.15);
    let cfg = SceneConfig::default();
    let w = cfg.workspace;
    let wrist_distance = |x: f64, y: f64, tcp_z: f64| {
        let dz = tcp_z + wrist_above_tcp - d_bs;
        (x * x + y * y + dz * dz).sqrt()
    };
    for spec in &CATALOGUE {
        let grasp_z = cfg.table.top_z_m + 0.5 * spec.size_m[2] + spec.grasp.offset_m[2];
        for x in w.x_m {
            for y in w.y_m {
                // Grasp and the pre-grasp waypoint 5 cm above it.
                for z in [grasp_z, grasp_z + 0.05] {
                    let d = wrist_distance(x, y, z);
                    assert!(
                        d <= 0.9 * reach,
                        "{} at ({x}, {y}, {z}): wrist {d} m",
                        spec.phrase
                    );
                }
            }
        }
    }
    let [px, py, pz] = cfg.place.center_m;
    let d = wrist_distance(px, py, pz + 0.10);
    assert!(d <= 0.9 * reach, "place: wrist {d} m");
    // The place box stands clear of the workspace.
    let p = cfg.place;
    assert!(p.center_m[1] + p.half_extent_m[1] < w.y_m[0] - 0.02);
}
