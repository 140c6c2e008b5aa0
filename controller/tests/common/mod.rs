//! In-process robot for controller tests: encodes FRI monitoring datagrams with the project's
//! codec and integrates the rigid-body model under the commanded torque (gravity compensated, as
//! the iiwa and the mock do in torque mode) plus the controller's default armature on the
//! diagonal, without friction; [`controller`] feeds no friction forward, so the controller's
//! model is exact here. Not the HIL mock robot: no UDP, no timing.
#![allow(dead_code)]

use lbrgrasp_controller::{Controller, ControllerConfig};
use lbrgrasp_shared::dynamics::{mass_matrix, rnea};
use lbrgrasp_shared::fri::{
    decode_command, encode_monitoring, ClientCommandMode, Command, ConnectionQuality, Monitoring,
    SessionState, Timestamp, MAX_DATAGRAM_LEN,
};
use lbrgrasp_shared::traj::{Sample, Segment};
use lbrgrasp_shared::{JointVector, Model};
use nalgebra::Vector3;

pub const Q0: [f64; 7] = [0.3, -0.5, 0.7, 1.0, -0.4, 0.8, -0.2];
pub const PERIOD_NS: u64 = 1_000_000;
pub const T_START_NS: u64 = 1_700_000_000_000_000_000;

pub struct SimRobot {
    pub model: Model,
    pub q: [f64; 7],
    pub qd: [f64; 7],
    pub ipo: [f64; 7],
    pub seq: u32,
    pub t_ns: u64,
    pub state: SessionState,
    pub mode: ClientCommandMode,
    pub receive_multiplier: u32,
    pub tau: [f64; 7],
    /// `monitorData.externalTorque` to report (N·m); `None` leaves the field out.
    pub external: Option<[f64; 7]>,
    /// `monitorData.measuredTorque` to report (N·m); `None` leaves the field out.
    pub measured_torque: Option<[f64; 7]>,
    /// Reflected motor inertia on the diagonal of `M`, kg·m² (the controller's default).
    pub armature: [f64; 7],
}

impl SimRobot {
    pub fn new(q: [f64; 7]) -> Self {
        let mut model = Model::iiwa14();
        model.gravity = Vector3::zeros();
        Self {
            model,
            q,
            qd: [0.0; 7],
            ipo: q,
            seq: 0,
            t_ns: T_START_NS,
            state: SessionState::MonitoringReady,
            mode: ClientCommandMode::Torque,
            receive_multiplier: 1,
            tau: [0.0; 7],
            external: None,
            measured_torque: None,
            armature: lbrgrasp_controller::config::ARMATURE,
        }
    }

    pub fn monitoring(&self) -> Monitoring {
        let commanding = matches!(
            self.state,
            SessionState::CommandingWait | SessionState::CommandingActive
        );
        Monitoring {
            sequence_counter: self.seq,
            session_state: self.state,
            quality: ConnectionQuality::Excellent,
            send_period_ms: 1,
            receive_multiplier: self.receive_multiplier,
            number_of_joints: Some(7),
            measured_position: Some(self.q),
            timestamp: Some(Timestamp {
                sec: (self.t_ns / 1_000_000_000) as u32,
                nanosec: (self.t_ns % 1_000_000_000) as u32,
            }),
            ipo_position: commanding.then_some(self.ipo),
            client_command_mode: Some(self.mode),
            external_torque: self.external,
            measured_torque: self.measured_torque,
            ..Monitoring::default()
        }
    }

    /// Encodes the current monitoring message into `buf`; returns its length.
    pub fn datagram(&self, buf: &mut [u8; MAX_DATAGRAM_LEN]) -> usize {
        encode_monitoring(&self.monitoring(), buf).unwrap()
    }

    /// Applies a reply (torque in COMMANDING_ACTIVE torque mode) for one period and advances time.
    pub fn step(&mut self, reply: Option<&[u8]>) -> Option<Command> {
        let cmd = reply.map(|r| decode_command(r).unwrap());
        self.tau = [0.0; 7];
        if let Some(c) = &cmd {
            if self.state == SessionState::CommandingActive {
                if let Some(t) = c.joint_torque {
                    self.tau = t;
                }
            }
        }
        self.integrate(PERIOD_NS);
        self.seq = self.seq.wrapping_add(1);
        self.t_ns += PERIOD_NS;
        cmd
    }

    fn integrate(&mut self, dt_ns: u64) {
        if self.state != SessionState::CommandingActive {
            return;
        }
        let sub = 10;
        let h = dt_ns as f64 * 1e-9 / sub as f64;
        let tau = JointVector::from(self.tau);
        for _ in 0..sub {
            let q = JointVector::from(self.q);
            let qd = JointVector::from(self.qd);
            let mut m = mass_matrix(&self.model, &q);
            for j in 0..7 {
                m[(j, j)] += self.armature[j];
            }
            let bias = rnea(&self.model, &q, &qd, &JointVector::zeros());
            let qdd = m
                .cholesky()
                .expect("M + B is positive definite")
                .solve(&(tau - bias));
            for j in 0..7 {
                self.qd[j] += h * qdd[j];
                self.q[j] += h * self.qd[j];
            }
        }
    }
}

/// Runs one cycle: robot datagram → controller → reply applied to the robot.
pub fn cycle(
    robot: &mut SimRobot,
    ctrl: &mut Controller,
    seg: Option<&Segment>,
) -> Option<Command> {
    let mut rx = [0u8; MAX_DATAGRAM_LEN];
    let mut tx = [0u8; MAX_DATAGRAM_LEN];
    let n = robot.datagram(&mut rx);
    let reply = ctrl.on_datagram(&rx[..n], seg, &mut tx).unwrap();
    robot.step(reply.map(|len| &tx[..len]))
}

pub fn controller() -> (Controller, ControllerConfig) {
    let model = Model::iiwa14();
    let mut cfg = ControllerConfig::iiwa14(&model);
    cfg.friction = lbrgrasp_controller::law::FrictionModel::NONE;
    cfg.validate().unwrap();
    (Controller::new(&cfg, &model), cfg)
}

/// Brings a fresh robot/controller pair to COMMANDING_ACTIVE (a few WAIT cycles first).
pub fn to_active(robot: &mut SimRobot, ctrl: &mut Controller) {
    robot.state = SessionState::MonitoringReady;
    for _ in 0..5 {
        cycle(robot, ctrl, None);
    }
    robot.state = SessionState::CommandingWait;
    for _ in 0..5 {
        cycle(robot, ctrl, None);
    }
    robot.state = SessionState::CommandingActive;
}

/// A rest-to-rest segment from `q0`: symmetric jerk pattern (zero net acceleration and velocity),
/// amplitude `a` rad/s³, step `h_ns`, starting at `t0_ns`.
pub fn rest_to_rest(id: u64, t0_ns: u64, q0: [f64; 7], a: f64, h_ns: u64) -> Segment {
    let pattern = [0.0, 1.0, -1.0, -1.0, 1.0, 0.0];
    let jerks: Vec<[f64; 7]> = pattern
        .iter()
        .map(|p| core::array::from_fn(|j| p * a * (1.0 - 0.1 * j as f64)))
        .collect();
    let x0 = Sample {
        q: q0,
        ..Sample::default()
    };
    Segment::integrate(id, t0_ns, h_ns, &x0, &jerks).unwrap()
}
