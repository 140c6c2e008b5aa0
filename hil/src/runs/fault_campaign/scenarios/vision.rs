//! Vision faults: NaN poses, outliers, a dropout, a wrong label, a teleported object.

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use lbrgrasp_shared::msg::{
    ObjectPose, Phrase, VisionQuery, SERVICE_OBJECT_POSE, SERVICE_VISION_QUERY,
};
use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use rand::SeedableRng;
use serde_json::json;

use crate::rig::HookError;
use crate::runs::fault_campaign::harness::{
    round, run_hooked, say, Base, Expect, FaultOptions, Hook, ScenarioResult,
};
use crate::world::scene::ObjectState;
use crate::world::vision::ipc::{monotonic_ns, open_service, Factory, Svc};

struct PosePort {
    _node: Node<Svc>,
    _svc: Factory<ObjectPose>,
    _qsvc: Factory<VisionQuery>,
    publisher: Publisher<Svc, ObjectPose, ()>,
    queries: Subscriber<Svc, VisionQuery, ()>,
}

fn pose_port(prefix: &str) -> Result<PosePort, String> {
    let node = NodeBuilder::new()
        .create::<Svc>()
        .map_err(|e| format!("node: {e:?}"))?;
    let (_, svc) = open_service::<ObjectPose>(&node, prefix, &SERVICE_OBJECT_POSE)
        .map_err(|e| e.to_string())?;
    let (_, qsvc) = open_service::<VisionQuery>(&node, prefix, &SERVICE_VISION_QUERY)
        .map_err(|e| e.to_string())?;
    let publisher = svc
        .publisher_builder()
        .create()
        .map_err(|e| format!("pose publisher: {e:?}"))?;
    let queries = qsvc
        .subscriber_builder()
        .create()
        .map_err(|e| format!("query subscriber: {e:?}"))?;
    Ok(PosePort {
        _node: node,
        _svc: svc,
        _qsvc: qsvc,
        publisher,
        queries,
    })
}

fn pose_msg(query_id: u64, label: &str, p: [f64; 3], q: [f64; 4]) -> ObjectPose {
    ObjectPose {
        query_id,
        capture_ns: monotonic_ns().saturating_sub(33_000_000),
        position: p,
        orientation: q,
        confidence: 0.9,
        label: Phrase::new(label).unwrap_or_default(),
    }
}

pub(super) fn vision(o: &FaultOptions, p: &mut dyn FnMut(&str)) -> ScenarioResult {
    let port: std::rc::Rc<std::cell::RefCell<Option<PosePort>>> = Default::default();
    let port_b = std::rc::Rc::clone(&port);
    let mut query_id = 0;
    let mut phase = 0;
    let mut t_phase = 0.0;
    let mut sent = 0;
    let mut target_ref: Option<[f64; 3]> = None;
    let mut max_target_step: f64 = 0.0;
    let mut hidden = Vec::new();
    let mut t_teleport = 0.0;
    let mut next_pub = 0.0;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(o.seed ^ 0x5eed);
    let mut hook = Hook::new(120.0, move |b: &mut Base, ctx| {
        // Bad poses at the camera's rate (30 Hz), between the stand-in's good ones.
        let frame = ctx.t_s >= next_pub;
        if frame {
            next_pub = ctx.t_s + 1.0 / 30.0;
        }
        let mut guard = port.borrow_mut();
        let Some(port) = guard.as_mut() else {
            return Some("no pose port".into());
        };
        while let Ok(Some(q)) = port.queries.receive() {
            query_id = q.payload().query_id;
        }
        // Target steps while bad poses are in the air (phases 1..=4).
        if let Some((_, st)) = b.status {
            let tp = st.target_position;
            if (1..=4).contains(&phase) && tp.iter().any(|v| *v != 0.0) {
                if let Some(r) = target_ref {
                    let d =
                        ((tp[0] - r[0]).powi(2) + (tp[1] - r[1]).powi(2) + (tp[2] - r[2]).powi(2))
                            .sqrt();
                    max_target_step = max_target_step.max(d);
                }
            }
        }
        let truth = {
            let sc = ctx.scene.lock().unwrap_or_else(|e| e.into_inner());
            sc.object_pose(0, ctx.t_s)
        };
        let truth_p = truth.map(|t| [t.translation.x, t.translation.y, t.translation.z]);
        let quat = truth.map_or([1.0, 0.0, 0.0, 0.0], |t| {
            let q = t.rotation.quaternion();
            [q.w, q.i, q.j, q.k]
        });
        let mut publish = |m: ObjectPose| {
            if frame && port.publisher.send_copy(m).is_ok() {
                sent += 1;
            }
        };
        match phase {
            0 if b.moving_since.is_some() && ctx.t_s > b.moving_since.unwrap_or(0.0) + 0.1 => {
                target_ref = b.status.map(|(_, s)| s.target_position);
                b.injected = true;
                phase = 1;
                t_phase = ctx.t_s;
                say(ctx, "vision: NaN poses");
            }
            1 => {
                if let Some(tp) = truth_p {
                    publish(pose_msg(
                        query_id,
                        "orange drill",
                        [f64::NAN, tp[1], tp[2]],
                        quat,
                    ));
                }
                if ctx.t_s > t_phase + 0.5 {
                    phase = 2;
                    t_phase = ctx.t_s;
                    say(ctx, "vision: 0.5 m outliers");
                }
            }
            2 => {
                if let Some(tp) = truth_p {
                    // Isolated 0.5 m jumps in a random horizontal direction, every frame anew
                    // (a consistent jump would be a moved object, which must be followed).
                    let a: f64 = rand::Rng::random_range(&mut rng, 0.0..std::f64::consts::TAU);
                    publish(pose_msg(
                        query_id,
                        "orange drill",
                        [tp[0] + 0.5 * a.cos(), tp[1] + 0.5 * a.sin(), tp[2]],
                        quat,
                    ));
                }
                if ctx.t_s > t_phase + 1.0 {
                    phase = 3;
                    t_phase = ctx.t_s;
                    say(ctx, "vision: wrong label");
                }
            }
            3 => {
                if let Some(tp) = truth_p {
                    publish(pose_msg(
                        query_id,
                        "blue mug",
                        [tp[0] - 0.3, tp[1], tp[2]],
                        quat,
                    ));
                }
                if ctx.t_s > t_phase + 0.5 {
                    phase = 4;
                    t_phase = ctx.t_s;
                    let mut sc = ctx.scene.lock().unwrap_or_else(|e| e.into_inner());
                    hidden = std::mem::take(&mut sc.objects);
                    drop(sc);
                    say(ctx, "vision: 2 s dropout");
                }
            }
            4 if ctx.t_s > t_phase + 2.0 => {
                let mut sc = ctx.scene.lock().unwrap_or_else(|e| e.into_inner());
                sc.objects = std::mem::take(&mut hidden);
                drop(sc);
                b.fig(
                    "max_target_step_under_bad_poses_m",
                    round(max_target_step, 4),
                );
                b.fig("bad_poses_published", sent);
                b.fig("state_after_dropout", format!("{:?}", b.task_state()));
                if max_target_step > 0.05 {
                    b.problem(format!(
                        "planner target moved {max_target_step:.3} m under bad poses"
                    ));
                }
                b.notes.push(format!(
                    "{sent} bad poses (NaN, ±0.5 m, wrong label) + 2 s dropout: target moved \
                         at most {:.1} mm",
                    max_target_step * 1e3
                ));
                phase = 5;
            }
            5 => {
                // Teleport out of reach (1.6 m from the base, on the table).
                let mut sc = ctx.scene.lock().unwrap_or_else(|e| e.into_inner());
                let z = truth_p.map_or(0.0, |t| t[2]);
                if let Some(obj) = sc.objects.first_mut() {
                    obj.state = ObjectState::Resting {
                        pose: Isometry3::from_parts(
                            Translation3::new(1.6, 0.0, z),
                            UnitQuaternion::identity(),
                        ),
                        placed: false,
                    };
                }
                drop(sc);
                t_teleport = ctx.t_s;
                b.fig("teleported_at_state", format!("{:?}", b.task_state()));
                say(ctx, "vision: object teleported to 1.6 m (out of reach)");
                phase = 6;
            }
            6 => {
                // Never a motion toward the bad pose: the TCP must not head for x = 1.6 m.
                if ctx.t_s > t_teleport + 2.0 && b.rested(1.0) {
                    b.fig("teleport_to_hold_s", round(ctx.t_s - 1.0 - t_teleport, 3));
                    b.fig("state_after_teleport", format!("{:?}", b.task_state()));
                    b.concluded = true;
                    return Some(format!(
                        "object out of reach: arm holding, planner {:?}",
                        b.task_state()
                    ));
                }
                if ctx.t_s > t_teleport + 20.0 {
                    b.problem("arm still moving 20 s after the object left the reach");
                    return Some("no hold after teleport".into());
                }
            }
            _ => {}
        }
        None
    })
    .with_before(move |prefix| {
        *port_b.borrow_mut() = Some(pose_port(prefix).map_err(HookError)?);
        Ok(())
    });
    let mut r = run_hooked(o, "vision-faults", 150.0, Expect::default(), &mut hook, p);
    // A planner Failed(reason) after the teleport is the documented outcome too.
    if let Some(end) = r.figures.get("end").and_then(|v| v.as_str()) {
        r.figures.insert(
            "failed_with_reason".into(),
            json!(end.contains("planner failed")),
        );
    }
    r
}
