//! Bad segments on the controller's segment service.

use std::cell::RefCell;
use std::collections::BTreeMap;
use std::rc::Rc;

use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::*;
use lbrgrasp_shared::ipc::{node, open_service, IpcError, OpenService, Svc};
use lbrgrasp_shared::msg::{supervisor_flags, SegmentMsg, ServiceSpec, SERVICE_SEGMENT};
use lbrgrasp_shared::reason::Reason;
use lbrgrasp_shared::traj::Segment;
use serde_json::json;

use crate::rig::{HookCtx, HookError};
use crate::runs::fault_campaign::harness::{
    run_hooked, say, Base, Expect, FaultOptions, Hook, ScenarioResult,
};

struct SegmentPort {
    _node: Node<Svc>,
    _svc: OpenService<SegmentMsg>,
    publisher: Publisher<Svc, SegmentMsg, ()>,
}

fn segment_port(prefix: &str) -> Result<SegmentPort, IpcError> {
    let node = node(None)?;
    // Created here, before the controller and planner open it, with room for one more
    // publisher (the planner's stays the first; the injector is the second).
    let spec = ServiceSpec {
        max_publishers: SERVICE_SEGMENT.max_publishers + 1,
        ..SERVICE_SEGMENT
    };
    let svc = open_service::<SegmentMsg>(&node, prefix, &spec)?;
    let publisher = svc.publisher()?;
    Ok(SegmentPort {
        _node: node,
        _svc: svc,
        publisher,
    })
}

/// The bad segments: (name, expected reason code).
const BAD_SEGMENTS: [(&str, u32); 5] = [
    ("nan", Reason::SegmentNonFinite.code() as u32),
    ("outside_limits", Reason::SegmentPositionLimit.code() as u32),
    ("discontinuous", Reason::SegmentDiscontinuous.code() as u32),
    ("past", Reason::SegmentLate.code() as u32),
    ("out_of_order", Reason::SegmentOutOfOrder.code() as u32),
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

/// The bad-segment scenario's state between world-loop iterations.
#[derive(Default)]
struct BadSegments {
    port: Rc<RefCell<Option<SegmentPort>>>,
    k: u64,
    next: f64,
    pending: Option<Injected>,
    resent: u32,
    results: BTreeMap<String, String>,
    ok: u32,
    last_rej: (u64, u32),
    flags_seen: u32,
    rej_start: Option<u64>,
}

pub(super) fn bad_segments(o: &FaultOptions, p: &mut dyn FnMut(&str)) -> ScenarioResult {
    let mut bad = BadSegments::default();
    let port_b = Rc::clone(&bad.port);
    let mut hook =
        Hook::new(120.0, move |b: &mut Base, ctx| bad.tick(b, ctx)).with_before(move |prefix| {
            *port_b.borrow_mut() =
                Some(segment_port(prefix).map_err(|e| HookError(e.to_string()))?);
            Ok(())
        });
    run_hooked(o, "bad-segments", 150.0, Expect::default(), &mut hook, p)
}

impl BadSegments {
    fn tick(&mut self, b: &mut Base, ctx: &mut HookCtx<'_>) -> Option<String> {
        for s in ctx.states {
            self.last_rej = (s.rejections, s.last_rejection);
            if b.injected {
                self.flags_seen |= s.supervisor_flags;
            }
            if let Some(inj) = self.pending.as_mut() {
                inj.accepted |= s.pending_segment_id == inj.id || s.active_segment_id == inj.id;
            }
        }
        if let Some(inj) = self.pending {
            return self.follow_up(b, ctx, inj);
        }
        if !b.mid_approach(0.2) || self.k >= 10 || ctx.t_s < self.next {
            if self.k >= 10 && !b.notes.iter().any(|n| n.starts_with("10 bad")) {
                self.conclude(b);
            }
            return None;
        }
        self.inject(b, ctx)
    }

    /// The injected segment's fate: rejected with its code, accepted, or not seen (then sent
    /// once more).
    fn follow_up(&mut self, b: &mut Base, ctx: &mut HookCtx<'_>, inj: Injected) -> Option<String> {
        let k = self.k;
        let (name, code) = BAD_SEGMENTS[inj.kind];
        if self.last_rej.0 > inj.rejections_before {
            let got = self.last_rej.1;
            self.results
                .insert(format!("{name}#{k}"), format!("rejected code {got}"));
            if got == code {
                self.ok += 1;
            } else {
                b.problem(format!("{name}: reason code {got}, expected {code}"));
            }
            self.pending = None;
        } else if ctx.t_s > inj.t_s + 0.2 {
            if inj.accepted {
                self.results
                    .insert(format!("{name}#{k}"), "accepted".into());
                b.problem(format!("{name}: accepted by the controller"));
                self.pending = None;
            } else if !inj.resent {
                // Never seen: the controller's bridge keeps the latest segment of each 1 ms
                // poll, and a planner segment published in the same millisecond replaced this
                // one before the RT cycle took it. Sent once more.
                let (_, st) = b.state?;
                let seg = bad_segment(name, st.t_ns, st.q_d, k);
                let sent =
                    self.port.borrow_mut().as_mut().is_some_and(|p| {
                        p.publisher.send_copy(SegmentMsg { segment: seg }).is_ok()
                    });
                if !sent {
                    return Some("bad segment could not be sent again".into());
                }
                self.resent += 1;
                say(
                    ctx,
                    &format!("bad segment {k} ({name}) not seen, sent again"),
                );
                self.pending = Some(Injected {
                    rejections_before: self.last_rej.0,
                    t_s: ctx.t_s,
                    resent: true,
                    ..inj
                });
            } else {
                self.results
                    .insert(format!("{name}#{k}"), "no rejection seen".into());
                b.problem(format!("{name}: not rejected within 0.2 s (sent twice)"));
                self.pending = None;
            }
        }
        None
    }

    /// After ten segments: the figures.
    fn conclude(&mut self, b: &mut Base) {
        let (ok, flags_seen) = (self.ok, self.flags_seen);
        let total = self.last_rej.0 - self.rej_start.unwrap_or(0);
        b.fig("rejections_during_injection", total);
        b.fig("bad_segments_rejected_with_code", ok);
        b.fig(
            "supervisor_flags_during_injection",
            format!("{flags_seen:#x}"),
        );
        b.fig("per_segment", json!(self.results));
        b.fig("resent_not_seen", self.resent);
        if supervisor_flags::is_faulted(flags_seen) {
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

    /// The next bad segment, every 0.25 s mid-approach.
    fn inject(&mut self, b: &mut Base, ctx: &mut HookCtx<'_>) -> Option<String> {
        let (_, st) = b.state?;
        let i = (self.k % BAD_SEGMENTS.len() as u64) as usize;
        self.k += 1;
        let k = self.k;
        let seg = bad_segment(BAD_SEGMENTS[i].0, st.t_ns, st.q_d, k);
        let port_rc = Rc::clone(&self.port);
        let mut guard = port_rc.borrow_mut();
        let Some(port) = guard.as_mut() else {
            return Some("no segment port".into());
        };
        if std::env::var_os("LBRHIL_FAULTS_DRY").is_some() {
            b.injected = true;
            self.next = ctx.t_s + 0.25;
            return None;
        }
        if port
            .publisher
            .send_copy(SegmentMsg { segment: seg })
            .is_ok()
        {
            say(ctx, &format!("bad segment {} ({})", k, BAD_SEGMENTS[i].0));
            self.rej_start.get_or_insert(self.last_rej.0);
            b.injected = true;
            self.pending = Some(Injected {
                kind: i,
                rejections_before: self.last_rej.0,
                t_s: ctx.t_s,
                id: seg.id,
                resent: false,
                accepted: false,
            });
        }
        self.next = ctx.t_s + 0.25;
        None
    }
}
