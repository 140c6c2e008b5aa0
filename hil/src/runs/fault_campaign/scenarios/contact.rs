//! An upward push on the flange mid-approach: the controller's contact check.

use lbrgrasp_shared::dynamics::{flange_pose, jacobian};
use lbrgrasp_shared::reason::Reason;
use lbrgrasp_shared::{JointVector, Model};
use nalgebra::Vector3;
use serde_json::json;

use crate::rig::HookCtx;
use crate::runs::fault_campaign::harness::{
    round, run_hooked, say, Base, Expect, FaultOptions, Hook, ScenarioResult, MOVING_QD,
};

/// Push on the flange, N (ISO/TS 15066 allows 140 N quasi-static on a hand).
const CONTACT_FORCE_N: f64 = 60.0;
/// How long the push lasts, s (ramps included).
const CONTACT_S: f64 = 1.0;
/// The push rises linearly to its force over this time and falls back to zero over the same
/// time at the end, s: a hand pressed against the arm and let go, not a rigid impact. The
/// mock's arm has no rotor inertia (the URDF's links only) and is much lighter than the real
/// one about A3 and the wrist: a 100 N step on its flange spins A3 or A6 past the velocity
/// limit within a few ms, and the robot's own safety stop comes first.
const CONTACT_RAMP_S: f64 = 0.3;
/// The contact fault must have latched before the push reached this, N.
const CONTACT_DETECT_N: f64 = 55.0;

/// The contact scenario's state between world-loop iterations.
struct Contact {
    model: Model,
    phase: u32,
    t_push: f64,
    p0: Vector3<f64>,
    give_way: f64,
    fault_after: Option<f64>,
    push_dir: Vector3<f64>,
    into_before_fault: f64,
    into_after_fault: f64,
    along_at_fault: Option<f64>,
    force_at_fault: Option<f64>,
}

pub(super) fn contact(o: &FaultOptions, p: &mut dyn FnMut(&str)) -> ScenarioResult {
    let mut c = Contact {
        model: Model::iiwa14(),
        phase: 0,
        t_push: 0.0,
        p0: Vector3::zeros(),
        give_way: 0.0,
        fault_after: None,
        push_dir: Vector3::zeros(),
        into_before_fault: 0.0,
        into_after_fault: 0.0,
        along_at_fault: None,
        force_at_fault: None,
    };
    let mut hook = Hook::new(120.0, move |b: &mut Base, ctx| c.tick(b, ctx));
    run_hooked(o, "contact", 150.0, Expect::default(), &mut hook, p)
}

impl Contact {
    fn flange(&self, q: &[f64; 7]) -> Vector3<f64> {
        flange_pose(&self.model, &JointVector::from(*q))
            .translation
            .vector
    }

    fn tick(&mut self, b: &mut Base, ctx: &mut HookCtx<'_>) -> Option<String> {
        match self.phase {
            0 if b.mid_approach(0.5) && b.qd_max > MOVING_QD => self.start(b, ctx),
            1 => self.push(b, ctx),
            2 if b.rested(0.5) => self.conclude(b, ctx),
            2 if ctx.t_s > self.t_push + 15.0 => {
                b.problem("arm not at rest 15 s after the contact");
                return Some("no rest after the contact".into());
            }
            _ => {}
        }
        None
    }

    /// Mid-approach: the push begins.
    fn start(&mut self, b: &mut Base, ctx: &mut HookCtx<'_>) {
        let s = ctx.robot_state;
        // Upwards, against the descent to the object: the arm comes down on a hand on the
        // table. (A horizontal push mostly loads A1 and the light A3, whose tracking bound,
        // fault 104, then trips first in the mock: see CONTACT_RAMP_S.)
        let v = jacobian(&self.model, &JointVector::from(s.q)).fixed_rows::<3>(0)
            * JointVector::from(s.qd);
        let dir = Vector3::z();
        let f = dir * CONTACT_FORCE_N;
        self.push_dir = dir;
        b.injected = true;
        self.t_push = ctx.t_s;
        self.p0 = self.flange(&s.q);
        b.fig("flange_speed_at_contact_m_s", round(v.norm(), 3));
        b.fig(
            "contact_force_n",
            json!([round(f.x, 1), round(f.y, 1), round(f.z, 1)]),
        );
        say(
            ctx,
            &format!(
                "contact: an upward push on the flange, rising to \
                 {CONTACT_FORCE_N:.0} N in {CONTACT_RAMP_S} s"
            ),
        );
        self.phase = 1;
    }

    /// The push, ramped up and down; how far the flange moves into it and gives way.
    fn push(&mut self, b: &mut Base, ctx: &mut HookCtx<'_>) {
        let s = ctx.robot_state;
        let dir = self.push_dir;
        let since = ctx.t_s - self.t_push;
        let ramp = (since / CONTACT_RAMP_S)
            .min((CONTACT_S - since) / CONTACT_RAMP_S)
            .clamp(0.0, 1.0);
        let f = dir * (CONTACT_FORCE_N * ramp);
        ctx.robot.set_contact_force([f.x, f.y, f.z]);
        // Along the push: negative = the arm moving on into whatever pushes.
        let along = (self.flange(&s.q) - self.p0).dot(&dir);
        match self.fault_after {
            None => self.into_before_fault = self.into_before_fault.max(-along),
            Some(_) => {
                let at = *self.along_at_fault.get_or_insert(along);
                self.into_after_fault = self.into_after_fault.max(at - along);
                self.give_way = self.give_way.max(along - at);
            }
        }
        if self.fault_after.is_none() && b.controller_fault.is_some() {
            self.fault_after = Some(ctx.t_s - self.t_push);
            // The push when the rig saw the fault (it reads controller states as they come,
            // every 5 ms): an upper bound of the push at the fault.
            self.force_at_fault = Some(ramp * CONTACT_FORCE_N);
        }
        if ctx.t_s >= self.t_push + CONTACT_S {
            ctx.robot.set_contact_force([0.0; 3]);
            say(ctx, "contact released");
            self.phase = 2;
        }
    }

    /// At rest after the push: the figures and the checks.
    fn conclude(&mut self, b: &mut Base, ctx: &mut HookCtx<'_>) {
        let s = ctx.robot_state;
        let code = b.controller_fault;
        let (fault_after, force_at_fault) = (self.fault_after, self.force_at_fault);
        b.fig("fault_code", code);
        b.fig("time_to_fault_s", fault_after.map(|v| round(v, 3)));
        b.fig(
            "travel_into_push_before_fault_m",
            round(self.into_before_fault, 4),
        );
        b.fig(
            "travel_into_push_after_fault_m",
            round(self.into_after_fault, 4),
        );
        b.fig("give_way_after_fault_m", round(self.give_way, 4));
        b.fig("force_at_fault_n", force_at_fault.map(|f| round(f, 1)));
        b.fig(
            "max_external_torque_nm_at_rest",
            json!(s.external_torque.map(|x| round(x.abs(), 1))),
        );
        self.check(b, code);
        b.notes.push(format!(
            "{CONTACT_FORCE_N:.0} N push at {:.2} s for {CONTACT_S:.1} s: fault {} \
             after {} (push at {} N); the flange moved {:.1} mm into \
             the push before the fault, {:.1} mm after it, then gave way {:.1} mm",
            self.t_push,
            code.map_or("none".into(), |c| c.to_string()),
            fault_after.map_or("-".into(), |t| format!("{:.0} ms", t * 1e3)),
            force_at_fault.map_or("-".into(), |f| format!("{f:.0}")),
            self.into_before_fault * 1e3,
            self.into_after_fault * 1e3,
            self.give_way * 1e3
        ));
        b.concluded = true;
        self.phase = 3;
    }

    /// The contact fault, soon enough, and a hold that neither moves on into the push nor
    /// yields to it.
    fn check(&self, b: &mut Base, code: Option<u32>) {
        let (fault_after, force_at_fault) = (self.fault_after, self.force_at_fault);
        let (into_after_fault, give_way) = (self.into_after_fault, self.give_way);
        if code != Some(u32::from(Reason::ExternalTorque.code())) {
            b.problem(format!("controller fault {code:?}, expected 108 (contact)"));
        }
        // 30 N·m on A2 at the flange's ~0.7 m reach is ~43 N; the 5 ms debounce and the rig's
        // view of the controller state (5 ms) add a few N of the 200 N/s ramp.
        if force_at_fault.is_none_or(|f| f > CONTACT_DETECT_N) {
            b.problem(format!(
                "no contact fault by {CONTACT_DETECT_N} N of push (fault after \
                 {fault_after:?} s at {force_at_fault:?} N)"
            ));
        }
        // Once the fault latched, the damped hold must not drive the flange on into the push
        // (braking from the approach speed aside: a few mm), and it must hold: yield no more
        // than 5 cm to the 60 N.
        if into_after_fault > 0.01 {
            b.problem(format!(
                "the flange moved on {into_after_fault:.3} m into the push after the \
                 fault (bound 0.01 m)"
            ));
        }
        if give_way > 0.05 {
            b.problem(format!(
                "the flange gave way {give_way:.3} m to the push (bound 0.05 m)"
            ));
        }
    }
}
