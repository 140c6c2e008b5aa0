//! Commanded joint torques as the mock robot received them, decoded from its recorder.

use lbrgrasp_shared::fri::SessionState;

/// Commanded joint torques seen at the robot: the torque of every command the mock robot
/// received and accepted in COMMANDING_ACTIVE, decoded from its recorder (so it is what went
/// over the wire, not what the controller reports about itself).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct TorqueFigures {
    /// Accepted COMMANDING_ACTIVE commands with a torque.
    pub commands: u64,
    /// Largest |τ| per joint in N·m.
    pub peak_abs_nm: [f64; 7],
    /// Largest |Δτ| / Δt per joint in N·m/s between consecutive commands, Δt being the robot
    /// time between the monitoring messages they answer (`reflectedSequenceCounter` × send
    /// period): the rate of the command stream the controller produced. The first command
    /// after COMMANDING_WAIT counts against zero (the robot applied no overlay torque before).
    pub peak_rate_nm_s: [f64; 7],
    /// Largest |Δτ| / Δt per joint in N·m/s of the torque the robot applied (the last command
    /// received in each robot cycle, Δt = robot time between those cycles). Above
    /// `peak_rate_nm_s` only when host stalls bunch several replies into one robot cycle.
    pub peak_applied_rate_nm_s: [f64; 7],
}

/// Robot-side torque bookkeeping (see [`TorqueFigures`]).
#[derive(Debug, Clone, Default)]
pub(crate) struct TorqueTracker {
    pub(crate) figures: TorqueFigures,
    /// Send period of the robot in ns.
    period_ns: u64,
    /// Last accepted ACTIVE command: answered sequence counter and torque (`None` after a
    /// non-active command: the next one counts against zero torque).
    last_cmd: Option<(u32, [f64; 7])>,
    /// Whether the previous command was outside COMMANDING_ACTIVE.
    from_zero: bool,
    /// Applied torque of the previous robot cycle (sim ns, τ) and of the current one.
    prev_tick: Option<(u64, [f64; 7])>,
    cur_tick: Option<(u64, [f64; 7])>,
}

fn max_rate(peak: &mut [f64; 7], a: &[f64; 7], b: &[f64; 7], dt_s: f64) {
    if dt_s > 0.0 {
        for ((p, x), y) in peak.iter_mut().zip(a).zip(b) {
            *p = p.max((x - y).abs() / dt_s);
        }
    }
}

impl TorqueTracker {
    pub(crate) fn new(period_ns: u64) -> Self {
        Self {
            period_ns: period_ns.max(1),
            from_zero: true,
            ..Self::default()
        }
    }

    pub(crate) fn finish_tick(&mut self) {
        if let Some((t, tau)) = self.cur_tick.take() {
            if let Some((t0, tau0)) = self.prev_tick {
                let dt = t.saturating_sub(t0).max(self.period_ns) as f64 * 1e-9;
                max_rate(&mut self.figures.peak_applied_rate_nm_s, &tau, &tau0, dt);
            }
            self.prev_tick = Some((t, tau));
        }
    }

    /// One recorded received datagram.
    pub(crate) fn on_received(&mut self, e: &crate::robot::recorder::Event) {
        if e.bytes.is_empty() || e.error_code.is_some() {
            return;
        }
        let Ok(cmd) = lbrgrasp_shared::fri::decode_command(&e.bytes) else {
            return;
        };
        if e.session != SessionState::CommandingActive {
            // The robot applies no overlay torque outside COMMANDING_ACTIVE.
            self.finish_tick();
            self.prev_tick = Some((e.sim_ns, [0.0; 7]));
            self.last_cmd = None;
            self.from_zero = true;
            return;
        }
        let Some(tau) = cmd.joint_torque else {
            return;
        };
        let f = &mut self.figures;
        f.commands += 1;
        for (p, t) in f.peak_abs_nm.iter_mut().zip(&tau) {
            *p = p.max(t.abs());
        }
        let refl = cmd.reflected_sequence_counter;
        match self.last_cmd {
            Some((r0, tau0)) => {
                let d = refl.wrapping_sub(r0);
                // d = 0: a second answer to the same message; d ≥ 2^31: reordered.
                if d > 0 && d < (1 << 31) {
                    let dt = f64::from(d) * self.period_ns as f64 * 1e-9;
                    max_rate(&mut f.peak_rate_nm_s, &tau, &tau0, dt);
                }
            }
            None if self.from_zero => {
                let dt = self.period_ns as f64 * 1e-9;
                max_rate(&mut f.peak_rate_nm_s, &tau, &[0.0; 7], dt);
            }
            None => {}
        }
        self.from_zero = false;
        self.last_cmd = Some((refl, tau));
        match self.cur_tick {
            Some((t, _)) if t == e.sim_ns => self.cur_tick = Some((t, tau)),
            _ => {
                self.finish_tick();
                self.cur_tick = Some((e.sim_ns, tau));
            }
        }
    }
}
