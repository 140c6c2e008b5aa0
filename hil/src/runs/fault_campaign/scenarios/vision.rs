//! Vision faults: NaN poses, outliers, a dropout, a wrong label, a teleported object.

use std::cell::RefCell;
use std::rc::Rc;

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use lbrgrasp_shared::ipc::{node, open_service, IpcError, OpenService, Svc};
use lbrgrasp_shared::msg::{
    ObjectPose, Phrase, VisionQuery, SERVICE_OBJECT_POSE, SERVICE_VISION_QUERY,
};
use lbrgrasp_shared::time::MonoNs;
use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use rand::SeedableRng;
use serde_json::json;

use crate::rig::{HookCtx, HookError};
use crate::runs::fault_campaign::harness::{
    round, run_hooked, say, Base, Expect, FaultOptions, Hook, ScenarioResult,
};
use crate::world::scene::{ObjectState, SceneObject};

struct PosePort {
    _node: Node<Svc>,
    _svc: OpenService<ObjectPose>,
    _qsvc: OpenService<VisionQuery>,
    publisher: Publisher<Svc, ObjectPose, ()>,
    queries: Subscriber<Svc, VisionQuery, ()>,
}

fn pose_port(prefix: &str) -> Result<PosePort, IpcError> {
    let node = node(None)?;
    let svc = open_service::<ObjectPose>(&node, prefix, &SERVICE_OBJECT_POSE)?;
    let qsvc = open_service::<VisionQuery>(&node, prefix, &SERVICE_VISION_QUERY)?;
    let publisher = svc.publisher()?;
    let queries = qsvc.subscriber()?;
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
        capture_ns: MonoNs::now().as_nanos().saturating_sub(33_000_000),
        position: p,
        orientation: q,
        confidence: 0.9,
        label: Phrase::new(label).unwrap_or_default(),
    }
}

/// The vision-fault scenario's state between world-loop iterations.
struct VisionFaults {
    port: Rc<RefCell<Option<PosePort>>>,
    query_id: u64,
    phase: u32,
    t_phase: f64,
    sent: u64,
    target_ref: Option<[f64; 3]>,
    max_target_step: f64,
    hidden: Vec<SceneObject>,
    t_teleport: f64,
    next_pub: f64,
    rng: rand_chacha::ChaCha8Rng,
}

/// The truth of this iteration: the object's position and orientation (w, x, y, z).
struct Truth {
    p: Option<[f64; 3]>,
    quat: [f64; 4],
}

pub(super) fn vision(o: &FaultOptions, p: &mut dyn FnMut(&str)) -> ScenarioResult {
    let port: Rc<RefCell<Option<PosePort>>> = Default::default();
    let port_b = Rc::clone(&port);
    let mut faults = VisionFaults {
        port,
        query_id: 0,
        phase: 0,
        t_phase: 0.0,
        sent: 0,
        target_ref: None,
        max_target_step: 0.0,
        hidden: Vec::new(),
        t_teleport: 0.0,
        next_pub: 0.0,
        rng: rand_chacha::ChaCha8Rng::seed_from_u64(o.seed ^ 0x5eed),
    };
    let mut hook =
        Hook::new(120.0, move |b: &mut Base, ctx| faults.tick(b, ctx)).with_before(move |prefix| {
            *port_b.borrow_mut() = Some(pose_port(prefix).map_err(|e| HookError(e.to_string()))?);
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

impl VisionFaults {
    fn tick(&mut self, b: &mut Base, ctx: &mut HookCtx<'_>) -> Option<String> {
        // Bad poses at the camera's rate (30 Hz), between the stand-in's good ones.
        let frame = ctx.t_s >= self.next_pub;
        if frame {
            self.next_pub = ctx.t_s + 1.0 / 30.0;
        }
        let port_rc = Rc::clone(&self.port);
        let mut guard = port_rc.borrow_mut();
        let Some(port) = guard.as_mut() else {
            return Some("no pose port".into());
        };
        while let Ok(Some(q)) = port.queries.receive() {
            self.query_id = q.payload().query_id;
        }
        self.track_target_step(b);
        let truth = {
            let sc = ctx.scene.lock().unwrap_or_else(|e| e.into_inner());
            sc.object_pose(0, ctx.t_s)
        };
        let truth = Truth {
            p: truth.map(|t| [t.translation.x, t.translation.y, t.translation.z]),
            quat: truth.map_or([1.0, 0.0, 0.0, 0.0], |t| {
                let q = t.rotation.quaternion();
                [q.w, q.i, q.j, q.k]
            }),
        };
        let port = if frame { Some(port) } else { None };
        match self.phase {
            0 if b.moving_since.is_some() && ctx.t_s > b.moving_since.unwrap_or(0.0) + 0.1 => {
                self.target_ref = b.status.map(|(_, s)| s.target_position);
                b.injected = true;
                self.next_phase(ctx, "vision: NaN poses");
            }
            1..=3 => self.bad_poses(ctx, port, &truth),
            4 if ctx.t_s > self.t_phase + 2.0 => self.end_dropout(b, ctx),
            5 => self.teleport(b, ctx, &truth),
            6 => return self.watch_hold(b, ctx),
            _ => {}
        }
        None
    }

    /// Target steps while bad poses are in the air (phases 1..=4).
    fn track_target_step(&mut self, b: &Base) {
        if let Some((_, st)) = b.status {
            let tp = st.target_position;
            if (1..=4).contains(&self.phase) && tp.iter().any(|v| *v != 0.0) {
                if let Some(r) = self.target_ref {
                    let d =
                        ((tp[0] - r[0]).powi(2) + (tp[1] - r[1]).powi(2) + (tp[2] - r[2]).powi(2))
                            .sqrt();
                    self.max_target_step = self.max_target_step.max(d);
                }
            }
        }
    }

    fn next_phase(&mut self, ctx: &mut HookCtx<'_>, line: &str) {
        self.phase += 1;
        self.t_phase = ctx.t_s;
        say(ctx, line);
    }

    /// Sends one bad pose on a camera frame (`port` is `Some` then).
    fn publish(&mut self, port: &mut Option<&mut PosePort>, m: ObjectPose) {
        if let Some(port) = port {
            if port.publisher.send_copy(m).is_ok() {
                self.sent += 1;
            }
        }
    }

    /// Phases 1–3: NaN poses for 0.5 s, 0.5 m outliers for 1 s, a wrong label for 0.5 s, then
    /// the object hidden from the camera (the dropout).
    fn bad_poses(&mut self, ctx: &mut HookCtx<'_>, mut port: Option<&mut PosePort>, truth: &Truth) {
        let (quat, qid) = (truth.quat, self.query_id);
        match self.phase {
            1 => {
                if let Some(tp) = truth.p {
                    let m = pose_msg(qid, "orange drill", [f64::NAN, tp[1], tp[2]], quat);
                    self.publish(&mut port, m);
                }
                if ctx.t_s > self.t_phase + 0.5 {
                    self.next_phase(ctx, "vision: 0.5 m outliers");
                }
            }
            2 => {
                if let Some(tp) = truth.p {
                    // Isolated 0.5 m jumps in a random horizontal direction, every frame anew
                    // (a consistent jump would be a moved object, which must be followed).
                    let a: f64 = rand::Rng::random_range(&mut self.rng, 0.0..std::f64::consts::TAU);
                    let p = [tp[0] + 0.5 * a.cos(), tp[1] + 0.5 * a.sin(), tp[2]];
                    self.publish(&mut port, pose_msg(qid, "orange drill", p, quat));
                }
                if ctx.t_s > self.t_phase + 1.0 {
                    self.next_phase(ctx, "vision: wrong label");
                }
            }
            _ => {
                if let Some(tp) = truth.p {
                    let m = pose_msg(qid, "blue mug", [tp[0] - 0.3, tp[1], tp[2]], quat);
                    self.publish(&mut port, m);
                }
                if ctx.t_s > self.t_phase + 0.5 {
                    self.phase = 4;
                    self.t_phase = ctx.t_s;
                    let mut sc = ctx.scene.lock().unwrap_or_else(|e| e.into_inner());
                    self.hidden = std::mem::take(&mut sc.objects);
                    drop(sc);
                    say(ctx, "vision: 2 s dropout");
                }
            }
        }
    }

    /// Phase 4 over: the object back in view, the figures of the bad poses.
    fn end_dropout(&mut self, b: &mut Base, ctx: &mut HookCtx<'_>) {
        let mut sc = ctx.scene.lock().unwrap_or_else(|e| e.into_inner());
        sc.objects = std::mem::take(&mut self.hidden);
        drop(sc);
        let (max_target_step, sent) = (self.max_target_step, self.sent);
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
        self.phase = 5;
    }

    /// Phase 5: the object teleported out of reach (1.6 m from the base, on the table).
    fn teleport(&mut self, b: &mut Base, ctx: &mut HookCtx<'_>, truth: &Truth) {
        let mut sc = ctx.scene.lock().unwrap_or_else(|e| e.into_inner());
        let z = truth.p.map_or(0.0, |t| t[2]);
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
        self.t_teleport = ctx.t_s;
        b.fig("teleported_at_state", format!("{:?}", b.task_state()));
        say(ctx, "vision: object teleported to 1.6 m (out of reach)");
        self.phase = 6;
    }

    /// Phase 6: never a motion toward the bad pose; the arm must come to rest.
    fn watch_hold(&mut self, b: &mut Base, ctx: &mut HookCtx<'_>) -> Option<String> {
        if ctx.t_s > self.t_teleport + 2.0 && b.rested(1.0) {
            b.fig(
                "teleport_to_hold_s",
                round(ctx.t_s - 1.0 - self.t_teleport, 3),
            );
            b.fig("state_after_teleport", format!("{:?}", b.task_state()));
            b.concluded = true;
            return Some(format!(
                "object out of reach: arm holding, planner {:?}",
                b.task_state()
            ));
        }
        if ctx.t_s > self.t_teleport + 20.0 {
            b.problem("arm still moving 20 s after the object left the reach");
            return Some("no hold after teleport".into());
        }
        None
    }
}
