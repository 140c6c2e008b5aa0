//! Bad planner commands during a running task.

use lbrgrasp_shared::msg::{FailureCode, PlannerCommand, TaskStateCode};
use serde_json::json;

use crate::runs::fault_campaign::harness::{
    round, run_hooked, say, Base, Expect, FaultOptions, Hook, ScenarioResult,
};

pub(super) fn bad_commands(o: &FaultOptions, p: &mut dyn FnMut(&str)) -> ScenarioResult {
    const CMDS: [(u64, &str); 3] = [
        (11, ""),
        (12, "dance the tango with the robot"),
        (13, "Please grasp the orange drill"),
    ];
    let mut i = 0;
    let mut next = 0.0;
    // (id, text, sent at s, task state before)
    let mut waiting: Option<(u64, &str, f64, Option<TaskStateCode>)> = None;
    let mut answers = serde_json::Map::new();
    let mut hook = Hook::new(120.0, move |b: &mut Base, ctx| {
        if let Some((id, text, t_sent, before)) = waiting {
            if let Some(st) = ctx.statuses.iter().find(|s| s.in_reply_to == id) {
                let failure = FailureCode::try_from(st.failure)
                    .map_or(format!("code {}", st.failure), |f| format!("{f:?}"));
                let state = TaskStateCode::try_from(st.state).ok();
                let msg = st.message.as_str().unwrap_or("").to_string();
                say(
                    ctx,
                    &format!("answer to {text:?}: {failure}, {state:?}, \"{msg}\""),
                );
                answers.insert(
                    format!("{id}:{text}"),
                    json!({
                        "failure": failure,
                        "state_before": format!("{before:?}"),
                        "state_after": format!("{state:?}"),
                        "message": msg,
                        "answer_s": round(ctx.t_s - t_sent, 3),
                    }),
                );
                // The empty and the unknown command must not change the running task.
                if id != 13 && state != before {
                    b.problem(format!(
                        "{text:?} changed the task state {before:?} -> {state:?}"
                    ));
                }
                if id != 13 && st.failure == FailureCode::None as u32 {
                    b.problem(format!("{text:?} answered without a failure code"));
                }
                b.fig("answers", json!(answers));
                waiting = None;
                next = ctx.t_s + 0.5;
                b.concluded = i == CMDS.len();
            } else if ctx.t_s > t_sent + 2.0 {
                b.problem(format!("no answer to {text:?} within 2 s"));
                answers.insert(format!("{id}:{text}"), json!("no answer"));
                b.fig("answers", json!(answers));
                waiting = None;
                next = ctx.t_s + 0.5;
                b.concluded = i == CMDS.len();
            }
            return None;
        }
        if i < CMDS.len() && b.mid_approach(0.2) && ctx.t_s >= next {
            let (id, text) = CMDS[i];
            let cmd = match PlannerCommand::new(id, text) {
                Ok(c) => c,
                Err(e) => return Some(format!("command {text:?} cannot be built: {e:?}")),
            };
            if ctx.bus.send_command(cmd) > 0 {
                b.injected = true;
                waiting = Some((id, text, ctx.t_s, b.task_state()));
                i += 1;
                say(ctx, &format!("command {id}: {text:?}"));
            }
        }
        None
    });
    run_hooked(o, "bad-commands", 150.0, Expect::default(), &mut hook, p)
}
