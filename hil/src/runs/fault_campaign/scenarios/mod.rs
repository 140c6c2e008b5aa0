//! The fault campaign's scenarios, one file each; see [`super`] for the generic criteria and each
//! `expected` text for the scenario's own.

pub mod config_errors;
pub mod datagrams;

mod bad_commands;
mod bad_segments;
mod contact;
mod controller_signal;
mod controller_stall;
mod fri_link;
mod garbage;
mod planner;
mod vision;

use self::bad_commands::bad_commands;
use self::bad_segments::bad_segments;
use self::contact::contact;
use self::controller_signal::controller_signal;
use self::controller_stall::controller_stall;
use self::fri_link::{fri_link, link_bound, Sweep};
use self::garbage::garbage;
use self::planner::{planner_kill, planner_stall};
use self::vision::vision;
use crate::runs::fault_campaign::harness::Scenario;

/// Every scenario, in the order the campaign runs them.
pub(super) fn all() -> Vec<Scenario> {
    let mut all = planner_and_link();
    all.extend(controller_and_inputs());
    all.extend(stops_contact_and_config());
    all
}

/// The planner killed or stalled, and the FRI link degraded.
fn planner_and_link() -> Vec<Scenario> {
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
    ]
}

/// The controller stalled, and bad inputs: datagrams, vision poses, segments, commands.
fn controller_and_inputs() -> Vec<Scenario> {
    vec![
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
    ]
}

/// The controller stopped by a signal, a contact, and broken configurations.
fn stops_contact_and_config() -> Vec<Scenario> {
    vec![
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
