//! Garbage datagrams from the robot's address.

use std::collections::BTreeMap;
use std::net::UdpSocket;

use lbrgrasp_shared::summary::ExitSummary;
use rand::SeedableRng;

use super::datagrams::{self, Garbage};
use crate::runs::fault_campaign::harness::{
    counts, run_hooked, Base, Expect, FaultOptions, Hook, ScenarioResult,
};

/// Reads `key=<u64>` from the controller's exit summary.
pub(super) fn garbage(o: &FaultOptions, p: &mut dyn FnMut(&str)) -> ScenarioResult {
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
        let summary = ExitSummary::parse(&text).ok();
        let dec = summary.as_ref().map(|s| s.decode_errors);
        let nan = summary.as_ref().map(|s| s.non_finite_dropped);
        let foreign = summary.as_ref().map(|s| s.foreign_dropped);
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
