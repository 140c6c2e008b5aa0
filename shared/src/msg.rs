//! IPC payloads: one fixed-size, pointer-free `#[repr(C)]` type per service of the DESIGN "IPC"
//! table (services live under the `lbrgrasp/` prefix, see `planner::ipc`).
//!
//! Follows realtime-and-ipc.md §1.3 (payload rules: self-contained, no heap, `#[repr(C)]`, only
//! fixed-size integers, floats and arrays so Python `ctypes` peers can mirror them) and §1.9
//! (Python bindings match on the type name, size and alignment). With the `ipc` feature every
//! payload implements iceoryx2's `ZeroCopySend` with a stable type name (`TYPE_NAME_*` below).
//!
//! Guarantees: every payload is `Copy`, has a fixed size, and has a `validate` function that a
//! receiver calls on anything from outside the process; validation returns a typed [`MsgError`]
//! and never panics. Strings are [`FixedStr`]: UTF-8 bytes plus a length, always NUL-terminated
//! (capacity `N - 1` bytes) so C and Python peers can read them as C strings.

use crate::model::DOF;
use crate::reason::Reason;
use crate::traj::Segment;
#[cfg(feature = "ipc")]
use iceoryx2::prelude::ZeroCopySend;

/// Capacity in bytes of a vision phrase / object label (DESIGN: ≤ 63 bytes UTF-8).
pub const PHRASE_MAX: usize = 63;
/// Capacity in bytes of a command text (DESIGN: ≤ 255 bytes).
pub const COMMAND_MAX: usize = 255;
/// Capacity in bytes of a status message.
pub const STATUS_TEXT_MAX: usize = 191;

/// Stable iceoryx2 type name of [`VisionQuery`] (Python peers must return the same string).
pub const TYPE_NAME_VISION_QUERY: &str = "lbrgrasp::VisionQuery";
/// Stable iceoryx2 type name of [`ObjectPose`].
pub const TYPE_NAME_OBJECT_POSE: &str = "lbrgrasp::ObjectPose";
/// Stable iceoryx2 type name of [`PlannerCommand`].
pub const TYPE_NAME_PLANNER_COMMAND: &str = "lbrgrasp::PlannerCommand";
/// Stable iceoryx2 type name of [`PlannerStatus`].
pub const TYPE_NAME_PLANNER_STATUS: &str = "lbrgrasp::PlannerStatus";
/// Stable iceoryx2 type name of [`SegmentMsg`].
pub const TYPE_NAME_SEGMENT: &str = "lbrgrasp::SegmentMsg";
/// Stable iceoryx2 type name of [`ControllerState`].
pub const TYPE_NAME_CONTROLLER_STATE: &str = "lbrgrasp::ControllerState";
/// Stable iceoryx2 type name of [`GripperCommand`].
pub const TYPE_NAME_GRIPPER_COMMAND: &str = "lbrgrasp::GripperCommand";
/// Stable iceoryx2 type name of [`GripperState`].
pub const TYPE_NAME_GRIPPER_STATE: &str = "lbrgrasp::GripperState";

/// Why a payload was rejected.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MsgError {
    /// A string is longer than its capacity (`len` bytes given, `max` allowed).
    StringTooLong {
        /// Length in bytes that was given.
        len: usize,
        /// Capacity in bytes.
        max: usize,
    },
    /// A string's bytes are not UTF-8.
    InvalidUtf8,
    /// A string contains a NUL byte inside its length.
    InteriorNul,
    /// A string that must not be empty is empty.
    EmptyString,
    /// A float field is NaN or infinite (name of the field).
    NonFinite(&'static str),
    /// A quaternion is not unit length within tolerance (its squared norm ×1e6, rounded).
    NotUnitQuaternion(u32),
    /// A value lies outside its allowed range (name of the field).
    OutOfRange(&'static str),
    /// An enum code is unknown (name of the field, code).
    UnknownCode(&'static str, u32),
    /// A reserved field is not zero.
    ReservedNotZero,
}

impl core::fmt::Display for MsgError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::StringTooLong { len, max } => {
                write!(
                    f,
                    "string of {len} bytes exceeds the capacity of {max} bytes"
                )
            }
            Self::InvalidUtf8 => f.write_str("string is not valid UTF-8"),
            Self::InteriorNul => f.write_str("string contains a NUL byte"),
            Self::EmptyString => f.write_str("string is empty"),
            Self::NonFinite(field) => write!(f, "field `{field}` is NaN or infinite"),
            Self::NotUnitQuaternion(n) => {
                write!(
                    f,
                    "quaternion squared norm {:.6} is not 1",
                    f64::from(*n) * 1e-6
                )
            }
            Self::OutOfRange(field) => write!(f, "field `{field}` is out of range"),
            Self::UnknownCode(field, c) => write!(f, "field `{field}` has unknown code {c}"),
            Self::ReservedNotZero => f.write_str("reserved field is not zero"),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for MsgError {}

/// A fixed-capacity UTF-8 string: `len` bytes of `bytes` are meaningful, the rest are zero.
/// Capacity is `N - 1` bytes so that the array is always NUL-terminated.
#[repr(C)]
#[cfg_attr(feature = "ipc", derive(ZeroCopySend))]
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct FixedStr<const N: usize> {
    /// UTF-8 bytes, zero after `len`.
    pub bytes: [u8; N],
    /// Number of meaningful bytes (≤ N - 1).
    pub len: u32,
}

impl<const N: usize> FixedStr<N> {
    /// Capacity in bytes.
    pub const CAPACITY: usize = N - 1;

    /// The empty string.
    pub const fn empty() -> Self {
        Self {
            bytes: [0; N],
            len: 0,
        }
    }

    /// Copies `s`; fails if it exceeds the capacity or contains NUL.
    pub fn new(s: &str) -> Result<Self, MsgError> {
        let src = s.as_bytes();
        if src.len() > Self::CAPACITY {
            return Err(MsgError::StringTooLong {
                len: src.len(),
                max: Self::CAPACITY,
            });
        }
        if src.contains(&0) {
            return Err(MsgError::InteriorNul);
        }
        let mut bytes = [0u8; N];
        for (d, s) in bytes.iter_mut().zip(src) {
            *d = *s;
        }
        Ok(Self {
            bytes,
            // Fits: at most N - 1 and N is a small const.
            len: u32::try_from(src.len()).map_err(|_| MsgError::StringTooLong {
                len: src.len(),
                max: Self::CAPACITY,
            })?,
        })
    }

    /// Copies `s` truncated to the capacity at a character boundary (for status texts the daemon
    /// composes itself; never used on input).
    pub fn new_truncated(s: &str) -> Self {
        let mut end = s.len().min(Self::CAPACITY);
        while end > 0 && !s.is_char_boundary(end) {
            end -= 1;
        }
        let head = s.get(..end).unwrap_or("");
        let mut bytes = [0u8; N];
        let mut n = 0u32;
        for (d, s) in bytes.iter_mut().zip(head.bytes().filter(|b| *b != 0)) {
            *d = s;
            n += 1;
        }
        Self { bytes, len: n }
    }

    /// The string, checked: length within capacity, UTF-8, no NUL inside.
    pub fn as_str(&self) -> Result<&str, MsgError> {
        let len = self.len as usize;
        if len > Self::CAPACITY {
            return Err(MsgError::StringTooLong {
                len,
                max: Self::CAPACITY,
            });
        }
        let b = self.bytes.get(..len).ok_or(MsgError::StringTooLong {
            len,
            max: Self::CAPACITY,
        })?;
        if b.contains(&0) {
            return Err(MsgError::InteriorNul);
        }
        core::str::from_utf8(b).map_err(|_| MsgError::InvalidUtf8)
    }

    /// Validates and requires a non-empty string.
    pub fn validate_non_empty(&self) -> Result<&str, MsgError> {
        let s = self.as_str()?;
        if s.trim().is_empty() {
            return Err(MsgError::EmptyString);
        }
        Ok(s)
    }
}

impl<const N: usize> Default for FixedStr<N> {
    fn default() -> Self {
        Self::empty()
    }
}

impl<const N: usize> core::fmt::Debug for FixedStr<N> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self.as_str() {
            Ok(s) => write!(f, "{s:?}"),
            Err(e) => write!(f, "<invalid: {e}>"),
        }
    }
}

/// Phrase / label string (≤ 63 bytes).
pub type Phrase = FixedStr<{ PHRASE_MAX + 1 }>;
/// Command text (≤ 255 bytes).
pub type CommandText = FixedStr<{ COMMAND_MAX + 1 }>;
/// Status message text (≤ 191 bytes).
pub type StatusText = FixedStr<{ STATUS_TEXT_MAX + 1 }>;

fn finite(field: &'static str, vals: &[f64]) -> Result<(), MsgError> {
    if vals.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(MsgError::NonFinite(field))
    }
}

/// `vision/query`: what the vision side should look for.
#[repr(C)]
#[cfg_attr(feature = "ipc", derive(ZeroCopySend))]
#[cfg_attr(feature = "ipc", type_name("lbrgrasp::VisionQuery"))]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct VisionQuery {
    /// Query id, increasing; poses answering it carry the same id (0 = none).
    pub query_id: u64,
    /// 1 = start tracking `phrase`, 0 = stop tracking (see [`VisionQuery::ACTION_TRACK`]).
    pub action: u32,
    /// Reserved, zero.
    pub reserved: u32,
    /// Object phrase, e.g. "orange drill".
    pub phrase: Phrase,
}

impl VisionQuery {
    /// `action`: stop tracking.
    pub const ACTION_STOP: u32 = 0;
    /// `action`: start tracking the phrase.
    pub const ACTION_TRACK: u32 = 1;

    /// A track query.
    pub fn track(query_id: u64, phrase: &str) -> Result<Self, MsgError> {
        Ok(Self {
            query_id,
            action: Self::ACTION_TRACK,
            reserved: 0,
            phrase: Phrase::new(phrase)?,
        })
    }

    /// Checks a received query.
    pub fn validate(&self) -> Result<(), MsgError> {
        match self.action {
            Self::ACTION_STOP => {
                self.phrase.as_str()?;
            }
            Self::ACTION_TRACK => {
                self.phrase.validate_non_empty()?;
            }
            c => return Err(MsgError::UnknownCode("action", c)),
        }
        if self.reserved != 0 {
            return Err(MsgError::ReservedNotZero);
        }
        Ok(())
    }
}

/// `vision/object_pose`: one 6D pose estimate of a labelled object.
#[repr(C)]
#[cfg_attr(feature = "ipc", derive(ZeroCopySend))]
#[cfg_attr(feature = "ipc", type_name("lbrgrasp::ObjectPose"))]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ObjectPose {
    /// Id of the query this pose answers (0 = unsolicited).
    pub query_id: u64,
    /// Capture time of the image in ns of CLOCK_MONOTONIC of the planner host (mapped by the
    /// vision side if it runs elsewhere).
    pub capture_ns: u64,
    /// Object position in m, robot base frame.
    pub position: [f64; 3],
    /// Object orientation as unit quaternion (w, x, y, z), robot base frame.
    pub orientation: [f64; 4],
    /// Detection confidence in [0, 1].
    pub confidence: f64,
    /// Label, the phrase of the query.
    pub label: Phrase,
}

impl ObjectPose {
    /// Largest accepted |position| component in m (the iiwa reaches 0.82 m; generous for the scene).
    pub const MAX_POSITION_M: f64 = 10.0;
    /// Accepted deviation of the quaternion norm from 1.
    pub const QUAT_NORM_TOL: f64 = 1e-3;

    /// Checks a received pose: finite values, unit quaternion, confidence in [0, 1], label.
    pub fn validate(&self) -> Result<(), MsgError> {
        finite("position", &self.position)?;
        finite("orientation", &self.orientation)?;
        finite("confidence", &[self.confidence])?;
        if self.position.iter().any(|p| p.abs() > Self::MAX_POSITION_M) {
            return Err(MsgError::OutOfRange("position"));
        }
        // Squared norm: |n² - 1| ≈ 2 |n - 1| near 1, and no sqrt is needed in no_std.
        let n2 = self.orientation.iter().map(|c| c * c).sum::<f64>();
        if (n2 - 1.0).abs() > 2.0 * Self::QUAT_NORM_TOL {
            // Saturating float→int cast is intended: only for the error text.
            return Err(MsgError::NotUnitQuaternion((n2 * 1e6) as u32));
        }
        if !(0.0..=1.0).contains(&self.confidence) {
            return Err(MsgError::OutOfRange("confidence"));
        }
        self.label.validate_non_empty()?;
        Ok(())
    }
}

/// `planner/command`: a command in words.
#[repr(C)]
#[cfg_attr(feature = "ipc", derive(ZeroCopySend))]
#[cfg_attr(feature = "ipc", type_name("lbrgrasp::PlannerCommand"))]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PlannerCommand {
    /// Sequence number chosen by the sender (echoed in `PlannerStatus::in_reply_to`; not 0).
    pub seq: u64,
    /// Command text, e.g. "Please grasp the orange drill".
    pub text: CommandText,
}

impl PlannerCommand {
    /// Builds a command.
    pub fn new(seq: u64, text: &str) -> Result<Self, MsgError> {
        Ok(Self {
            seq,
            text: CommandText::new(text)?,
        })
    }

    /// Checks a received command and returns its text.
    pub fn validate(&self) -> Result<&str, MsgError> {
        if self.seq == 0 {
            return Err(MsgError::OutOfRange("seq"));
        }
        self.text.validate_non_empty()
    }
}

/// Task state as sent on `planner/status`.
#[repr(u32)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TaskStateCode {
    /// No task.
    Idle = 0,
    /// Waiting for the object to be seen.
    Searching = 1,
    /// Moving to pre-grasp and grasp.
    Approach = 2,
    /// Closing the gripper.
    Grasp = 3,
    /// Moving to pre-place and place.
    Transport = 4,
    /// Opening the gripper.
    Release = 5,
    /// Moving away from the placed object.
    Retreat = 6,
    /// Task finished.
    Done = 7,
    /// Task failed (see the failure code).
    Failed = 8,
}

impl TryFrom<u32> for TaskStateCode {
    type Error = MsgError;
    fn try_from(c: u32) -> Result<Self, MsgError> {
        Ok(match c {
            0 => Self::Idle,
            1 => Self::Searching,
            2 => Self::Approach,
            3 => Self::Grasp,
            4 => Self::Transport,
            5 => Self::Release,
            6 => Self::Retreat,
            7 => Self::Done,
            8 => Self::Failed,
            c => return Err(MsgError::UnknownCode("state", c)),
        })
    }
}

/// Failure / reply reason as sent on `planner/status`.
#[repr(u32)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FailureCode {
    /// No failure.
    None = 0,
    /// The command was not understood (no motion was started).
    NotUnderstood = 1,
    /// The object was not seen within the search timeout.
    NotFound = 2,
    /// The object was lost for longer than the lost timeout.
    ObjectLost = 3,
    /// A target pose has no inverse-kinematics solution within the joint limits.
    Unreachable = 4,
    /// The trajectory optimiser failed.
    PlannerError = 5,
    /// No controller state for too long.
    ControllerLost = 6,
    /// Cancelled by a command.
    Cancelled = 7,
    /// A command arrived that is invalid in the current state (e.g. busy).
    Rejected = 8,
    /// Every grasp attempt closed the gripper on nothing (`gripper/state` said so).
    GraspFailed = 9,
}

impl TryFrom<u32> for FailureCode {
    type Error = MsgError;
    fn try_from(c: u32) -> Result<Self, MsgError> {
        Ok(match c {
            0 => Self::None,
            1 => Self::NotUnderstood,
            2 => Self::NotFound,
            3 => Self::ObjectLost,
            4 => Self::Unreachable,
            5 => Self::PlannerError,
            6 => Self::ControllerLost,
            7 => Self::Cancelled,
            8 => Self::Rejected,
            9 => Self::GraspFailed,
            c => return Err(MsgError::UnknownCode("failure", c)),
        })
    }
}

/// `planner/status`: task state, target, solver figures, reasons, replies to commands.
#[repr(C)]
#[cfg_attr(feature = "ipc", derive(ZeroCopySend))]
#[cfg_attr(feature = "ipc", type_name("lbrgrasp::PlannerStatus"))]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PlannerStatus {
    /// Status sequence number, increasing.
    pub seq: u64,
    /// `seq` of the command this status answers (0 = periodic status).
    pub in_reply_to: u64,
    /// Host CLOCK_MONOTONIC in ns when the status was composed.
    pub monotonic_ns: u64,
    /// Task state ([`TaskStateCode`] as u32).
    pub state: u32,
    /// Failure or reply reason ([`FailureCode`] as u32).
    pub failure: u32,
    /// Id of the last published segment (0 = none).
    pub segment_id: u64,
    /// Capture time (ns, host CLOCK_MONOTONIC) of the pose sample whose target that segment
    /// plans to (0 = none); lets a peer measure pose → segment latency.
    pub trigger_capture_ns: u64,
    /// Filtered target position in m, base frame (zero when none).
    pub target_position: [f64; 3],
    /// Target (grasp) yaw in rad about the base z axis.
    pub target_yaw: f64,
    /// Wall time of the last trajectory solve in s.
    pub last_solve_s: f64,
    /// Current horizon N (samples).
    pub horizon_n: u32,
    /// Current split N_s (samples).
    pub horizon_ns: u32,
    /// Target phrase.
    pub target: Phrase,
    /// Human-readable message (reply text or failure reason).
    pub message: StatusText,
}

impl PlannerStatus {
    /// Decoded state and failure code, checked.
    pub fn validate(&self) -> Result<(TaskStateCode, FailureCode), MsgError> {
        let s = TaskStateCode::try_from(self.state)?;
        let f = FailureCode::try_from(self.failure)?;
        finite("target_position", &self.target_position)?;
        finite("target_yaw", &[self.target_yaw, self.last_solve_s])?;
        self.target.as_str()?;
        self.message.as_str()?;
        Ok((s, f))
    }
}

/// `controller/segment`: one trajectory segment (layout in `traj`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SegmentMsg {
    /// The segment.
    pub segment: Segment,
}

// SAFETY: `Segment` and its `Sample`s are `#[repr(C)]`, `Copy`, made only of u64/u32/f64 and
// fixed-size arrays of them: no pointers, no handles, no Drop, identical in every process.
// `traj` cannot derive it itself because `traj` is compiled without the `ipc` feature's types.
#[cfg(feature = "ipc")]
unsafe impl ZeroCopySend for SegmentMsg {
    unsafe fn type_name() -> &'static str {
        TYPE_NAME_SEGMENT
    }
}

/// `controller/state`: the controller's clock and tracking state (≥ 100 Hz).
#[repr(C)]
#[cfg_attr(feature = "ipc", derive(ZeroCopySend))]
#[cfg_attr(feature = "ipc", type_name("lbrgrasp::ControllerState"))]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ControllerState {
    /// Controller trajectory time in ns (robot clock).
    pub t_ns: u64,
    /// Host CLOCK_MONOTONIC in ns at the same instant as `t_ns`.
    pub monotonic_ns: u64,
    /// FRI session state (FRI `ESessionState` code).
    pub session_state: u32,
    /// FRI connection quality (FRI `EConnectionQuality` code).
    pub quality: u32,
    /// Measured joint position in rad.
    pub q: [f64; DOF],
    /// Estimated joint velocity in rad/s.
    pub qd: [f64; DOF],
    /// Reference joint position in rad.
    pub q_d: [f64; DOF],
    /// Reference joint velocity in rad/s.
    pub qd_d: [f64; DOF],
    /// Commanded joint torque in N·m.
    pub tau: [f64; DOF],
    /// Measured joint torque in N·m (the robot's joint torque sensors, FRI `measuredTorque`);
    /// the last value received when a message lacks it (FRI sends it in every monitoring
    /// message), 0 before the first.
    pub tau_msr: [f64; DOF],
    /// Id of the active segment (0 = none, holding).
    pub active_segment_id: u64,
    /// Id of the pending segment (0 = none).
    pub pending_segment_id: u64,
    /// Total rejected segments.
    pub rejections: u64,
    /// Reason code of the last rejection (0 = none).
    pub last_rejection: u32,
    /// Supervisor fault flags (0 = healthy).
    pub supervisor_flags: u32,
    /// Control cycles run.
    pub cycles: u64,
    /// Median cycle compute time in ns.
    pub cycle_p50_ns: u64,
    /// Maximum cycle compute time in ns.
    pub cycle_max_ns: u64,
    /// Cycles that missed their deadline.
    pub missed_cycles: u64,
}

impl ControllerState {
    /// Checks a received state: all floats finite.
    pub fn validate(&self) -> Result<(), MsgError> {
        finite("q", &self.q)?;
        finite("qd", &self.qd)?;
        finite("q_d", &self.q_d)?;
        finite("qd_d", &self.qd_d)?;
        finite("tau", &self.tau)?;
        finite("tau_msr", &self.tau_msr)?;
        Ok(())
    }

    /// True while the supervisor has a fault latched ([`supervisor_flags::FAULTED`]).
    pub const fn is_faulted(&self) -> bool {
        supervisor_flags::is_faulted(self.supervisor_flags)
    }

    /// True while the controller's FRI session is COMMANDING_ACTIVE (`session_state`): only then
    /// does its reference hold the pose a new chain of segments must start from.
    pub const fn is_commanding_active(&self) -> bool {
        self.session_state == crate::fri::SessionState::CommandingActive.to_wire() as u32
    }

    /// True while the controller stops on request ([`supervisor_flags::STOPPING`]).
    pub const fn is_stopping(&self) -> bool {
        self.has_flag(supervisor_flags::STOPPING)
    }

    /// True if any bit of `flag` (a [`supervisor_flags`] constant) is set.
    pub const fn has_flag(&self, flag: u32) -> bool {
        self.supervisor_flags & flag != 0
    }

    /// Wire code of the latched fault (bits 16..24 of `supervisor_flags`), `None` when healthy.
    pub const fn fault_code(&self) -> Option<u16> {
        supervisor_flags::fault_code(self.supervisor_flags)
    }

    /// The latched fault, `None` when healthy (or for a code this build does not know).
    pub fn fault_reason(&self) -> Option<Reason> {
        supervisor_flags::fault_reason(self.supervisor_flags)
    }

    /// The reason of the last segment rejection, `None` if there was none (code 0).
    pub fn last_rejection_reason(&self) -> Option<Reason> {
        Reason::from_wire(self.last_rejection)
    }
}

/// Bits of `supervisor_flags` in `controller/state` (and of the exit summary's
/// `supervisor_flags`): fault and warning bits 0..10, the latched fault's [`Reason`] code in
/// bits 16..24, and [`FAULTED`] while a fault is latched. Encode with [`word`], decode with
/// [`is_faulted`], [`fault_code`], [`fault_reason`] and [`names`].
pub mod supervisor_flags {
    use crate::reason::Reason;

    /// A torque exceeded its limit (fault).
    pub const TORQUE_LIMIT: u32 = 1 << 0;
    /// The torque rate was clipped (warning).
    pub const TORQUE_RATE: u32 = 1 << 1;
    /// A position left the limits minus margin (fault).
    pub const POSITION_MARGIN: u32 = 1 << 2;
    /// A velocity exceeded its limit (fault).
    pub const VELOCITY_LIMIT: u32 = 1 << 3;
    /// Tracking error above the bound (fault).
    pub const TRACKING_ERROR: u32 = 1 << 4;
    /// NaN/Inf in a measurement, the reference or the torque (fault).
    pub const NON_FINITE: u32 = 1 << 5;
    /// No FRI input within the stale timeout, or a commanding message without measured
    /// positions (fault).
    pub const STALE_INPUT: u32 = 1 << 6;
    /// The session left COMMANDING_ACTIVE (fault).
    pub const SESSION_LEFT: u32 = 1 << 7;
    /// A stop was requested (SIGINT/SIGTERM): damped hold, not a fault.
    pub const STOPPING: u32 = 1 << 8;
    /// The external-torque estimate stayed over its limit for the debounce time: contact or
    /// collision (fault).
    pub const EXTERNAL_TORQUE: u32 = 1 << 9;
    /// Set while any fault is latched.
    pub const FAULTED: u32 = 1 << 31;
    /// Position of the latched fault's code in the word.
    pub const FAULT_CODE_SHIFT: u32 = 16;
    /// Mask of the latched fault's code in the word (8 bits).
    pub const FAULT_CODE_MASK: u32 = 0xFF << FAULT_CODE_SHIFT;

    /// Every flag bit with its name in plain words, in bit order.
    pub const NAMES: [(u32, &str); 11] = [
        (TORQUE_LIMIT, "torque limit"),
        (TORQUE_RATE, "torque rate clipped"),
        (POSITION_MARGIN, "position margin"),
        (VELOCITY_LIMIT, "velocity limit"),
        (TRACKING_ERROR, "tracking error"),
        (NON_FINITE, "non-finite value"),
        (STALE_INPUT, "stale input"),
        (SESSION_LEFT, "session left commanding"),
        (STOPPING, "stopping"),
        (EXTERNAL_TORQUE, "external torque"),
        (FAULTED, "faulted"),
    ];

    /// The published word: the flag bits `flags` (any code bits in it are dropped) with the
    /// code of `fault` in bits 16..24 (0 = none).
    pub const fn word(flags: u32, fault: Option<Reason>) -> u32 {
        let code = match fault {
            Some(r) => r.code() as u32,
            None => 0,
        };
        (flags & !FAULT_CODE_MASK) | ((code << FAULT_CODE_SHIFT) & FAULT_CODE_MASK)
    }

    /// True while a fault is latched.
    pub const fn is_faulted(word: u32) -> bool {
        word & FAULTED != 0
    }

    /// Code of the latched fault, `None` when no fault is latched.
    pub const fn fault_code(word: u32) -> Option<u16> {
        if is_faulted(word) {
            Some(((word & FAULT_CODE_MASK) >> FAULT_CODE_SHIFT) as u16)
        } else {
            None
        }
    }

    /// The latched fault, `None` when healthy or for an unknown code.
    pub fn fault_reason(word: u32) -> Option<Reason> {
        fault_code(word).and_then(Reason::from_code)
    }

    /// Names of the flag bits set in `word`, in bit order.
    pub fn names(word: u32) -> impl Iterator<Item = &'static str> {
        NAMES
            .into_iter()
            .filter(move |(bit, _)| word & bit != 0)
            .map(|(_, name)| name)
    }
}

/// `gripper/command`: open or close the gripper.
#[repr(C)]
#[cfg_attr(feature = "ipc", derive(ZeroCopySend))]
#[cfg_attr(feature = "ipc", type_name("lbrgrasp::GripperCommand"))]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct GripperCommand {
    /// Sequence number, increasing.
    pub seq: u64,
    /// [`GripperCommand::OPEN`] or [`GripperCommand::CLOSE`].
    pub action: u32,
    /// Reserved, zero.
    pub reserved: u32,
    /// Target opening width in m (open: final width; close: expected object width).
    pub width_m: f64,
    /// Grip force limit in N.
    pub force_n: f64,
}

impl GripperCommand {
    /// `action`: open.
    pub const OPEN: u32 = 0;
    /// `action`: close.
    pub const CLOSE: u32 = 1;
    /// Widest accepted opening in m.
    pub const MAX_WIDTH_M: f64 = 0.5;
    /// Largest accepted force in N.
    pub const MAX_FORCE_N: f64 = 1000.0;

    /// Checks a received command.
    pub fn validate(&self) -> Result<(), MsgError> {
        if self.action > Self::CLOSE {
            return Err(MsgError::UnknownCode("action", self.action));
        }
        if self.reserved != 0 {
            return Err(MsgError::ReservedNotZero);
        }
        finite("width_m", &[self.width_m])?;
        finite("force_n", &[self.force_n])?;
        if !(0.0..=Self::MAX_WIDTH_M).contains(&self.width_m) {
            return Err(MsgError::OutOfRange("width_m"));
        }
        if !(0.0..=Self::MAX_FORCE_N).contains(&self.force_n) {
            return Err(MsgError::OutOfRange("force_n"));
        }
        Ok(())
    }
}

/// `gripper/state`: what the gripper driver reports about its jaws, like the object-detection
/// status of common adaptive grippers (a Robotiq 2F's `gOBJ`): still moving, stopped on an
/// object, or at the end of the stroke with nothing between the jaws.
#[repr(C)]
#[cfg_attr(feature = "ipc", derive(ZeroCopySend))]
#[cfg_attr(feature = "ipc", type_name("lbrgrasp::GripperState"))]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct GripperState {
    /// Sequence number, increasing.
    pub seq: u64,
    /// `seq` of the last [`GripperCommand`] the driver executes (0 = none yet).
    pub command_seq: u64,
    /// One of [`GripperState::MOVING`], [`GripperState::OPENED`], [`GripperState::HOLDING`],
    /// [`GripperState::EMPTY`].
    pub status: u32,
    /// Reserved, zero.
    pub reserved: u32,
    /// Jaw opening in m.
    pub width_m: f64,
}

impl GripperState {
    /// `status`: the jaws are moving.
    pub const MOVING: u32 = 0;
    /// `status`: opened to the commanded width.
    pub const OPENED: u32 = 1;
    /// `status`: closing stopped on an object (it is held).
    pub const HOLDING: u32 = 2;
    /// `status`: closed to the end of the stroke, nothing between the jaws (a missed grasp or a
    /// lost object).
    pub const EMPTY: u32 = 3;

    /// Checks a received state.
    pub fn validate(&self) -> Result<(), MsgError> {
        if self.status > Self::EMPTY {
            return Err(MsgError::UnknownCode("status", self.status));
        }
        if self.reserved != 0 {
            return Err(MsgError::ReservedNotZero);
        }
        finite("width_m", &[self.width_m])?;
        if !(0.0..=GripperCommand::MAX_WIDTH_M).contains(&self.width_m) {
            return Err(MsgError::OutOfRange("width_m"));
        }
        Ok(())
    }
}

/// Name (below the prefix) and creator QoS of one service. Every process opens a service with
/// exactly these values (`open_or_create`), so whichever starts first creates it compatibly;
/// iceoryx2 refuses an opener asking for more than the creator set (realtime-and-ipc.md §1.4).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ServiceSpec {
    /// Service name below the prefix, e.g. "vision/query" (full: "lbrgrasp/vision/query").
    pub name: &'static str,
    /// Stable payload type name.
    pub type_name: &'static str,
    /// Samples a late subscriber receives on connect.
    pub history_size: usize,
    /// Samples buffered per subscriber.
    pub subscriber_max_buffer_size: usize,
    /// Publishers allowed at once.
    pub max_publishers: usize,
    /// Subscribers allowed at once.
    pub max_subscribers: usize,
    /// Full buffer: replace the oldest sample (true) instead of refusing the new one.
    pub safe_overflow: bool,
}

/// Default service prefix (DESIGN "IPC").
pub const DEFAULT_PREFIX: &str = "lbrgrasp";

/// `vision/query`: the current query survives for a vision node that starts later.
pub const SERVICE_VISION_QUERY: ServiceSpec = ServiceSpec {
    name: "vision/query",
    type_name: TYPE_NAME_VISION_QUERY,
    history_size: 1,
    subscriber_max_buffer_size: 4,
    max_publishers: 1,
    max_subscribers: 4,
    safe_overflow: true,
};
/// `vision/object_pose`: ≈30 Hz stream; the planner drains it every loop.
pub const SERVICE_OBJECT_POSE: ServiceSpec = ServiceSpec {
    name: "vision/object_pose",
    type_name: TYPE_NAME_OBJECT_POSE,
    history_size: 0,
    subscriber_max_buffer_size: 16,
    max_publishers: 2,
    max_subscribers: 4,
    safe_overflow: true,
};
/// `planner/command`: any number of short-lived `lbr-planner say` publishers.
pub const SERVICE_PLANNER_COMMAND: ServiceSpec = ServiceSpec {
    name: "planner/command",
    type_name: TYPE_NAME_PLANNER_COMMAND,
    history_size: 0,
    subscriber_max_buffer_size: 8,
    max_publishers: 4,
    max_subscribers: 2,
    safe_overflow: true,
};
/// `planner/status`: replies and periodic status.
pub const SERVICE_PLANNER_STATUS: ServiceSpec = ServiceSpec {
    name: "planner/status",
    type_name: TYPE_NAME_PLANNER_STATUS,
    history_size: 1,
    subscriber_max_buffer_size: 16,
    max_publishers: 1,
    max_subscribers: 8,
    safe_overflow: true,
};
/// `controller/segment`: latest value (buffer 1, history 1, overwrite).
pub const SERVICE_SEGMENT: ServiceSpec = ServiceSpec {
    name: "controller/segment",
    type_name: TYPE_NAME_SEGMENT,
    history_size: 1,
    subscriber_max_buffer_size: 1,
    max_publishers: 1,
    max_subscribers: 4,
    safe_overflow: true,
};
/// `controller/state`: ≥ 100 Hz; readers want the newest.
pub const SERVICE_CONTROLLER_STATE: ServiceSpec = ServiceSpec {
    name: "controller/state",
    type_name: TYPE_NAME_CONTROLLER_STATE,
    history_size: 1,
    subscriber_max_buffer_size: 4,
    max_publishers: 1,
    max_subscribers: 4,
    safe_overflow: true,
};
/// `gripper/state` (published by the gripper driver at a few tens of Hz).
pub const SERVICE_GRIPPER_STATE: ServiceSpec = ServiceSpec {
    name: "gripper/state",
    type_name: TYPE_NAME_GRIPPER_STATE,
    history_size: 1,
    subscriber_max_buffer_size: 4,
    max_publishers: 1,
    max_subscribers: 4,
    safe_overflow: true,
};
/// `gripper/command`.
pub const SERVICE_GRIPPER_COMMAND: ServiceSpec = ServiceSpec {
    name: "gripper/command",
    type_name: TYPE_NAME_GRIPPER_COMMAND,
    history_size: 1,
    subscriber_max_buffer_size: 4,
    max_publishers: 1,
    max_subscribers: 4,
    safe_overflow: true,
};

#[cfg(test)]
mod tests {
    use super::supervisor_flags::{self as flags, word};
    use super::*;

    #[test]
    fn supervisor_word_round_trips_the_fault() {
        let w = word(
            flags::TRACKING_ERROR | flags::FAULTED,
            Some(Reason::TrackingError),
        );
        assert_eq!(w, (1 << 31) | (1 << 4) | (104 << 16));
        let s = ControllerState {
            supervisor_flags: w,
            last_rejection: 11,
            ..ControllerState::default()
        };
        assert!(s.is_faulted() && !s.is_stopping());
        assert!(s.has_flag(flags::TRACKING_ERROR));
        assert_eq!(s.fault_code(), Some(104));
        assert_eq!(s.fault_reason(), Some(Reason::TrackingError));
        assert_eq!(s.last_rejection_reason(), Some(Reason::SegmentLate));
        let names: Vec<&str> = flags::names(w).collect();
        assert_eq!(names, ["tracking error", "faulted"]);
        // Code bits in the flags are replaced, not or-ed.
        assert_eq!(word(flags::FAULT_CODE_MASK, None), 0);
    }

    #[test]
    fn a_healthy_state_has_no_fault() {
        let s = ControllerState {
            supervisor_flags: flags::STOPPING | flags::TORQUE_RATE,
            ..ControllerState::default()
        };
        assert!(!s.is_faulted() && s.is_stopping());
        assert_eq!(s.fault_code(), None);
        assert_eq!(s.fault_reason(), None);
        assert_eq!(s.last_rejection_reason(), None);
    }
}
