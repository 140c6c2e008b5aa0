//! The controller sent SIGTERM or SIGKILL mid-motion. After SIGTERM the controller brings the
//! arm to rest and keeps answering until the robot leaves COMMANDING_ACTIVE; the scenario then
//! does what the robot application does on a cell: once the arm is at rest it ends the overlay,
//! and the controller must exit 0. After SIGKILL the robot ends commanding on quality.

use lbrgrasp_shared::fri::SessionState;
use serde_json::json;

use crate::robot::AbortReason;
use crate::runs::fault_campaign::harness::{
    round, run_hooked, say, Base, Expect, FaultOptions, Hook, ScenarioResult, MOVING_QD, REST_QD,
};

pub(super) fn controller_signal(
    o: &FaultOptions,
    p: &mut dyn FnMut(&str),
    name: &str,
    sig: i32,
) -> ScenarioResult {
    let mut phase = 0;
    let mut t_sig = 0.0;
    let mut rest_at: Option<f64> = None;
    let mut left_at: Option<f64> = None;
    let mut exit: Option<Option<i32>> = None;
    let mut overlay_ended = false;
    let term = sig == libc::SIGTERM;
    let mut hook = Hook::new(120.0, move |b: &mut Base, ctx| {
        let s = ctx.robot_state;
        match phase {
            0 if b.mid_approach(0.3) && b.qd_max > MOVING_QD && ctx.controller.signal(sig) => {
                b.injected = true;
                t_sig = ctx.t_s;
                b.fig("qd_max_at_signal_rad_s", round(b.qd_max, 4));
                say(
                    ctx,
                    if term {
                        "controller SIGTERM"
                    } else {
                        "controller SIGKILL"
                    },
                );
                phase = 1;
            }
            1 => {
                if b.qd_max < REST_QD && rest_at.is_none() {
                    rest_at = Some(ctx.t_s - t_sig);
                }
                if term && rest_at.is_some() && !overlay_ended {
                    // The robot application ends the motion once the arm is at rest.
                    ctx.robot.stop_overlay();
                    overlay_ended = true;
                }
                if s.session != SessionState::CommandingActive && left_at.is_none() {
                    left_at = Some(ctx.t_s - t_sig);
                }
                if exit.is_none() {
                    exit = ctx.controller.exited();
                }
                let done = exit.is_some() && left_at.is_some() && b.rested(0.5);
                if done || ctx.t_s > t_sig + 15.0 {
                    let end = SignalEnd {
                        term,
                        t_sig,
                        rest_at,
                        left_at,
                        exit,
                    };
                    phase = 2;
                    return Some(end.conclude(b, s.last_abort));
                }
            }
            _ => {}
        }
        None
    })
    .with_setup(|s| {
        s.tolerate_session_loss = true;
        s.tolerate_child_exit = true;
    });
    run_hooked(
        o,
        name,
        150.0,
        Expect {
            session_loss: true,
            controller_gone: true,
        },
        &mut hook,
        p,
    )
}

/// What followed the signal, measured.
struct SignalEnd {
    term: bool,
    t_sig: f64,
    rest_at: Option<f64>,
    left_at: Option<f64>,
    exit: Option<Option<i32>>,
}

impl SignalEnd {
    /// The figures and checks; returns why the trial ends.
    fn conclude(&self, b: &mut Base, last_abort: Option<AbortReason>) -> String {
        let SignalEnd {
            term,
            t_sig,
            rest_at,
            left_at,
            exit,
        } = *self;
        b.fig("time_to_rest_s", rest_at.map(|v| round(v, 3)));
        b.fig("time_to_commanding_end_s", left_at.map(|v| round(v, 3)));
        b.fig("controller_exit_code", exit.map(|c| json!(c)));
        b.fig("abort_reason", format!("{last_abort:?}"));
        if term {
            if exit != Some(Some(0)) {
                b.problem(format!("controller exit {exit:?}, expected 0 (at rest)"));
            }
            // The damped stop must bring the arm to rest before the replies stop.
            match (rest_at, left_at) {
                (Some(r), Some(l)) if r <= l + 0.05 => {}
                _ => b.problem(format!(
                    "arm not at rest before commanding ended (rest {rest_at:?}, end {left_at:?})"
                )),
            }
        } else if left_at.is_none() {
            b.problem("the robot never ended commanding after the kill");
        }
        let expected = if term {
            AbortReason::Requested
        } else {
            AbortReason::Quality
        };
        if last_abort != Some(expected) {
            b.problem(format!("commanding ended on {last_abort:?}"));
        }
        let secs = |v: Option<f64>| v.map_or("-".into(), |v| format!("{v:.3} s"));
        b.notes.push(format!(
            "{} at {t_sig:.2} s: arm at rest after {}, robot ended commanding after {} ({:?}), \
             controller exit {}",
            if term { "SIGTERM" } else { "SIGKILL" },
            secs(rest_at),
            secs(left_at),
            last_abort,
            match exit {
                Some(Some(c)) => format!("code {c}"),
                Some(None) => "by signal".into(),
                None => "none yet".into(),
            }
        ));
        b.concluded = true;
        format!(
            "controller {} mid-motion; arm held",
            if term { "stopped by SIGTERM" } else { "killed" }
        )
    }
}
