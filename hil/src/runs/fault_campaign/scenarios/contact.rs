//! An upward push on the flange mid-approach: the controller's contact check.

use serde_json::json;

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

pub(super) fn contact(o: &FaultOptions, p: &mut dyn FnMut(&str)) -> ScenarioResult {
    use lbrgrasp_shared::dynamics::{flange_pose, jacobian};
    use lbrgrasp_shared::{JointVector, Model};
    let model = Model::iiwa14();
    let flange = move |q: &[f64; 7]| {
        flange_pose(&model, &JointVector::from(*q))
            .translation
            .vector
    };
    let mut phase = 0;
    let mut t_push = 0.0;
    let mut p0 = nalgebra::Vector3::zeros();
    let mut give_way: f64 = 0.0;
    let mut fault_after: Option<f64> = None;
    let mut push_dir = nalgebra::Vector3::zeros();
    let mut into_before_fault: f64 = 0.0;
    let mut into_after_fault: f64 = 0.0;
    let mut along_at_fault: Option<f64> = None;
    let mut force_at_fault: Option<f64> = None;
    let mut hook = Hook::new(120.0, move |b: &mut Base, ctx| {
        let s = ctx.robot_state;
        match phase {
            0 if b.mid_approach(0.5) && b.qd_max > MOVING_QD => {
                // Upwards, against the descent to the object: the arm comes down on a hand on
                // the table. (A horizontal push mostly loads A1 and the light A3, whose
                // tracking bound, fault 104, then trips first in the mock: see CONTACT_RAMP_S.)
                let v = jacobian(&model, &JointVector::from(s.q)).fixed_rows::<3>(0)
                    * JointVector::from(s.qd);
                let dir = nalgebra::Vector3::z();
                let f = dir * CONTACT_FORCE_N;
                push_dir = dir;
                b.injected = true;
                t_push = ctx.t_s;
                p0 = flange(&s.q);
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
                phase = 1;
            }
            1 => {
                let dir = push_dir;
                let since = ctx.t_s - t_push;
                let ramp = (since / CONTACT_RAMP_S)
                    .min((CONTACT_S - since) / CONTACT_RAMP_S)
                    .clamp(0.0, 1.0);
                let f = dir * (CONTACT_FORCE_N * ramp);
                ctx.robot.set_contact_force([f.x, f.y, f.z]);
                // Along the push: negative = the arm moving on into whatever pushes.
                let along = (flange(&s.q) - p0).dot(&dir);
                match fault_after {
                    None => into_before_fault = into_before_fault.max(-along),
                    Some(_) => {
                        let at = *along_at_fault.get_or_insert(along);
                        into_after_fault = into_after_fault.max(at - along);
                        give_way = give_way.max(along - at);
                    }
                }
                if fault_after.is_none() && b.controller_fault.is_some() {
                    fault_after = Some(ctx.t_s - t_push);
                    // The push when the rig saw the fault (it reads controller states as they
                    // come, every 5 ms): an upper bound of the push at the fault.
                    force_at_fault = Some(ramp * CONTACT_FORCE_N);
                }
                if ctx.t_s >= t_push + CONTACT_S {
                    ctx.robot.set_contact_force([0.0; 3]);
                    say(ctx, "contact released");
                    phase = 2;
                }
            }
            2 if b.rested(0.5) => {
                let code = b.controller_fault;
                b.fig("fault_code", code);
                b.fig("time_to_fault_s", fault_after.map(|v| round(v, 3)));
                b.fig(
                    "travel_into_push_before_fault_m",
                    round(into_before_fault, 4),
                );
                b.fig("travel_into_push_after_fault_m", round(into_after_fault, 4));
                b.fig("give_way_after_fault_m", round(give_way, 4));
                b.fig("force_at_fault_n", force_at_fault.map(|f| round(f, 1)));
                b.fig(
                    "max_external_torque_nm_at_rest",
                    json!(s.external_torque.map(|x| round(x.abs(), 1))),
                );
                if code != Some(108) {
                    b.problem(format!("controller fault {code:?}, expected 108 (contact)"));
                }
                // 30 N·m on A2 at the flange's ~0.7 m reach is ~43 N; the 5 ms debounce and the
                // rig's view of the controller state (5 ms) add a few N of the 200 N/s ramp.
                if force_at_fault.is_none_or(|f| f > CONTACT_DETECT_N) {
                    b.problem(format!(
                        "no contact fault by {CONTACT_DETECT_N} N of push (fault after \
                         {fault_after:?} s at {force_at_fault:?} N)"
                    ));
                }
                // Once the fault latched, the damped hold must not drive the flange on into
                // the push (braking from the approach speed aside: a few mm), and it must
                // hold: yield no more than 5 cm to the 60 N.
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
                b.notes.push(format!(
                    "{CONTACT_FORCE_N:.0} N push at {t_push:.2} s for {CONTACT_S:.1} s: fault {} \
                     after {} (push at {} N); the flange moved {:.1} mm into \
                     the push before the fault, {:.1} mm after it, then gave way {:.1} mm",
                    code.map_or("none".into(), |c| c.to_string()),
                    fault_after.map_or("-".into(), |t| format!("{:.0} ms", t * 1e3)),
                    force_at_fault.map_or("-".into(), |f| format!("{f:.0}")),
                    into_before_fault * 1e3,
                    into_after_fault * 1e3,
                    give_way * 1e3
                ));
                b.concluded = true;
                phase = 3;
            }
            2 if ctx.t_s > t_push + 15.0 => {
                b.problem("arm not at rest 15 s after the contact");
                return Some("no rest after the contact".into());
            }
            _ => {}
        }
        None
    });
    run_hooked(o, "contact", 150.0, Expect::default(), &mut hook, p)
}
