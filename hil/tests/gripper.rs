//! Gripper: timing, grasp tolerances (position, yaw modulo π, tilt, relative speed), friction,
//! the held object following the TCP, place and drop.

use std::f64::consts::PI;

use lbrgrasp_hil::world::gripper::{
    Gripper, GripperCommand, GripperConfig, GripperEvent, GripperEventKind, MissReason,
};
use lbrgrasp_hil::world::scene::{MotionKind, ObjectKind, ObjectState, Scene, SceneConfig};
use lbrgrasp_shared::msg;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

const DT: f64 = 0.001;

/// Steps the gripper from `t0` for `duration` with the TCP given by `tcp(t)`; returns the
/// events and the end time.
fn run(
    g: &mut Gripper,
    scene: &mut Scene,
    t0: f64,
    duration: f64,
    tcp: impl Fn(f64, &Scene) -> Isometry3<f64>,
) -> (Vec<GripperEvent>, f64) {
    let mut events = Vec::new();
    let n = (duration / DT).round() as usize;
    let mut t = t0;
    for k in 0..=n {
        t = t0 + k as f64 * DT;
        let pose = tcp(t, scene);
        if let Some(e) = g.step(t, &pose, scene) {
            events.push(e);
        }
    }
    (events, t)
}

fn static_scene(kind: ObjectKind) -> Scene {
    Scene::single(&SceneConfig::default(), kind, MotionKind::Static, None, 11)
}

fn grasp_at(scene: &Scene, t: f64) -> Isometry3<f64> {
    scene.grasp_pose(0, t).unwrap_or_else(Isometry3::identity)
}

#[test]
fn closing_on_nothing_takes_the_full_stroke_time() {
    let cfg = GripperConfig::default();
    let mut g = Gripper::new(cfg);
    let mut scene = static_scene(ObjectKind::BlueBlock);
    assert_eq!(g.width_m(), cfg.stroke_m);
    assert_eq!(g.status(), msg::GripperState::OPENED);
    let far = Isometry3::translation(0.0, 0.5, 0.6);
    g.step(0.0, &far, &mut scene);
    g.command(GripperCommand::Close { force_n: 50.0 });
    assert_eq!(g.status(), msg::GripperState::MOVING);
    let (events, _) = run(&mut g, &mut scene, 0.0, 1.0, |_, _| far);
    assert_eq!(events.len(), 1, "{events:?}");
    assert!(
        (events[0].t_s - cfg.close_time_s).abs() < 2.0 * DT,
        "{events:?}"
    );
    assert!(matches!(
        events[0].kind,
        GripperEventKind::Missed {
            object: None,
            reason: MissReason::NothingBetweenJaws,
            ..
        }
    ));
    assert_eq!(g.width_m(), 0.0);
    // What a driver reports: closed on nothing.
    assert_eq!(g.status(), msg::GripperState::EMPTY);
    // Opening takes open_time_s.
    g.command(GripperCommand::Open);
    let (_, _) = run(&mut g, &mut scene, 1.0, 0.5 * cfg.open_time_s, |_, _| far);
    assert!((g.width_m() - 0.5 * cfg.stroke_m).abs() < 1e-3 * cfg.stroke_m + 1e-9);
    assert!(g.is_moving());
    assert_eq!(g.status(), msg::GripperState::MOVING);
    let (_, _) = run(
        &mut g,
        &mut scene,
        1.0 + 0.5 * cfg.open_time_s,
        cfg.open_time_s,
        |_, _| far,
    );
    assert_eq!(g.width_m(), cfg.stroke_m);
    assert!(!g.is_moving());
    assert_eq!(g.status(), msg::GripperState::OPENED);
}

#[test]
fn grasp_at_the_grasp_frame_holds_carries_and_places() {
    let cfg = GripperConfig::default();
    let mut g = Gripper::new(cfg);
    let mut scene = static_scene(ObjectKind::OrangeDrill);
    let spec = ObjectKind::OrangeDrill.spec();
    let grasp = grasp_at(&scene, 0.0);
    g.step(0.0, &grasp, &mut scene);
    g.command(GripperCommand::Close { force_n: 100.0 });
    let (events, t) = run(&mut g, &mut scene, 0.0, 0.6, |_, _| grasp);
    assert_eq!(events.len(), 1, "{events:?}");
    let expected = (cfg.stroke_m - spec.grasp.width_m) / cfg.stroke_m * cfg.close_time_s;
    assert!(
        (events[0].t_s - expected).abs() < 2.0 * DT,
        "{events:?} vs {expected}"
    );
    let GripperEventKind::Grasped { object: 0, check } = events[0].kind else {
        panic!("expected a grasp, got {events:?}");
    };
    assert!(check.position_error_m < 1e-9 && check.relative_speed_mps < 1e-9);
    assert_eq!(g.width_m(), spec.grasp.width_m);
    assert_eq!(g.force_n(), 100.0);
    assert_eq!(g.status(), msg::GripperState::HOLDING);
    let payload = g.payload(&scene);
    assert_eq!(payload.map(|p| p.mass_kg), Some(spec.mass_kg));
    let com = payload.map(|p| p.com_in_tcp_m).unwrap_or_default();
    // The drill's centre is the grasp offset away from the TCP.
    let [ox, oy, oz] = spec.grasp.offset_m;
    assert!((com.norm() - Vector3::new(ox, oy, oz).norm()).abs() < 1e-9);

    // Carry it over the place box (straight line, 2 s), 5 cm above the floor.
    let [px, py, pz] = scene.cfg.place.center_m;
    // TCP such that the drill's centre ends 5 cm above the box centre, yaw unchanged.
    let object0 = scene.motion_pose0();
    let target_object = Isometry3::from_parts(
        Translation3::new(px, py, pz + 0.05 + 0.5 * spec.size_m[2]),
        object0.rotation,
    );
    let lift_to = target_object * object0.inverse() * grasp;
    let start = grasp;
    let t0 = t;
    let (events, t) = run(&mut g, &mut scene, t0, 2.0, |t, _| {
        let s = ((t - t0) / 2.0).clamp(0.0, 1.0);
        Isometry3::from_parts(
            Translation3::from(
                start
                    .translation
                    .vector
                    .lerp(&lift_to.translation.vector, s),
            ),
            start.rotation,
        )
    });
    assert!(events.is_empty(), "{events:?}");
    // The object followed the TCP rigidly.
    let obj = scene.object_pose(0, t).unwrap_or_else(Isometry3::identity);
    let rel = lift_to.inverse() * obj;
    let expected_rel = grasp.inverse() * static_scene(ObjectKind::OrangeDrill).motion_pose0();
    assert!((rel.translation.vector - expected_rel.translation.vector).norm() < 1e-9);
    assert!(matches!(scene.objects[0].state, ObjectState::Held { .. }));

    g.command(GripperCommand::Open);
    let (events, _) = run(&mut g, &mut scene, t, 0.5, |_, _| lift_to);
    assert_eq!(events.len(), 1, "{events:?}");
    assert!(
        matches!(events[0].kind, GripperEventKind::Placed { object: 0, .. }),
        "{events:?}"
    );
    assert!(matches!(
        scene.objects[0].state,
        ObjectState::Resting { placed: true, .. }
    ));
    assert_eq!(g.payload(&scene), None);
    // It rests flat on the box floor.
    let rest = scene
        .object_pose(0, 100.0)
        .unwrap_or_else(Isometry3::identity);
    assert!((rest.translation.z - (pz + 0.5 * spec.size_m[2])).abs() < 1e-12);
}

trait Pose0 {
    fn motion_pose0(&self) -> Isometry3<f64>;
}

impl Pose0 for Scene {
    fn motion_pose0(&self) -> Isometry3<f64> {
        self.objects[0].motion.pose_at(0.0)
    }
}

fn close_with_tcp(kind: ObjectKind, tcp: Isometry3<f64>) -> Vec<GripperEvent> {
    let mut g = Gripper::new(GripperConfig::default());
    let mut scene = static_scene(kind);
    g.step(0.0, &tcp, &mut scene);
    g.command(GripperCommand::Close { force_n: 100.0 });
    run(&mut g, &mut scene, 0.0, 0.6, |_, _| tcp).0
}

#[test]
fn tolerances_decide_the_grasp() {
    let cfg = GripperConfig::default();
    let scene = static_scene(ObjectKind::Hammer);
    let grasp = grasp_at(&scene, 0.0);
    // Offsets in the grasp frame: x across the jaws, y along the closing axis, z approach.
    let shifted = |x: f64, y: f64, z: f64| grasp * Translation3::new(x, y, z);
    let yawed = |a: f64| grasp * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), a);
    let tilted = |a: f64| grasp * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), a);
    let first = |ev: Vec<GripperEvent>| ev.into_iter().next().map(|e| e.kind);

    let ok = |k: Option<GripperEventKind>| matches!(k, Some(GripperEventKind::Grasped { .. }));
    let miss = |k: Option<GripperEventKind>, r: MissReason| matches!(k, Some(GripperEventKind::Missed { reason, object: Some(0), .. }) if reason == r);
    let hammer = |tcp| first(close_with_tcp(ObjectKind::Hammer, tcp));
    let (tx, tz) = (cfg.across_jaw_tolerance_m, cfg.height_tolerance_m);
    // Across the jaws: the pad tolerance plus the hammer's 0.06 m of usable handle.
    let hx = tx + ObjectKind::Hammer.spec().grasp.handle_half_length_m;
    assert!(ok(hammer(shifted(0.9 * hx, 0.0, 0.0))));
    assert!(miss(
        hammer(shifted(-1.2 * hx, 0.0, 0.0)),
        MissReason::Position
    ));
    // A compact block has no handle: the pad tolerance alone.
    let cube = static_scene(ObjectKind::OrangeBlock);
    let c = grasp_at(&cube, 0.0);
    assert!(miss(
        first(close_with_tcp(
            ObjectKind::OrangeBlock,
            c * Translation3::new(1.2 * tx, 0.0, 0.0)
        )),
        MissReason::Position
    ));
    assert!(ok(hammer(shifted(0.0, 0.0, -0.8 * tz))));
    assert!(miss(
        hammer(shifted(0.0, 0.0, 1.5 * tz)),
        MissReason::Position
    ));
    // Along the closing axis the jaws centre the handle while it lies between them:
    // (0.085 - 0.028) / 2 - 0.005 = 0.0235 m for the hammer.
    assert!(ok(hammer(shifted(0.0, 0.022, 0.0))));
    assert!(ok(hammer(shifted(0.0, -0.022, 0.0))));
    assert!(miss(hammer(shifted(0.0, 0.026, 0.0)), MissReason::Position));
    // A 48 mm block leaves only (0.085 - 0.048) / 2 - 0.005 = 0.0135 m.
    let block = static_scene(ObjectKind::GreenBlock);
    let g = grasp_at(&block, 0.0);
    assert!(miss(
        first(close_with_tcp(
            ObjectKind::GreenBlock,
            g * Translation3::new(0.0, 0.016, 0.0)
        )),
        MissReason::Position
    ));
    assert!(ok(first(close_with_tcp(
        ObjectKind::GreenBlock,
        g * Translation3::new(0.0, -0.011, 0.0)
    ))));
    assert!(ok(first(close_with_tcp(
        ObjectKind::Hammer,
        yawed(0.8 * cfg.yaw_tolerance_rad)
    ))));
    // The jaws are symmetric: a half turn is the same grasp.
    assert!(ok(first(close_with_tcp(ObjectKind::Hammer, yawed(PI)))));
    assert!(ok(first(close_with_tcp(
        ObjectKind::Hammer,
        yawed(PI - 0.8 * cfg.yaw_tolerance_rad)
    ))));
    assert!(miss(
        first(close_with_tcp(
            ObjectKind::Hammer,
            yawed(1.5 * cfg.yaw_tolerance_rad)
        )),
        MissReason::Yaw
    ));
    assert!(miss(
        first(close_with_tcp(
            ObjectKind::Hammer,
            tilted(1.5 * cfg.tilt_tolerance_rad)
        )),
        MissReason::Tilt
    ));
    // After a miss the jaws close fully and report nothing more.
    let all = close_with_tcp(ObjectKind::Hammer, shifted(0.0, 0.03, 0.0));
    assert_eq!(all.len(), 1, "{all:?}");
}

#[test]
fn relative_speed_decides_on_a_moving_object() {
    let cfg = SceneConfig::default();
    let moving = || {
        Scene::single(
            &cfg,
            ObjectKind::GreenBlock,
            MotionKind::Linear,
            Some(0.2),
            4,
        )
    };
    // TCP held still where the grasp frame is at contact time: the block slides through.
    let mut scene = moving();
    let mut g = Gripper::new(GripperConfig::default());
    let spec = ObjectKind::GreenBlock.spec();
    let stroke = g.config().stroke_m;
    let t_contact = 1.0 + (stroke - spec.grasp.width_m) / stroke * g.config().close_time_s;
    let fixed = grasp_at(&scene, t_contact);
    g.step(1.0, &fixed, &mut scene);
    g.command(GripperCommand::Close { force_n: 60.0 });
    let (ev, _) = run(&mut g, &mut scene, 1.0, 0.6, |_, _| fixed);
    assert!(
        matches!(
            ev.first().map(|e| &e.kind),
            Some(GripperEventKind::Missed {
                reason: MissReason::RelativeSpeed,
                ..
            })
        ),
        "{ev:?}"
    );
    // TCP tracking the grasp frame: grasped, and the block then leaves its conveyor path.
    let mut scene = moving();
    let mut g = Gripper::new(GripperConfig::default());
    let start = grasp_at(&scene, 1.0);
    g.step(1.0 - DT, &grasp_at(&scene, 1.0 - DT), &mut scene);
    g.step(1.0, &start, &mut scene);
    g.command(GripperCommand::Close { force_n: 60.0 });
    let (ev, t) = run(&mut g, &mut scene, 1.0, 0.6, |t, s| {
        if s.objects[0].state == ObjectState::Free {
            s.grasp_pose(0, t).unwrap_or_else(Isometry3::identity)
        } else {
            Isometry3::translation(0.0, 0.0, 0.1) * start
        }
    });
    assert!(
        matches!(
            ev.first().map(|e| &e.kind),
            Some(GripperEventKind::Grasped { .. })
        ),
        "{ev:?}"
    );
    let held = scene.object_pose(0, t).unwrap_or_else(Isometry3::identity);
    let free = scene.objects[0].motion.pose_at(t);
    assert!((held.translation.vector - free.translation.vector).norm() > 0.05);
}

#[test]
fn weak_grip_lets_a_heavy_object_slip() {
    let mut g = Gripper::new(GripperConfig::default());
    let mut scene = static_scene(ObjectKind::OrangeDrill);
    let grasp = grasp_at(&scene, 0.0);
    g.step(0.0, &grasp, &mut scene);
    // 2 · 0.5 · F ≥ 2 · 1.3 kg · 9.81 m/s² needs F ≥ 25.5 N; 20 N is not enough.
    g.command(GripperCommand::Close { force_n: 20.0 });
    let (ev, _) = run(&mut g, &mut scene, 0.0, 0.6, |_, _| grasp);
    let Some(GripperEventKind::Slipped { required_n, .. }) = ev.first().map(|e| e.kind.clone())
    else {
        panic!("expected a slip, got {ev:?}");
    };
    assert!((required_n - 2.0 * 1.3 * 9.81 / (2.0 * 0.5)).abs() < 1e-9);
    assert_eq!(scene.objects[0].state, ObjectState::Free);
    assert_eq!(g.payload(&scene), None);
}

#[test]
fn release_away_from_the_box_drops_the_object() {
    let mut g = Gripper::new(GripperConfig::default());
    let mut scene = static_scene(ObjectKind::Scissors);
    let grasp = grasp_at(&scene, 0.0);
    g.step(0.0, &grasp, &mut scene);
    g.command(GripperCommand::Close { force_n: 40.0 });
    let (ev, t) = run(&mut g, &mut scene, 0.0, 0.6, |_, _| grasp);
    assert!(matches!(
        ev.first().map(|e| &e.kind),
        Some(GripperEventKind::Grasped { .. })
    ));
    let up = Isometry3::translation(0.0, 0.0, 0.2) * grasp;
    let (_, t) = run(&mut g, &mut scene, t, 0.5, |_, _| up);
    g.command(GripperCommand::Open);
    let (ev, _) = run(&mut g, &mut scene, t, 0.5, |_, _| up);
    assert!(
        matches!(
            ev.first().map(|e| &e.kind),
            Some(GripperEventKind::Dropped { object: 0, .. })
        ),
        "{ev:?}"
    );
    assert!(matches!(
        scene.objects[0].state,
        ObjectState::Resting { placed: false, .. }
    ));
    let rest = scene
        .object_pose(0, 10.0)
        .unwrap_or_else(Isometry3::identity);
    let spec = ObjectKind::Scissors.spec();
    assert!((rest.translation.z - (scene.cfg.table.top_z_m + 0.5 * spec.size_m[2])).abs() < 1e-12);
}

#[test]
fn commands_come_from_validated_payloads() {
    use lbrgrasp_shared::msg;
    let close = msg::GripperCommand {
        seq: 1,
        action: msg::GripperCommand::CLOSE,
        reserved: 0,
        width_m: 0.04,
        force_n: 80.0,
    };
    assert_eq!(
        GripperCommand::from_msg(&close),
        Ok(GripperCommand::Close { force_n: 80.0 })
    );
    let open = msg::GripperCommand {
        action: msg::GripperCommand::OPEN,
        ..close
    };
    assert_eq!(GripperCommand::from_msg(&open), Ok(GripperCommand::Open));
    for bad in [
        msg::GripperCommand { action: 7, ..close },
        msg::GripperCommand {
            force_n: f64::NAN,
            ..close
        },
        msg::GripperCommand {
            width_m: -1.0,
            ..close
        },
    ] {
        assert!(GripperCommand::from_msg(&bad).is_err(), "{bad:?}");
    }
}

#[test]
fn a_repeated_close_does_not_restart_the_stroke() {
    // The planner may publish "close" more than once; the closing-axis allowance still counts
    // from the opening where the stroke began, and a miss is reported once.
    let mut g = Gripper::new(GripperConfig::default());
    let mut scene = static_scene(ObjectKind::Hammer);
    let grasp = grasp_at(&scene, 0.0);
    let tcp = grasp * Translation3::new(0.0, 0.022, 0.0);
    g.step(0.0, &tcp, &mut scene);
    g.command(GripperCommand::Close { force_n: 100.0 });
    let (mut events, t) = run(&mut g, &mut scene, 0.0, 0.1, |_, _| tcp);
    g.command(GripperCommand::Close { force_n: 100.0 });
    events.extend(run(&mut g, &mut scene, t, 0.5, |_, _| tcp).0);
    assert_eq!(events.len(), 1, "{events:?}");
    assert!(
        matches!(events[0].kind, GripperEventKind::Grasped { .. }),
        "{events:?}"
    );
}

#[test]
fn lowering_the_force_while_holding_lets_the_object_slip() {
    let mut g = Gripper::new(GripperConfig::default());
    let mut scene = static_scene(ObjectKind::OrangeDrill);
    let grasp = grasp_at(&scene, 0.0);
    g.step(0.0, &grasp, &mut scene);
    g.command(GripperCommand::Close { force_n: 60.0 });
    let (ev, t) = run(&mut g, &mut scene, 0.0, 0.6, |_, _| grasp);
    assert!(matches!(
        ev.first().map(|e| &e.kind),
        Some(GripperEventKind::Grasped { .. })
    ));
    let up = Isometry3::translation(0.0, 0.0, 0.2) * grasp;
    let (ev, t) = run(&mut g, &mut scene, t, 0.3, |_, _| up);
    assert!(ev.is_empty(), "{ev:?}");
    // 20 N cannot carry 1.3 kg (25.5 N needed): it falls onto the table below.
    g.command(GripperCommand::Close { force_n: 20.0 });
    let (ev, _) = run(&mut g, &mut scene, t, 0.3, |_, _| up);
    assert!(
        matches!(
            ev.first().map(|e| &e.kind),
            Some(GripperEventKind::Slipped { object: 0, .. })
        ),
        "{ev:?}"
    );
    assert_eq!(ev.len(), 1, "{ev:?}");
    assert_eq!(g.payload(&scene), None);
    assert!(matches!(
        scene.objects[0].state,
        ObjectState::Resting { placed: false, .. }
    ));
    assert!((g.required_force_n(1.3) - 25.506).abs() < 1e-3);
}
