//! FRI link loss and jitter, and the sweeps that find the bound where the mock robot ends commanding.

use lbrgrasp_shared::fri::SessionState;
use serde_json::json;

use crate::robot::link_faults::FaultConfig;
use crate::robot::AbortReason;
use crate::runs::fault_campaign::harness::{
    round, run_hooked, say, Base, Expect, FaultOptions, Hook, ScenarioResult,
};

pub(super) fn fri_link(
    o: &FaultOptions,
    p: &mut dyn FnMut(&str),
    name: &str,
    loss_pct: f64,
    jitter_ms: f64,
) -> ScenarioResult {
    let seed = o.seed;
    let mut hook = Hook::new(120.0, move |b: &mut Base, ctx| {
        if !b.injected {
            b.injected = true;
            b.concluded = true;
            b.notes.push(format!(
                "link faults from the start: loss {loss_pct} % robot→controller, jitter \
                 0..{jitter_ms} ms"
            ));
        }
        let f = ctx.robot.fault_counters();
        b.fig("datagrams_dropped", f.dropped);
        b.fig("monitoring_sent", ctx.robot_state.counters.sent);
        b.fig(
            "quality_timely_fraction_last",
            round(ctx.robot_state.quality.timely_fraction, 4),
        );
        None
    })
    .with_setup(move |s| {
        s.robot.faults = FaultConfig {
            seed,
            loss_pct,
            jitter_ms,
            ..FaultConfig::default()
        };
        if jitter_ms > 0.0 {
            // A delay of up to one period plus the reply makes the round trip longer than
            // the shipped 1-period timely bound for ~10 % of the messages, right at the GOOD
            // threshold (fri-jitter-bound measures it); KUKA's own bound is not public, its
            // torque mode needs a command at least every 5 ms (fri-protocol.md §5).
            s.robot.quality.timely_periods = s.robot.quality.timely_periods.max(2.0);
        }
    });
    let mut r = run_hooked(o, name, 150.0, Expect::default(), &mut hook, p);
    if let (Some(d), Some(s)) = (
        r.figures.get("datagrams_dropped").and_then(|v| v.as_f64()),
        r.figures.get("monitoring_sent").and_then(|v| v.as_f64()),
    ) {
        if s > 0.0 {
            r.figures
                .insert("measured_loss_pct".into(), json!(round(100.0 * d / s, 2)));
        }
    }
    r
}

/// What [`link_bound`] raises.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Sweep {
    /// Loss in both directions, +2 % per step.
    Loss,
    /// One-way delay jitter 0..x ms robot→controller, +0.2 ms per step.
    Jitter,
}

pub(super) fn link_bound(
    o: &FaultOptions,
    p: &mut dyn FnMut(&str),
    name: &str,
    sweep: Sweep,
) -> ScenarioResult {
    let seed = o.seed;
    let window = o.quality_window_ms;
    let mut level: f64 = 0.0;
    let mut next = 0.0;
    let mut t_lost: Option<f64> = None;
    let (unit, step, key) = match sweep {
        Sweep::Loss => ("% loss each way", 2.0, "commanding_ended_at_loss_pct"),
        Sweep::Jitter => ("ms jitter", 0.2, "commanding_ended_at_jitter_ms"),
    };
    let mut hook = Hook::new(120.0, move |b: &mut Base, ctx| {
        let commanding = ctx.robot_state.session == SessionState::CommandingActive;
        if t_lost.is_none() && !commanding && b.injected {
            t_lost = Some(ctx.t_s);
            let why = ctx.robot_state.last_abort;
            b.fig(key, round(level, 2));
            b.fig("abort_reason", format!("{why:?}"));
            b.fig("quality_window_ms", window);
            b.fig(
                "timely_fraction_at_end",
                round(ctx.robot_state.quality.timely_fraction, 4),
            );
            if why != Some(AbortReason::Quality) {
                b.problem(format!("commanding ended for {why:?}, not quality"));
            }
            b.notes.push(format!(
                "commanding ended at {level:.1} {unit} on {why:?} (quality window {} ms)",
                window.map_or("config".into(), |w| w.to_string())
            ));
            say(ctx, &format!("commanding ended at {level:.1} {unit}"));
        }
        if let Some(t) = t_lost {
            if b.rested(0.5) {
                b.fig("time_to_rest_after_loss_s", round(b.t_s - t, 3));
                b.concluded = true;
                return Some(format!("commanding ended at {level:.1} {unit} (expected)"));
            }
            if ctx.t_s > t + 10.0 {
                b.problem("arm not at rest 10 s after commanding ended");
                return Some("no rest".into());
            }
        } else if b.moving_since.is_some() && ctx.t_s >= next {
            b.injected = true;
            level += step;
            next = ctx.t_s + 1.5;
            ctx.robot.set_faults(match sweep {
                Sweep::Loss => FaultConfig {
                    seed,
                    loss_pct: level,
                    incoming_loss_pct: level,
                    ..FaultConfig::default()
                },
                Sweep::Jitter => FaultConfig {
                    seed,
                    jitter_ms: level,
                    ..FaultConfig::default()
                },
            });
            say(ctx, &format!("link now {level:.1} {unit}"));
        }
        None
    })
    .with_setup(|s| s.tolerate_session_loss = true);
    run_hooked(
        o,
        name,
        150.0,
        Expect {
            session_loss: true,
            ..Expect::default()
        },
        &mut hook,
        p,
    )
}
