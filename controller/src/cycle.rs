//! The controller cycle (DESIGN.md data flow inside `lbr-controller`): decode FRI monitoring →
//! session state → robot clock → velocity estimate → swap in the pending segment at its start
//! time → evaluate the reference → computed torque → supervisor → encode the command.
//!
//! Session handling (fri-protocol.md §4): entering COMMANDING_WAIT re-arms the supervisor and
//! sets the hold reference to `ipoData.jointPosition` (updated every WAIT cycle, so ACTIVE starts
//! exactly where the robot's interpolator is); in COMMANDING_ACTIVE the reference comes from the
//! active segment (or that hold); leaving COMMANDING_ACTIVE latches
//! [`Fault::SessionLeft`]. In TORQUE mode the command
//! carries `q_d` as joint position and the computed torque; with the recommended zero joint
//! impedance stiffness the position only feeds the robot's own monitoring.
//!
//! The overlay torque is clipped to `min(overlay_torque_limit, torque_limit − |g(q)|)`, `g(q)`
//! from the controller's model (the robot adds its own gravity torque in torque mode).
//!
//! Cost: one decode (~1 µs), one RNEA and one gravity pass (~1.5 µs), one encode (~0.1 µs) and
//! a few hundred flops;
//! never allocates, never panics (`tests/no_alloc.rs`, `benches/cycle.rs`).

use crate::client::{FriClient, Setpoint};
use crate::config::ControllerConfig;
use crate::law::{ComputedTorque, Gains, Integrator};
use crate::reference::ReferenceManager;
use crate::supervisor::{flags, Fault, Supervisor};
use crate::time::{RobotClock, RobotTime};
use crate::velocity::VelocityEstimator;
use crate::Joints;
use lbrgrasp_shared::dynamics::gravity;
use lbrgrasp_shared::fri::{
    decode_monitoring, encode_command, ClientCommandMode, FriError, Monitoring, SessionState,
};
use lbrgrasp_shared::msg::{supervisor_flags, ControllerState};
use lbrgrasp_shared::reason::Reason;
use lbrgrasp_shared::traj::{Reference, Segment};
use lbrgrasp_shared::{JointVector, Model};

/// Why a cycle produced no reply.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CycleError {
    /// The datagram was not a valid monitoring message (not answered, like the SDK).
    Decode(FriError),
    /// The command did not fit the output buffer.
    Encode(FriError),
    /// The message decoded but carries a NaN or infinity in a joint array or the tracking
    /// performance; dropped before it touches any state (not answered, counted).
    NonFinite,
    /// The message is a duplicate of, or up to [`REORDER_WINDOW`] older than, the last one
    /// handled (link reordering or duplication): dropped, not answered, counted. Its answer
    /// would be late anyway, and handling it would step the measured pose back in time.
    OutOfOrder,
}

/// How far back (messages) a `sequenceCounter` still counts as reordered; a larger step back
/// is a robot that restarted its counter and is accepted. The window starts afresh after a
/// receive timeout and with every IDLE message (a restarted robot may begin near its old
/// counter).
pub const REORDER_WINDOW: u32 = 1000;

impl CycleError {
    /// The wire-stable reason of a dropped datagram; `None` for codec errors (they carry the
    /// FRI codec's own code, see [`code`](Self::code)).
    pub const fn reason(&self) -> Option<Reason> {
        match self {
            Self::Decode(_) | Self::Encode(_) => None,
            Self::NonFinite => Some(Reason::NonFiniteDatagram),
            Self::OutOfOrder => Some(Reason::OutOfOrderDatagram),
        }
    }

    /// Numeric code: the FRI codec's code (+1000 for encode errors), else the [`Reason`] code.
    pub fn code(&self) -> u16 {
        match self {
            Self::Decode(e) => e.code(),
            Self::Encode(e) => e.code().saturating_add(1000),
            Self::NonFinite => Reason::NonFiniteDatagram.code(),
            Self::OutOfOrder => Reason::OutOfOrderDatagram.code(),
        }
    }
}

/// The whole RT-side controller. Construct once at start-up (it is ~16 KB; keep it in a `Box` or
/// a static on small stacks); then call [`on_datagram`](Self::on_datagram) for every datagram.
#[derive(Clone, Debug)]
pub struct Controller {
    cfg: ControllerConfig,
    clock: RobotClock,
    velocity: VelocityEstimator,
    law: ComputedTorque,
    /// Integral of the tracking error (cleared when commanding begins).
    integral: Integrator,
    /// The model with gravity when the robot adds its own gravity torque (for the overlay clip).
    robot_gravity: Option<Model>,
    supervisor: Supervisor,
    refs: ReferenceManager,
    client: FriClient,
    q: Joints,
    last_t: Option<RobotTime>,
    stopping: bool,
    decode_errors: u64,
    non_finite_inputs: u64,
    out_of_order_inputs: u64,
    last_sequence: Option<u32>,
    last_reference: Reference,
    last_command_torque: Joints,
    /// Joint position sent in the last commanding reply, rad (slew-limit origin).
    last_command_position: Joints,
    /// Largest `|τ_ext|` per joint seen in COMMANDING_ACTIVE while no fault was latched, N·m.
    max_external_torque: Joints,
    state: ControllerState,
}

impl Controller {
    /// A controller for `model` with the (validated) configuration `cfg`.
    pub fn new(cfg: &ControllerConfig, model: &Model) -> Self {
        let gains = Gains::from_omega(&cfg.omega, cfg.zeta);
        Self {
            cfg: *cfg,
            clock: RobotClock::default(),
            velocity: VelocityEstimator::new(cfg.velocity_cutoff_hz),
            law: ComputedTorque::new(model, gains, !cfg.gravity_compensated_by_robot)
                .with_drive_model(cfg.armature, cfg.friction),
            integral: Integrator::new(&gains, cfg.integral_time_s, cfg.integral_limit),
            robot_gravity: cfg.gravity_compensated_by_robot.then_some(*model),
            supervisor: Supervisor::new(cfg.supervisor),
            refs: ReferenceManager::new(cfg.segment_limits, cfg.splice),
            client: FriClient::default(),
            q: [0.0; 7],
            last_t: None,
            stopping: false,
            decode_errors: 0,
            non_finite_inputs: 0,
            out_of_order_inputs: 0,
            last_sequence: None,
            last_reference: Reference::default(),
            last_command_torque: [0.0; 7],
            last_command_position: [0.0; 7],
            max_external_torque: [0.0; 7],
            state: ControllerState::default(),
        }
    }

    /// One cycle for the received datagram `rx`: decodes it, offers `segment` (a newly arrived
    /// segment from the slot, if any), runs the law and supervisor, and writes the reply into
    /// `tx`. Returns the reply length, or `Ok(None)` when this message is not answered (IDLE, or
    /// not the `receiveMultiplier`-th). Never allocates, never panics.
    pub fn on_datagram(
        &mut self,
        rx: &[u8],
        segment: Option<&Segment>,
        tx: &mut [u8],
    ) -> Result<Option<usize>, CycleError> {
        let m = match decode_monitoring(rx) {
            Ok(m) => m,
            Err(e) => {
                self.decode_errors += 1;
                return Err(CycleError::Decode(e));
            }
        };
        // A NaN that reaches the cycle would be taken for missing input (a StaleInput fault and
        // a hold) or, in the ipo position, be mirrored back to the robot. Such a datagram is
        // not a valid robot message: drop it like an undecodable one, before the clock, the
        // session or the velocity estimate see it. A robot that keeps sending them ends up
        // with no answers, which the stale timeout and the robot's own quality check handle.
        if !monitoring_is_finite(&m) {
            self.non_finite_inputs += 1;
            return Err(CycleError::NonFinite);
        }
        if m.session_state == SessionState::Idle {
            // The robot (re)starts its session: its counter may start anywhere, and IDLE is
            // never answered, so there is nothing to reorder against.
            self.last_sequence = None;
        } else {
            if let Some(last) = self.last_sequence {
                let back = last.wrapping_sub(m.sequence_counter);
                if back < REORDER_WINDOW {
                    self.out_of_order_inputs += 1;
                    return Err(CycleError::OutOfOrder);
                }
            }
            self.last_sequence = Some(m.sequence_counter);
        }
        self.on_monitoring(&m, segment, tx)
    }

    /// The cycle after decoding (used by [`on_datagram`](Self::on_datagram); public for tests).
    pub fn on_monitoring(
        &mut self,
        m: &Monitoring,
        segment: Option<&Segment>,
        tx: &mut [u8],
    ) -> Result<Option<usize>, CycleError> {
        let (now, dt_s) = self.advance_clock(m);
        let prev = self.client.observe(m.session_state);
        let new = m.session_state;
        let (measured, qd, ipo) = self.measure(m, now);
        self.follow_session(prev, new, now, &ipo);
        if let Some(seg) = segment {
            self.offer(seg, new, now);
        }
        let sp = if new == SessionState::CommandingActive {
            self.command(m, now, dt_s, measured.is_some(), &qd)
        } else {
            self.last_reference = Reference {
                q: ipo,
                ..Reference::default()
            };
            Setpoint {
                position: ipo,
                torque: [0.0; 7],
            }
        };
        self.last_command_torque = sp.torque;
        // In COMMANDING_WAIT the reply mirrors the ipo position: the origin of the first
        // COMMANDING_ACTIVE step.
        self.last_command_position = sp.position;
        let reply = self.reply(m, &sp, tx)?;
        self.fill_state(m, now, &qd);
        Ok(reply)
    }

    /// Advances the robot clock for `m`; returns the time and the step the rate clip and the
    /// contact debounce count for this cycle, in s: the robot-clock step, at most one nominal
    /// reply period (`sendPeriod × receiveMultiplier`). After a gap (the clock accepts steps up
    /// to `clock.max_step_ms`) one reply may then change the torque by one period's worth only,
    /// and one cycle over a contact limit counts as one period of contact.
    fn advance_clock(&mut self, m: &Monitoring) -> (RobotTime, f64) {
        let now = self.clock.update(
            m.timestamp.map(|t| t.as_nanos()),
            m.send_period_ms,
            self.cfg.max_clock_step_ns,
        );
        let nominal_s =
            f64::from(m.send_period_ms.max(1)) * 1e-3 * f64::from(m.receive_multiplier.max(1));
        let dt_s = self
            .last_t
            .map_or(1e-3, |t| now.seconds_since(t))
            .min(nominal_s);
        self.last_t = Some(now);
        (now, dt_s)
    }

    /// Takes the measured pose (if present and finite) and updates the velocity estimate;
    /// returns the measurement, the velocity estimate and the ipo position (or its stand-in).
    fn measure(&mut self, m: &Monitoring, now: RobotTime) -> (Option<Joints>, Joints, Joints) {
        let measured = m
            .measured_position
            .filter(|q| q.iter().all(|x| x.is_finite()));
        let qd = match measured {
            Some(q) => {
                self.q = q;
                self.velocity.update(now, &q)
            }
            None => self.velocity.get(),
        };
        let ipo = m.ipo_position.or(measured).unwrap_or(self.q);
        (measured, qd, ipo)
    }

    /// Session transitions: entering commanding re-arms, COMMANDING_WAIT holds at the ipo
    /// position, leaving COMMANDING_ACTIVE latches [`Fault::SessionLeft`].
    fn follow_session(
        &mut self,
        prev: SessionState,
        new: SessionState,
        now: RobotTime,
        ipo: &Joints,
    ) {
        let commanding = matches!(
            new,
            SessionState::CommandingWait | SessionState::CommandingActive
        );
        let was_commanding = matches!(
            prev,
            SessionState::CommandingWait | SessionState::CommandingActive
        );
        if commanding && !was_commanding {
            self.supervisor.rearm();
            self.integral.reset();
            if self.stopping {
                self.supervisor.set_flag(flags::STOPPING);
            }
        }
        if new == SessionState::CommandingWait {
            // Hold where commanding begins: the robot's interpolator position, exactly.
            self.refs.hold_at(now, ipo);
            self.supervisor.reset_rate([0.0; 7]);
        }
        if prev == SessionState::CommandingActive && new != prev {
            self.supervisor.trip(Fault::SessionLeft);
            self.refs.hold_at(now, &self.q);
        }
    }

    /// Offers a newly arrived segment (a rejection is counted by the reference manager).
    fn offer(&mut self, seg: &Segment, new: SessionState, now: RobotTime) {
        // Only in COMMANDING_ACTIVE: during WAIT the hold follows the ipo position every
        // cycle, so a segment spliced onto it could be invalidated before it starts.
        let accepting = new == SessionState::CommandingActive
            && self.supervisor.fault().is_none()
            && !self.stopping;
        let _ = self.refs.offer(seg, now, accepting);
    }

    /// COMMANDING_ACTIVE: reference, supervisor checks, computed torque and the slew-limited
    /// joint position.
    fn command(
        &mut self,
        m: &Monitoring,
        now: RobotTime,
        dt_s: f64,
        measured: bool,
        qd: &Joints,
    ) -> Setpoint {
        if !measured {
            self.trip_and_hold(Fault::StaleInput, now);
        }
        let mut r = self.supervise(m, now, dt_s, qd);
        let mut torque = [0.0; 7];
        if m.client_command_mode == Some(ClientCommandMode::Torque) {
            if let Some(model) = &self.robot_gravity {
                let g: Joints = gravity(model, &JointVector::from(self.q)).into();
                self.supervisor.set_gravity_torque(&g);
            }
            // The integral runs only while tracking: a latched fault or a stop holds it, so it
            // never pushes harder against whatever stopped the arm.
            if self.supervisor.fault().is_none() && !self.stopping {
                self.integral.update(&self.q, &r.q, dt_s);
            }
            let a_i = self.integral.acceleration();
            let mut tau = self.law.torque(&self.q, qd, &r, &a_i);
            // A torque that latches a fault is not sent: the hold's torque is, filtered once
            // (clip and rate clip against the torque sent last).
            if self.supervisor.check_torque(&tau).is_some() {
                self.refs.hold_at(now, &self.q);
                r = self.refs.reference(now);
                tau = self.law.torque(&self.q, qd, &r, &a_i);
            }
            let _ = self.supervisor.filter_torque(&mut tau, dt_s);
            torque = tau;
        }
        // The joint position goes to the robot, which checks every step against its
        // velocity limits and ends commanding on a jump (fri-protocol.md §8 mock 4;
        // lbr_fri_ros2's CommandGuard). A re-anchored hold (a fault, a stop) moves the
        // reference to the measured pose at once; the position sent follows it at no more
        // than v_max per send period, the torque law still uses the hold itself.
        let step_s = f64::from(m.send_period_ms.max(1)) * 1e-3;
        let position = slew(
            &self.last_command_position,
            &r.q,
            &self.cfg.supervisor.velocity_limit,
            step_s,
        );
        self.last_reference = r;
        Setpoint { position, torque }
    }

    /// The reference at `now` after the state and contact checks (re-anchored at the measured
    /// pose when they latch a new fault).
    fn supervise(&mut self, m: &Monitoring, now: RobotTime, dt_s: f64, qd: &Joints) -> Reference {
        let mut r = self.refs.reference(now);
        let healthy = self.supervisor.fault().is_none();
        let tracking = healthy && !self.stopping;
        let mut found = self.supervisor.check_state(&self.q, qd, &r.q, tracking);
        if let (true, Some(ext)) = (healthy, &m.external_torque) {
            for (mx, t) in self.max_external_torque.iter_mut().zip(ext.iter()) {
                *mx = mx.max(t.abs());
            }
            let contact = self.supervisor.check_external(ext, dt_s);
            found = found.or(contact);
        }
        // Re-anchor the hold only when the fault is new; a persisting violation must not
        // drag the hold pose along with the arm.
        if found.is_some() && healthy {
            self.refs.hold_at(now, &self.q);
            r = self.refs.reference(now);
        }
        r
    }

    /// Encodes the reply when one is due (not in IDLE, every `receiveMultiplier`-th message).
    fn reply(
        &mut self,
        m: &Monitoring,
        sp: &Setpoint,
        tx: &mut [u8],
    ) -> Result<Option<usize>, CycleError> {
        if m.session_state != SessionState::Idle && self.client.due(m.receive_multiplier) {
            if let Some(c) = self.client.command(m, sp) {
                let n = encode_command(&c, tx).map_err(CycleError::Encode)?;
                return Ok(Some(n));
            }
        }
        Ok(None)
    }

    fn trip_and_hold(&mut self, f: Fault, now: RobotTime) {
        if self.supervisor.trip(f) {
            self.refs.hold_at(now, &self.q);
        }
    }

    fn fill_state(&mut self, m: &Monitoring, now: RobotTime, qd: &Joints) {
        let word = self.supervisor_word();
        let s = &mut self.state;
        s.t_ns = now.as_nanos();
        s.session_state = m.session_state.to_wire() as u32;
        s.quality = m.quality.to_wire() as u32;
        s.q = self.q;
        s.qd = *qd;
        s.q_d = self.last_reference.q;
        s.qd_d = self.last_reference.qd;
        s.tau = self.last_command_torque;
        if let Some(t) = m
            .measured_torque
            .filter(|t| t.iter().all(|x| x.is_finite()))
        {
            s.tau_msr = t;
        }
        s.active_segment_id = self.refs.active_id();
        s.pending_segment_id = self.refs.pending_id();
        s.rejections = self.refs.rejections();
        s.last_rejection = u32::from(self.refs.last_rejection().map_or(0, Reason::code));
        s.supervisor_flags = word;
        s.cycles += 1;
    }

    /// `supervisor_flags` as published: the [`flags`] bits, with the latched fault's reason code
    /// in bits 16..24 (0 = none); see [`supervisor_flags::word`].
    pub fn supervisor_word(&self) -> u32 {
        let fault = self.supervisor.fault().map(|f| f.reason());
        supervisor_flags::word(self.supervisor.flags(), fault)
    }

    /// Called by the RT loop when no datagram arrived for `supervisor.stale_timeout_ns`: latches
    /// [`Fault::StaleInput`] if the session was commanding and starts the reorder window afresh
    /// (the robot may come back with a restarted counter). Nothing is sent (the robot only gets
    /// answers).
    pub fn on_receive_timeout(&mut self) {
        self.last_sequence = None;
        if matches!(
            self.client.last_state(),
            SessionState::CommandingActive | SessionState::CommandingWait
        ) {
            let now = self.clock.now();
            self.trip_and_hold(Fault::StaleInput, now);
            self.state.supervisor_flags = self.supervisor_word();
        }
    }

    /// SIGINT/SIGTERM: switch to a damped hold at the current measured pose and refuse new
    /// segments. The RT loop keeps holding and answering until the robot leaves
    /// COMMANDING_ACTIVE ([`session_state`](Self::session_state)); [`is_at_rest`](Self::is_at_rest)
    /// tells whether the arm was at rest then.
    pub fn request_stop(&mut self) {
        if !self.stopping {
            self.stopping = true;
            self.supervisor.set_flag(flags::STOPPING);
            let now = self.clock.now();
            self.refs.hold_at(now, &self.q);
        }
    }

    /// The session state of the last message handled (IDLE before the first).
    pub fn session_state(&self) -> SessionState {
        self.client.last_state()
    }

    /// True when not commanding, or every estimated joint speed is below `rest_velocity`.
    pub fn is_at_rest(&self) -> bool {
        let commanding = matches!(
            self.client.last_state(),
            SessionState::CommandingActive | SessionState::CommandingWait
        );
        !commanding
            || self
                .velocity
                .get()
                .iter()
                .all(|v| v.abs() < self.cfg.rest_velocity)
    }

    /// The state sample of the last cycle (`monotonic_ns` and the timing fields are the RT loop's
    /// to fill).
    pub fn state(&self) -> &ControllerState {
        &self.state
    }

    /// The latched fault, if any.
    pub fn fault(&self) -> Option<Fault> {
        self.supervisor.fault()
    }

    /// Current controller time.
    pub fn now(&self) -> RobotTime {
        self.clock.now()
    }

    /// The reference of the last commanding cycle.
    pub fn reference(&self) -> &Reference {
        &self.last_reference
    }

    /// Datagrams that failed to decode.
    pub fn decode_errors(&self) -> u64 {
        self.decode_errors
    }

    /// Datagrams that decoded but carried a NaN or infinity (dropped, not answered).
    pub fn non_finite_inputs(&self) -> u64 {
        self.non_finite_inputs
    }

    /// Duplicated or reordered monitoring messages (dropped, not answered).
    pub fn out_of_order_inputs(&self) -> u64 {
        self.out_of_order_inputs
    }

    /// Largest `|τ_ext|` per joint (the robot's external-torque estimate) seen while commanding
    /// without a latched fault, N·m: the margin to `supervisor.external_torque_limit`.
    pub fn max_external_torque(&self) -> &Joints {
        &self.max_external_torque
    }

    /// Robot clock jumps seen.
    pub fn clock_jumps(&self) -> u64 {
        self.clock.jumps()
    }

    /// The configuration in use.
    pub fn config(&self) -> &ControllerConfig {
        &self.cfg
    }
}

/// True when every joint array and the tracking performance of `m` are finite (absent fields
/// count as finite; their absence is handled by the cycle).
fn monitoring_is_finite(m: &Monitoring) -> bool {
    let arrays = [
        &m.measured_position,
        &m.measured_torque,
        &m.commanded_position,
        &m.commanded_torque,
        &m.external_torque,
        &m.ipo_position,
    ];
    arrays
        .iter()
        .all(|a| a.is_none_or(|v| v.iter().all(|x| x.is_finite())))
        && m.tracking_performance.is_none_or(f64::is_finite)
}

/// `target` approached from `from` by at most `v_max · dt_s` per joint (rad; v_max in rad/s,
/// dt_s in s). Exactly `target` when it is within reach, so a reference moving below the
/// velocity limits passes unchanged.
fn slew(from: &Joints, target: &Joints, v_max: &Joints, dt_s: f64) -> Joints {
    let mut out = *target;
    for (((o, f), t), v) in out.iter_mut().zip(from).zip(target).zip(v_max) {
        let max_step = v * dt_s;
        // min/max rather than clamp: no panic path even for a bad limit.
        *o = f + (t - f).max(-max_step).min(max_step);
    }
    out
}
