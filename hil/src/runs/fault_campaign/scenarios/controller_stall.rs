//! The controller silent for 100 ms mid-approach.

use lbrgrasp_shared::fri::SessionState;

use crate::rig::HookCtx;
use crate::robot::RobotState;
use crate::runs::fault_campaign::harness::{
    freeze, round, run_hooked, say, thaw, Base, Expect, FaultOptions, Hook, RigChild,
    ScenarioResult,
};

pub(super) fn controller_stall(o: &FaultOptions, p: &mut dyn FnMut(&str)) -> ScenarioResult {
    let mut phase = 0;
    let (mut t_stop, mut t_cont, mut t_left, mut t_back) = (0.0, 0.0, None, 0.0);
    let mut entries = 0;
    let mut overlay_asked = false;
    let mut hook = Hook::new(120.0, move |b: &mut Base, ctx| {
        let s = ctx.robot_state;
        match phase {
            0 if b.mid_approach(0.3) => {
                entries = s.counters.commanding_entries;
                if let Some(t) = freeze(b, ctx, RigChild::Controller) {
                    t_stop = t;
                    phase = 1;
                }
            }
            1 => {
                if s.session != SessionState::CommandingActive && t_left.is_none() {
                    t_left = Some(ctx.t_s - t_stop);
                }
                if ctx.t_s >= t_stop + 0.1 {
                    t_cont = thaw(ctx, RigChild::Controller);
                    phase = 2;
                }
            }
            2 => {
                if s.session != SessionState::CommandingActive && t_left.is_none() {
                    t_left = Some(ctx.t_s - t_stop);
                }
                if t_left.is_some() && s.session == SessionState::MonitoringReady && !overlay_asked
                {
                    // The robot application starts a new overlay motion (as on the real
                    // robot, commanding never resumes by itself).
                    ctx.robot.start_overlay();
                    overlay_asked = true;
                    say(ctx, "overlay restarted");
                }
                if s.session == SessionState::CommandingActive
                    && s.counters.commanding_entries > entries
                {
                    t_back = ctx.t_s;
                    record_reentry(b, s, t_left, t_back - t_cont);
                    phase = 3;
                } else if ctx.t_s > t_cont + 15.0 {
                    if t_left.is_none() {
                        b.problem("the robot never ended commanding during the silence");
                    }
                    b.problem("no COMMANDING_ACTIVE within 15 s after SIGCONT");
                    return Some("no re-entry".into());
                }
            }
            3 => return end_after_reentry(b, ctx, t_back),
            _ => {}
        }
        None
    })
    .with_setup(|s| s.tolerate_session_loss = true);
    run_hooked(
        o,
        "controller-stall",
        150.0,
        Expect {
            session_loss: true,
            ..Expect::default()
        },
        &mut hook,
        p,
    )
}

/// The figures of the re-entry into COMMANDING_ACTIVE, `back_s` after SIGCONT.
fn record_reentry(b: &mut Base, s: &RobotState, t_left: Option<f64>, back_s: f64) {
    b.fig("silence_to_commanding_end_s", t_left.map(|v| round(v, 3)));
    b.fig("cont_to_commanding_active_s", round(back_s, 3));
    b.fig("abort_reason", format!("{:?}", s.last_abort));
    b.notes.push(format!(
        "robot ended commanding {:.3} s into the 0.1 s silence ({:?}); COMMANDING_ACTIVE again \
         {:.2} s after SIGCONT",
        t_left.unwrap_or(f64::NAN),
        s.last_abort,
        back_s
    ));
}

/// After the re-entry at `t_back`: the trial ends once the arm is at rest 3 s later, or fails
/// after 30 s without rest.
fn end_after_reentry(b: &mut Base, ctx: &HookCtx<'_>, t_back: f64) -> Option<String> {
    if ctx.t_s > t_back + 3.0 && b.rested(0.5) {
        b.fig(
            "planner_state_after_reentry",
            format!("{:?}", b.task_state()),
        );
        b.concluded = true;
        return Some(format!(
            "resynchronised; ended at rest {:.1} s after re-entry in {:?}",
            ctx.t_s - t_back,
            b.task_state()
        ));
    }
    if ctx.t_s > t_back + 30.0 {
        b.problem("arm not at rest 30 s after re-entry");
        return Some("no rest after re-entry".into());
    }
    None
}
