//! The planner killed and the planner stalled mid-approach.

use std::collections::BTreeMap;

use lbrgrasp_shared::msg::PlannerCommand;
use serde_json::json;

use lbrgrasp_shared::msg::supervisor_flags;

use crate::runs::fault_campaign::harness::{
    cleanup_dead_nodes, counts, freeze, round, run_hooked, say, thaw, Base, Expect, FaultOptions,
    Hook, RigChild, ScenarioResult, REST_QD,
};

pub(super) fn planner_kill(o: &FaultOptions, p: &mut dyn FnMut(&str)) -> ScenarioResult {
    let mut phase = 0;
    let (mut t_kill, mut t_restart) = (0.0, 0.0);
    let mut seen_new_status = false;
    let mut active_at_kill = 0;
    let mut hook = Hook::new(120.0, move |b: &mut Base, ctx| {
        match phase {
            0 if b.mid_approach(0.3) => {
                active_at_kill = b.state.map_or(0, |(_, s)| s.active_segment_id);
                if ctx.planner.signal(libc::SIGKILL) {
                    b.injected = true;
                    t_kill = ctx.t_s;
                    say(ctx, "planner SIGKILL");
                    phase = 1;
                }
            }
            1 if b.rested(0.3) => {
                let rest = b.rest_since.unwrap_or(ctx.t_s) - t_kill;
                b.fig("time_to_rest_s", round(rest, 3));
                let flags = b.state.map_or(0, |(_, s)| s.supervisor_flags);
                b.fig("controller_flags_at_rest", flags);
                b.fig("active_segment_at_kill", active_at_kill);
                if supervisor_flags::is_faulted(flags) {
                    b.problem(format!("controller faulted after the kill ({flags:#x})"));
                }
                b.notes.push(format!(
                    "planner killed at {t_kill:.2} s, arm at rest {rest:.2} s later (active segment \
                     {active_at_kill} run to its end)"
                ));
                let cleaned = cleanup_dead_nodes();
                match ctx.planner.restart() {
                    Ok(_) => {
                        say(ctx, &format!("planner restarted ({cleaned} dead node(s) cleaned)"));
                        t_restart = ctx.t_s;
                        phase = 2;
                    }
                    Err(e) => return Some(format!("planner restart failed: {e}")),
                }
            }
            1 if ctx.t_s > t_kill + 15.0 => {
                b.problem("arm not at rest 15 s after the planner was killed");
                return Some("no rest after the kill".into());
            }
            2 => {
                seen_new_status |= !ctx.statuses.is_empty();
                if seen_new_status {
                    if let Ok(c) = PlannerCommand::new(2, "Please grasp the orange drill") {
                        if ctx.bus.send_command(c) > 0 {
                            b.fig("restart_to_status_s", round(ctx.t_s - t_restart, 3));
                            say(ctx, "command re-sent to the restarted planner");
                            b.concluded = true;
                            phase = 3;
                        }
                    }
                } else if ctx.t_s > t_restart + 20.0 {
                    b.problem("restarted planner never published a status");
                    return Some("restarted planner silent".into());
                }
            }
            3 if ctx.t_s > t_restart + 60.0 => {
                b.problem("no outcome 60 s after the planner restart");
                return Some("no outcome after the restart".into());
            }
            _ => {}
        }
        None
    })
    .with_setup(|s| s.tolerate_child_exit = true);
    let mut r = run_hooked(o, "planner-kill", 150.0, Expect::default(), &mut hook, p);
    r.figures.insert("planner_restarts".into(), json!(1));
    r
}

// ---------------------------------------------------------------------------------------------
// 2. planner stalled

pub(super) fn planner_stall(o: &FaultOptions, p: &mut dyn FnMut(&str)) -> ScenarioResult {
    let mut phase = 0;
    let (mut t_stop, mut t_cont) = (0.0, 0.0);
    let mut rej_before = 0;
    let mut codes: BTreeMap<u32, u64> = BTreeMap::new();
    let mut last_rej = 0;
    let mut resumed = false;
    let mut rest_during_stall: Option<f64> = None;
    let mut hook = Hook::new(120.0, move |b: &mut Base, ctx| {
        for s in ctx.states {
            if phase >= 1 && s.rejections != last_rej {
                *codes.entry(s.last_rejection).or_default() += s.rejections - last_rej;
            }
            last_rej = s.rejections;
        }
        match phase {
            0 if b.mid_approach(0.3) => {
                rej_before = last_rej;
                if let Some(t) = freeze(b, ctx, RigChild::Planner) {
                    t_stop = t;
                    phase = 1;
                }
            }
            1 => {
                if b.qd_max < REST_QD {
                    rest_during_stall.get_or_insert(ctx.t_s - t_stop);
                }
                if ctx.t_s >= t_stop + 1.0 {
                    t_cont = thaw(ctx, RigChild::Planner);
                    phase = 2;
                }
            }
            2 => {
                if !ctx.statuses.is_empty() && !resumed {
                    resumed = true;
                    b.fig("status_after_cont_s", round(ctx.t_s - t_cont, 3));
                }
                if ctx.t_s > t_cont + 3.0 {
                    let rej = last_rej - rej_before;
                    b.fig("rejections_after_stall", rej);
                    b.fig("rejection_codes", counts(&codes));
                    b.fig(
                        "rest_during_stall_after_s",
                        rest_during_stall.map(|v| round(v, 3)),
                    );
                    if !resumed {
                        b.problem("planner silent after SIGCONT");
                    }
                    b.notes.push(format!(
                        "planner stopped {t_stop:.2}–{t_cont:.2} s; {rej} segment(s) rejected \
                         after it (codes {codes:?}); arm {}",
                        rest_during_stall.map_or("kept the active segment".into(), |v| format!(
                            "at rest {v:.2} s into the stall"
                        ))
                    ));
                    b.concluded = true;
                    phase = 3;
                }
            }
            _ => {}
        }
        None
    });
    run_hooked(o, "planner-stall", 150.0, Expect::default(), &mut hook, p)
}
