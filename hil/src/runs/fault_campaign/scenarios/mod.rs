//! The scenarios of issue 8, one function each; see [`super`] for the generic criteria and each
//! `expected` text for the scenario's own.

use std::collections::BTreeMap;
use std::net::UdpSocket;

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use lbrgrasp_shared::fri::SessionState;
use lbrgrasp_shared::msg::{
    FailureCode, ObjectPose, Phrase, PlannerCommand, SegmentMsg, ServiceSpec, TaskStateCode,
    VisionQuery, SERVICE_OBJECT_POSE, SERVICE_SEGMENT, SERVICE_VISION_QUERY,
};
use lbrgrasp_shared::traj::Segment;
use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use rand::SeedableRng;
use serde_json::json;

use super::datagrams::{self, Garbage};
use super::{
    config_errors, counts, run_hooked, Base, Expect, FaultOptions, Hook, Scenario, ScenarioResult,
    MOVING_QD, REST_QD,
};
use crate::fault::FaultConfig;
use crate::rig::HookCtx;
use crate::robot::AbortReason;
use crate::scene::ObjectState;
use crate::vision::ipc::{monotonic_ns, open_service, Factory, Svc};

pub(super) fn all() -> Vec<Scenario> {
    vec![
        Scenario {
            name: "planner-kill",
            item: 1,
            expected: "planner SIGKILL mid-approach: the controller runs the active segment to \
                       its end and holds (time to rest measured); the planner is restarted, the \
                       command re-sent; the task resumes or reports Failed(reason)",
            run: planner_kill,
        },
        Scenario {
            name: "planner-stall",
            item: 2,
            expected: "planner SIGSTOP 1 s mid-approach, then SIGCONT: late segments rejected \
                       (counted, reason code), no torque jump, planner resumes",
            run: planner_stall,
        },
        Scenario {
            name: "fri-loss-1",
            item: 3,
            expected: "1 % of monitoring datagrams lost: tracking continues, no session loss",
            run: |o, p| fri_link(o, p, "fri-loss-1", 1.0, 0.0),
        },
        Scenario {
            name: "fri-loss-5",
            item: 3,
            expected: "5 % of monitoring datagrams lost: tracking continues, no session loss",
            run: |o, p| fri_link(o, p, "fri-loss-5", 5.0, 0.0),
        },
        Scenario {
            name: "fri-jitter",
            item: 3,
            expected: "every monitoring datagram delayed uniformly 0..1 ms (0.5 ± 0.5 ms), \
                       replies judged timely up to 2 send periods (the real robot wants a torque \
                       command at least every 5 ms): tracking continues, no session loss",
            run: |o, p| fri_link(o, p, "fri-jitter", 0.0, 1.0),
        },
        Scenario {
            name: "fri-jitter-bound",
            item: 3,
            expected: "one-way delay jitter raised 0.2 ms per 1.5 s with the shipped quality \
                       settings until the mock robot ends commanding (the bound); arm held, no \
                       safety stop",
            run: |o, p| link_bound(o, p, "fri-jitter-bound", Sweep::Jitter),
        },
        Scenario {
            name: "fri-loss-bound",
            item: 3,
            expected: "loss raised 2 % per 1.5 s until the mock robot ends commanding on \
                       quality (the bound, as the real robot does); the arm is held, no safety \
                       stop",
            run: |o, p| link_bound(o, p, "fri-loss-bound", Sweep::Loss),
        },
        Scenario {
            name: "controller-stall",
            item: 4,
            expected: "controller SIGSTOP 100 ms mid-approach: the mock robot ends commanding \
                       (quality); after SIGCONT the overlay is restarted and the controller \
                       re-enters COMMANDING_ACTIVE through COMMANDING_WAIT without a torque jump",
            run: controller_stall,
        },
        Scenario {
            name: "garbage-datagrams",
            item: 5,
            expected: "random, truncated, wrong-id, 6-joint, NaN and oversize datagrams at 100 Hz \
                       (10 % of the 1 kHz stream) from the robot's IP: every one dropped and \
                       counted by the controller (decode errors + non-finite = sent), control \
                       continues",
            run: garbage,
        },
        Scenario {
            name: "vision-faults",
            item: 6,
            expected: "NaN poses, 0.5 m outliers, 2 s dropout, wrong label: the planner target \
                       does not jump; object teleported out of reach: Failed(reason) or hold — \
                       never a motion toward a bad pose",
            run: vision,
        },
        Scenario {
            name: "bad-segments",
            item: 7,
            expected: "NaN, outside-limits, discontinuous, past and out-of-order segments on \
                       controller/segment: each rejected with its reason code (4, 5, 12, 11, 10), \
                       the motion unaffected",
            run: bad_segments,
        },
        Scenario {
            name: "bad-commands",
            item: 8,
            expected: "empty, unknown, and a repeated command during the running task: each \
                       answered (in_reply_to, failure code, message), the task goes on",
            run: bad_commands,
        },
        Scenario {
            name: "controller-sigterm",
            item: 9,
            expected: "controller SIGTERM mid-motion: damped stop to rest, exit 0; the robot then \
                       ends commanding on the missing replies",
            run: |o, p| controller_signal(o, p, "controller-sigterm", libc::SIGTERM),
        },
        Scenario {
            name: "controller-sigkill",
            item: 9,
            expected: "controller SIGKILL mid-motion: the mock robot's quality watchdog ends \
                       commanding and holds the arm (time measured), no safety stop",
            run: |o, p| controller_signal(o, p, "controller-sigkill", libc::SIGKILL),
        },
        Scenario {
            name: "contact",
            item: 11,
            expected: "an upward push on the flange mid-approach, rising to 60 N in 0.3 s and \
                       back within 1 s (the arm coming down on a hand): the controller's contact \
                       check latches fault 108 before the push reaches 55 N; the arm holds, \
                       damped, moves on into the push by less than 1 cm after the fault and \
                       yields less than 5 cm to it; no safety stop, no session loss; the task \
                       ends with the fault",
            run: contact,
        },
        Scenario {
            name: "config-errors",
            item: 10,
            expected: "missing file, wrong-unit key, unit string for a number, negative gain, \
                       unknown key (controller, planner, mock robot): exit ≠ 0 naming the key",
            run: config_errors::run,
        },
    ]
}

fn round(v: f64, digits: i32) -> f64 {
    let f = 10f64.powi(digits);
    (v * f).round() / f
}

/// Removes the iceoryx2 resources of dead processes (a SIGKILLed planner leaves its ports
/// behind; a supervisor restarting it does the same clean-up first).
fn cleanup_dead_nodes() -> usize {
    let mut n = 0;
    let _ = Node::<Svc>::list(Config::global_config(), |state| {
        if let NodeState::<Svc>::Dead(view) = state {
            if view.try_remove_stale_resources().is_ok() {
                n += 1;
            }
        }
        CallbackProgression::Continue
    });
    n
}

fn say(ctx: &mut HookCtx<'_>, line: &str) {
    (ctx.progress)(&format!("[{:7.2} s] faults: {line}", ctx.t_s));
}

// ---------------------------------------------------------------------------------------------
// 1. planner killed

fn planner_kill(o: &FaultOptions, p: &mut dyn FnMut(&str)) -> ScenarioResult {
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
                if flags & (1 << 31) != 0 {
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

fn planner_stall(o: &FaultOptions, p: &mut dyn FnMut(&str)) -> ScenarioResult {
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
                if ctx.planner.signal(libc::SIGSTOP) {
                    b.injected = true;
                    t_stop = ctx.t_s;
                    say(ctx, "planner SIGSTOP");
                    phase = 1;
                }
            }
            1 => {
                if b.qd_max < REST_QD {
                    rest_during_stall.get_or_insert(ctx.t_s - t_stop);
                }
                if ctx.t_s >= t_stop + 1.0 {
                    ctx.planner.signal(libc::SIGCONT);
                    t_cont = ctx.t_s;
                    say(ctx, "planner SIGCONT");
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

// ---------------------------------------------------------------------------------------------
// 3. FRI link loss and jitter

fn fri_link(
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
enum Sweep {
    /// Loss in both directions, +2 % per step.
    Loss,
    /// One-way delay jitter 0..x ms robot→controller, +0.2 ms per step.
    Jitter,
}

fn link_bound(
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

// ---------------------------------------------------------------------------------------------
// 4. controller silent for 100 ms

fn controller_stall(o: &FaultOptions, p: &mut dyn FnMut(&str)) -> ScenarioResult {
    let mut phase = 0;
    let (mut t_stop, mut t_cont, mut t_left, mut t_back) = (0.0, 0.0, None, 0.0);
    let mut entries = 0;
    let mut overlay_asked = false;
    let mut hook = Hook::new(120.0, move |b: &mut Base, ctx| {
        let s = ctx.robot_state;
        match phase {
            0 if b.mid_approach(0.3) => {
                entries = s.counters.commanding_entries;
                if ctx.controller.signal(libc::SIGSTOP) {
                    b.injected = true;
                    t_stop = ctx.t_s;
                    say(ctx, "controller SIGSTOP");
                    phase = 1;
                }
            }
            1 => {
                if s.session != SessionState::CommandingActive && t_left.is_none() {
                    t_left = Some(ctx.t_s - t_stop);
                }
                if ctx.t_s >= t_stop + 0.1 {
                    ctx.controller.signal(libc::SIGCONT);
                    t_cont = ctx.t_s;
                    say(ctx, "controller SIGCONT");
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
                    b.fig("silence_to_commanding_end_s", t_left.map(|v| round(v, 3)));
                    b.fig("cont_to_commanding_active_s", round(t_back - t_cont, 3));
                    b.fig("abort_reason", format!("{:?}", s.last_abort));
                    b.notes.push(format!(
                        "robot ended commanding {:.3} s into the 0.1 s silence ({:?}); \
                         COMMANDING_ACTIVE again {:.2} s after SIGCONT",
                        t_left.unwrap_or(f64::NAN),
                        s.last_abort,
                        t_back - t_cont
                    ));
                    phase = 3;
                } else if ctx.t_s > t_cont + 15.0 {
                    if t_left.is_none() {
                        b.problem("the robot never ended commanding during the silence");
                    }
                    b.problem("no COMMANDING_ACTIVE within 15 s after SIGCONT");
                    return Some("no re-entry".into());
                }
            }
            3 if ctx.t_s > t_back + 3.0 && b.rested(0.5) => {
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
            3 if ctx.t_s > t_back + 30.0 => {
                b.problem("arm not at rest 30 s after re-entry");
                return Some("no rest after re-entry".into());
            }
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

// ---------------------------------------------------------------------------------------------
// 5. garbage datagrams

/// Reads `key=<u64>` from the controller's exit summary.
fn summary_field(stderr: &str, key: &str) -> Option<u64> {
    let pat = format!("{key}=");
    stderr
        .split_whitespace()
        .rev()
        .find_map(|w| w.strip_prefix(&pat)?.parse().ok())
}

fn garbage(o: &FaultOptions, p: &mut dyn FnMut(&str)) -> ScenarioResult {
    let mut sock: Option<UdpSocket> = None;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(o.seed);
    let mut next = 0.0;
    let mut t_start = None;
    let mut sent: BTreeMap<&'static str, u64> = BTreeMap::new();
    let mut k = 0usize;
    let total = std::rc::Rc::new(std::cell::Cell::new(0u64));
    let total_tick = std::rc::Rc::clone(&total);
    let mut hook = Hook::new(120.0, move |b: &mut Base, ctx| {
        b.moving_since?;
        let t0 = *t_start.get_or_insert(ctx.t_s);
        // 6 s of garbage during the approach (or until the task ends).
        if ctx.t_s > t0 + 6.0 {
            b.concluded = true;
            return None;
        }
        if ctx.t_s < next {
            return None;
        }
        next = ctx.t_s + 0.01;
        let s = match &sock {
            Some(s) => s,
            None => match UdpSocket::bind("127.0.0.1:0") {
                Ok(s) => sock.insert(s),
                Err(e) => return Some(format!("garbage socket: {e}")),
            },
        };
        let g = Garbage::ALL[k % Garbage::ALL.len()];
        k += 1;
        let bytes = datagrams::make(g, ctx.robot_state.q, k as u32, &mut rng);
        if s.send_to(&bytes, ctx.controller_addr).is_ok() {
            b.injected = true;
            *sent.entry(g.name()).or_default() += 1;
            total_tick.set(total_tick.get() + 1);
            b.fig("garbage_sent", counts(&sent));
        }
        None
    })
    .with_setup(|s| {
        // Accept datagrams from any port of the robot's IP, so every bad datagram reaches the
        // decoder (with the exact address they would all be dropped as foreign before it).
        s.controller_robot = Some("127.0.0.1:0".into());
    })
    .with_after(move |b, controller, _| {
        let text = std::fs::read_to_string(controller.stderr_path()).unwrap_or_default();
        let dec = summary_field(&text, "decode_errors");
        let nan = summary_field(&text, "non_finite_dropped");
        let foreign = summary_field(&text, "foreign_dropped");
        let n = total.get();
        b.fig("garbage_total", n);
        b.fig("controller_decode_errors", dec);
        b.fig("controller_non_finite_dropped", nan);
        b.fig("controller_foreign_dropped", foreign);
        match (dec, nan) {
            (Some(d), Some(f)) if d + f == n => b.notes.push(format!(
                "{n} bad datagrams sent, all dropped and counted ({d} decode errors, {f} \
                 non-finite)"
            )),
            _ => b.problem(format!(
                "controller counted decode_errors={dec:?} non_finite={nan:?} for {n} bad datagrams"
            )),
        }
    });
    run_hooked(
        o,
        "garbage-datagrams",
        150.0,
        Expect::default(),
        &mut hook,
        p,
    )
}

// ---------------------------------------------------------------------------------------------
// 6. vision faults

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

fn vision(o: &FaultOptions, p: &mut dyn FnMut(&str)) -> ScenarioResult {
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
        *port_b.borrow_mut() = Some(pose_port(prefix)?);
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

// ---------------------------------------------------------------------------------------------
// 7. bad segments

struct SegmentPort {
    _node: Node<Svc>,
    _svc: Factory<SegmentMsg>,
    publisher: Publisher<Svc, SegmentMsg, ()>,
}

fn segment_port(prefix: &str) -> Result<SegmentPort, String> {
    let node = NodeBuilder::new()
        .create::<Svc>()
        .map_err(|e| format!("node: {e:?}"))?;
    // Created here, before the controller and planner open it, with room for one more
    // publisher (the planner's stays the first; the injector is the second).
    let spec = ServiceSpec {
        max_publishers: SERVICE_SEGMENT.max_publishers + 1,
        ..SERVICE_SEGMENT
    };
    let (_, svc) = open_service::<SegmentMsg>(&node, prefix, &spec).map_err(|e| e.to_string())?;
    let publisher = svc
        .publisher_builder()
        .create()
        .map_err(|e| format!("segment publisher: {e:?}"))?;
    Ok(SegmentPort {
        _node: node,
        _svc: svc,
        publisher,
    })
}

/// The bad segments: (name, expected reason code).
const BAD_SEGMENTS: [(&str, u32); 5] = [
    ("nan", 4),
    ("outside_limits", 5),
    ("discontinuous", 12),
    ("past", 11),
    ("out_of_order", 10),
];

fn bad_segment(kind: &str, t_ns: u64, q_d: [f64; 7], k: u64) -> Segment {
    let future = t_ns + 50_000_000;
    let fresh = u64::MAX / 2 + k;
    match kind {
        "nan" => {
            let mut s = Segment::hold(fresh, future, q_d);
            s.samples[0].q[0] = f64::NAN;
            s
        }
        "outside_limits" => {
            let mut q = q_d;
            q[0] = 3.5;
            Segment::hold(fresh, future, q)
        }
        "discontinuous" => {
            let mut q = q_d;
            q[0] += 0.2;
            Segment::hold(fresh, future, q)
        }
        "past" => Segment::hold(fresh, t_ns.saturating_sub(500_000_000), q_d),
        _ => Segment::hold(1, future, q_d),
    }
}

/// A bad segment waiting for its rejection.
#[derive(Clone, Copy)]
struct Injected {
    /// Index into [`BAD_SEGMENTS`].
    kind: usize,
    /// The controller's rejection count when it was sent.
    rejections_before: u64,
    /// Scene time in s when it was sent.
    t_s: f64,
    /// Its segment id.
    id: u64,
    /// Sent a second time (the first was never seen).
    resent: bool,
    /// The controller showed it as pending or active.
    accepted: bool,
}

fn bad_segments(o: &FaultOptions, p: &mut dyn FnMut(&str)) -> ScenarioResult {
    let port: std::rc::Rc<std::cell::RefCell<Option<SegmentPort>>> = Default::default();
    let port_b = std::rc::Rc::clone(&port);
    let mut k = 0u64;
    let mut next = 0.0;
    let mut pending: Option<Injected> = None;
    let mut resent = 0u32;
    let mut results: BTreeMap<String, String> = BTreeMap::new();
    let mut ok = 0;
    let mut last_rej = (0u64, 0u32);
    let mut flags_seen = 0u32;
    let mut rej_start = None;
    let mut hook = Hook::new(120.0, move |b: &mut Base, ctx| {
        for s in ctx.states {
            last_rej = (s.rejections, s.last_rejection);
            if b.injected {
                flags_seen |= s.supervisor_flags;
            }
            if let Some(inj) = pending.as_mut() {
                inj.accepted |= s.pending_segment_id == inj.id || s.active_segment_id == inj.id;
            }
        }
        if let Some(inj) = pending {
            let (name, code) = BAD_SEGMENTS[inj.kind];
            if last_rej.0 > inj.rejections_before {
                let got = last_rej.1;
                results.insert(format!("{name}#{k}"), format!("rejected code {got}"));
                if got == code {
                    ok += 1;
                } else {
                    b.problem(format!("{name}: reason code {got}, expected {code}"));
                }
                pending = None;
            } else if ctx.t_s > inj.t_s + 0.2 {
                if inj.accepted {
                    results.insert(format!("{name}#{k}"), "accepted".into());
                    b.problem(format!("{name}: accepted by the controller"));
                    pending = None;
                } else if !inj.resent {
                    // Never seen: the controller's bridge keeps the latest segment of each 1 ms
                    // poll, and a planner segment published in the same millisecond replaced
                    // this one before the RT cycle took it. Sent once more.
                    let (_, st) = b.state?;
                    let seg = bad_segment(name, st.t_ns, st.q_d, k);
                    let mut guard = port.borrow_mut();
                    let sent = guard.as_mut().is_some_and(|p| {
                        p.publisher.send_copy(SegmentMsg { segment: seg }).is_ok()
                    });
                    if sent {
                        resent += 1;
                        say(
                            ctx,
                            &format!("bad segment {k} ({name}) not seen, sent again"),
                        );
                        pending = Some(Injected {
                            rejections_before: last_rej.0,
                            t_s: ctx.t_s,
                            resent: true,
                            ..inj
                        });
                    } else {
                        return Some("bad segment could not be sent again".into());
                    }
                } else {
                    results.insert(format!("{name}#{k}"), "no rejection seen".into());
                    b.problem(format!("{name}: not rejected within 0.2 s (sent twice)"));
                    pending = None;
                }
            }
            return None;
        }
        if !b.mid_approach(0.2) || k >= 10 || ctx.t_s < next {
            if k >= 10 && !b.notes.iter().any(|n| n.starts_with("10 bad")) {
                let total = last_rej.0 - rej_start.unwrap_or(0);
                b.fig("rejections_during_injection", total);
                b.fig("bad_segments_rejected_with_code", ok);
                b.fig(
                    "supervisor_flags_during_injection",
                    format!("{flags_seen:#x}"),
                );
                b.fig("per_segment", json!(results));
                b.fig("resent_not_seen", resent);
                if flags_seen & (1 << 31) != 0 {
                    b.problem(format!(
                        "controller faulted during injection ({flags_seen:#x})"
                    ));
                }
                b.notes.push(format!(
                    "10 bad segments, {ok} rejected with the expected code; {} rejection(s) in all",
                    total
                ));
                b.concluded = true;
            }
            return None;
        }
        let (_, st) = b.state?;
        let i = (k % BAD_SEGMENTS.len() as u64) as usize;
        k += 1;
        let seg = bad_segment(BAD_SEGMENTS[i].0, st.t_ns, st.q_d, k);
        let mut guard = port.borrow_mut();
        let Some(port) = guard.as_mut() else {
            return Some("no segment port".into());
        };
        if std::env::var_os("LBRHIL_FAULTS_DRY").is_some() {
            b.injected = true;
            next = ctx.t_s + 0.25;
            return None;
        }
        if port
            .publisher
            .send_copy(SegmentMsg { segment: seg })
            .is_ok()
        {
            say(ctx, &format!("bad segment {} ({})", k, BAD_SEGMENTS[i].0));
            rej_start.get_or_insert(last_rej.0);
            b.injected = true;
            pending = Some(Injected {
                kind: i,
                rejections_before: last_rej.0,
                t_s: ctx.t_s,
                id: seg.id,
                resent: false,
                accepted: false,
            });
        }
        next = ctx.t_s + 0.25;
        None
    })
    .with_before(move |prefix| {
        *port_b.borrow_mut() = Some(segment_port(prefix)?);
        Ok(())
    });
    run_hooked(o, "bad-segments", 150.0, Expect::default(), &mut hook, p)
}

// ---------------------------------------------------------------------------------------------
// 8. bad commands

fn bad_commands(o: &FaultOptions, p: &mut dyn FnMut(&str)) -> ScenarioResult {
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

// ---------------------------------------------------------------------------------------------
// 9. controller SIGTERM / SIGKILL

fn controller_signal(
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
                if s.session != SessionState::CommandingActive && left_at.is_none() {
                    left_at = Some(ctx.t_s - t_sig);
                }
                if exit.is_none() {
                    exit = ctx.controller.exited();
                }
                let done = exit.is_some() && left_at.is_some() && b.rested(0.5);
                if done || ctx.t_s > t_sig + 15.0 {
                    b.fig("time_to_rest_s", rest_at.map(|v| round(v, 3)));
                    b.fig("time_to_commanding_end_s", left_at.map(|v| round(v, 3)));
                    b.fig("controller_exit_code", exit.map(|c| json!(c)));
                    b.fig("abort_reason", format!("{:?}", s.last_abort));
                    if term {
                        if exit != Some(Some(0)) {
                            b.problem(format!("controller exit {exit:?}, expected 0 (at rest)"));
                        }
                        // The damped stop must bring the arm to rest before the replies stop.
                        match (rest_at, left_at) {
                            (Some(r), Some(l)) if r <= l + 0.05 => {}
                            _ => b.problem(format!(
                                "arm not at rest before commanding ended (rest {rest_at:?}, \
                                 end {left_at:?})"
                            )),
                        }
                    } else if left_at.is_none() {
                        b.problem("the robot never ended commanding after the kill");
                    }
                    if s.last_abort != Some(AbortReason::Quality) {
                        b.problem(format!("commanding ended on {:?}", s.last_abort));
                    }
                    let secs = |v: Option<f64>| v.map_or("-".into(), |v| format!("{v:.3} s"));
                    b.notes.push(format!(
                        "{} at {t_sig:.2} s: arm at rest after {}, robot ended commanding after {} \
                         ({:?}), controller exit {}",
                        if term { "SIGTERM" } else { "SIGKILL" },
                        secs(rest_at),
                        secs(left_at),
                        s.last_abort,
                        match exit {
                            Some(Some(c)) => format!("code {c}"),
                            Some(None) => "by signal".into(),
                            None => "none yet".into(),
                        }
                    ));
                    phase = 2;
                    b.concluded = true;
                    return Some(format!(
                        "controller {} mid-motion; arm held",
                        if term { "stopped by SIGTERM" } else { "killed" }
                    ));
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

// ---------------------------------------------------------------------------------------------
// 11. contact (not an issue-8 item: the controller's contact check, fault 108)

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

fn contact(o: &FaultOptions, p: &mut dyn FnMut(&str)) -> ScenarioResult {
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
