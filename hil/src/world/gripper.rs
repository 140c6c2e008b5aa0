//! A parallel-jaw gripper with realistic timing and a physical grasp test.
//!
//! Follows DESIGN.md ("gripper/command": open/close, width, force; in HIL the scene plays the
//! gripper) and the seed's top-down grasp (§V). Defaults are those of a common 85 mm-stroke
//! adaptive gripper: full stroke in 0.4 s, 20–235 N grip force.
//!
//! # Model
//! * The jaw width moves linearly at `stroke_m / close_time_s` (closing) or
//!   `stroke_m / open_time_s` (opening) towards its target.
//! * While closing, the jaws touch the object when the width reaches the object's grasp width.
//!   At that instant the grasp is judged on the TCP's offset from the object's grasp frame,
//!   expressed in that frame: across the jaws (x, the finger pads' width) within
//!   `across_jaw_tolerance_m` plus the object's handle half-length, along the approach axis (z) within `height_tolerance_m`, and along
//!   the closing axis (y) anywhere the closing jaws still push the object to the centre: up to
//!   half the free opening, `(w₀ − w_object)/2 − closing_margin_m`, with `w₀` the opening when
//!   closing began. The yaw must be within `yaw_tolerance_rad` modulo π (the jaws are
//!   symmetric), the approach axis within `tilt_tolerance_rad` of straight down, and the speed of
//!   the TCP relative to the grasp point below `relative_speed_tolerance_mps`. Otherwise the
//!   jaws close on nothing and the miss is reported with the figures that decided it.
//! * A grasp also needs friction to carry the weight: `2 μ F ≥ safety · m g`; otherwise the
//!   object slips out when lifted (reported as [`GripperEventKind::Slipped`]), at contact or
//!   later if the force is lowered while holding. (Inertial loads while carrying are not
//!   modelled: the safety factor covers them.)
//! * A held object keeps its pose relative to the TCP and reports its mass ([`Gripper::payload`])
//!   so the rig can load the simulated robot with it.
//! * Opening releases the object at once; it is placed if the place box test
//!   ([`Scene::check_place`]) passes, else dropped on the table.
//!
//! The TCP velocity is the finite difference of successive `step` calls (no dependency on the
//! robot simulation); call `step` at the rig's rate (≥ 100 Hz).

use lbrgrasp_shared::msg;
use nalgebra::{Isometry3, Vector3};
use serde::{Deserialize, Serialize};

use crate::world::config_check::{check_non_negative, check_positive, invalid, ConfigError};
use crate::world::scene::{
    symmetric_yaw_error, wrap_pi, yaw_of, ObjectState, ObjectVelocity, PlaceCheck, Scene,
};

/// Standard gravity in m/s².
const G_MPS2: f64 = 9.81;

/// Gripper parameters (`[gripper]` in `config/scene.toml`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GripperConfig {
    /// Maximum jaw opening in m.
    pub stroke_m: f64,
    /// Time in s to close over the full stroke.
    pub close_time_s: f64,
    /// Time in s to open over the full stroke.
    pub open_time_s: f64,
    /// Smallest grip force in N the gripper can apply.
    pub min_force_n: f64,
    /// Largest grip force in N the gripper can apply.
    pub max_force_n: f64,
    /// Friction coefficient between finger pads and objects (dimensionless).
    pub friction: f64,
    /// Safety factor on the weight the friction must carry (dimensionless, ≥ 1).
    pub hold_safety_factor: f64,
    /// Largest TCP offset in m from the grasp frame across the jaws (grasp frame x, the finger
    /// pads' width direction) at contact, added to the object's handle half-length.
    pub across_jaw_tolerance_m: f64,
    /// Largest TCP offset in m from the grasp frame along the approach axis (grasp frame z).
    pub height_tolerance_m: f64,
    /// Margin in m kept from the half free opening along the closing axis (grasp frame y).
    pub closing_margin_m: f64,
    /// Largest yaw error in rad (modulo π) at contact for a grasp.
    pub yaw_tolerance_rad: f64,
    /// Largest angle in rad between the TCP approach axis and straight down at contact.
    pub tilt_tolerance_rad: f64,
    /// Largest TCP speed in m/s relative to the grasp point at contact for a grasp.
    pub relative_speed_tolerance_mps: f64,
    /// Largest distance in m from the TCP at which an object counts as "between the jaws" (for
    /// reporting which object a miss was aimed at).
    pub capture_radius_m: f64,
}

impl Default for GripperConfig {
    fn default() -> Self {
        Self {
            stroke_m: 0.085,
            close_time_s: 0.4,
            open_time_s: 0.4,
            min_force_n: 20.0,
            max_force_n: 235.0,
            friction: 0.5,
            hold_safety_factor: 2.0,
            across_jaw_tolerance_m: 0.015,
            height_tolerance_m: 0.015,
            closing_margin_m: 0.005,
            yaw_tolerance_rad: 0.20,
            tilt_tolerance_rad: 0.15,
            relative_speed_tolerance_mps: 0.15,
            capture_radius_m: 0.10,
        }
    }
}

impl GripperConfig {
    /// Checks every field's range.
    pub fn validate(&self) -> Result<(), ConfigError> {
        check_positive("gripper.stroke_m", self.stroke_m)?;
        check_positive("gripper.close_time_s", self.close_time_s)?;
        check_positive("gripper.open_time_s", self.open_time_s)?;
        check_positive("gripper.min_force_n", self.min_force_n)?;
        check_positive("gripper.max_force_n", self.max_force_n)?;
        if self.max_force_n < self.min_force_n {
            return Err(invalid(
                "gripper.max_force_n",
                "must be >= gripper.min_force_n",
            ));
        }
        check_positive("gripper.friction", self.friction)?;
        check_positive("gripper.hold_safety_factor", self.hold_safety_factor)?;
        if self.hold_safety_factor < 1.0 {
            return Err(invalid("gripper.hold_safety_factor", "must be >= 1"));
        }
        check_positive(
            "gripper.across_jaw_tolerance_m",
            self.across_jaw_tolerance_m,
        )?;
        check_positive("gripper.height_tolerance_m", self.height_tolerance_m)?;
        check_non_negative("gripper.closing_margin_m", self.closing_margin_m)?;
        check_positive("gripper.yaw_tolerance_rad", self.yaw_tolerance_rad)?;
        check_positive("gripper.tilt_tolerance_rad", self.tilt_tolerance_rad)?;
        check_positive(
            "gripper.relative_speed_tolerance_mps",
            self.relative_speed_tolerance_mps,
        )?;
        check_non_negative("gripper.capture_radius_m", self.capture_radius_m)
    }
}

/// What the planner asks of the gripper.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum GripperCommand {
    /// Open fully.
    Open,
    /// Close with this grip force in N (clamped to the gripper's range).
    Close {
        /// Grip force in N.
        force_n: f64,
    },
}

impl std::fmt::Display for GripperCommand {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            GripperCommand::Open => write!(f, "open"),
            GripperCommand::Close { force_n } => write!(f, "close with {force_n:.0} N"),
        }
    }
}

impl GripperCommand {
    /// The command carried by a `gripper/command` payload, after validating it (the payload's
    /// width is the planner's expectation and is not needed by the simulated jaws).
    pub fn from_msg(m: &msg::GripperCommand) -> Result<Self, msg::MsgError> {
        m.validate()?;
        Ok(if m.action == msg::GripperCommand::CLOSE {
            GripperCommand::Close { force_n: m.force_n }
        } else {
            GripperCommand::Open
        })
    }
}

/// The figures that decide a grasp.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GraspCheck {
    /// Distance in m between TCP and grasp frame origin.
    pub position_error_m: f64,
    /// TCP offset in m from the grasp frame origin in grasp-frame axes `[x across the jaws,
    /// y closing, z approach]`.
    pub offset_in_grasp_m: [f64; 3],
    /// Allowed |offset| in m along the closing axis for this object and opening.
    pub closing_allowance_m: f64,
    /// Allowed |offset| in m across the jaws for this object.
    pub across_allowance_m: f64,
    /// Yaw error in rad modulo π.
    pub yaw_error_rad: f64,
    /// Angle in rad between TCP z and straight down.
    pub tilt_rad: f64,
    /// TCP speed in m/s relative to the grasp point.
    pub relative_speed_mps: f64,
}

/// Why a grasp failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MissReason {
    /// No free object within the capture radius.
    NothingBetweenJaws,
    /// TCP too far from the grasp frame.
    Position,
    /// Yaw error too large.
    Yaw,
    /// Gripper not top-down.
    Tilt,
    /// TCP moving too fast relative to the object.
    RelativeSpeed,
}

/// Something the gripper did.
#[derive(Debug, Clone, PartialEq)]
pub enum GripperEventKind {
    /// The jaws closed on object `object`.
    Grasped {
        /// Scene index.
        object: usize,
        /// Figures at contact.
        check: GraspCheck,
    },
    /// The jaws closed without holding anything.
    Missed {
        /// Scene index of the object aimed at, if any was between the jaws.
        object: Option<usize>,
        /// The first tolerance violated.
        reason: MissReason,
        /// Figures at contact (absent when nothing was between the jaws).
        check: Option<GraspCheck>,
    },
    /// The grip force cannot carry the object: it stays on the table.
    Slipped {
        /// Scene index.
        object: usize,
        /// Grip force in N applied.
        force_n: f64,
        /// Grip force in N needed (`safety · m g / (2 μ)`).
        required_n: f64,
    },
    /// Released inside the place box within tolerance.
    Placed {
        /// Scene index.
        object: usize,
        /// Horizontal error in m from the place centre.
        error_m: f64,
    },
    /// Released elsewhere.
    Dropped {
        /// Scene index.
        object: usize,
        /// Horizontal error in m from the place centre.
        error_m: f64,
        /// Height in m of the underside above the box floor at release.
        drop_height_m: f64,
    },
}

/// An event with its scene time.
#[derive(Debug, Clone, PartialEq)]
pub struct GripperEvent {
    /// Scene time in s.
    pub t_s: f64,
    /// What happened.
    pub kind: GripperEventKind,
}

/// The object the gripper holds, as the robot dynamics need it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Payload {
    /// Scene index.
    pub object: usize,
    /// Mass in kg.
    pub mass_kg: f64,
    /// Centre of mass in m in the TCP frame.
    pub com_in_tcp_m: Vector3<f64>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Jaws {
    /// Moving towards `target_m`; `force_n` is the commanded force when closing.
    Moving {
        width_m: f64,
        target_m: f64,
        force_n: f64,
    },
    /// Stopped on an object at its grasp width.
    Holding {
        width_m: f64,
        force_n: f64,
        object: usize,
    },
}

/// The gripper. Starts fully open.
#[derive(Debug, Clone, PartialEq)]
pub struct Gripper {
    cfg: GripperConfig,
    jaws: Jaws,
    last: Option<(f64, Isometry3<f64>)>,
    tcp_velocity_mps: Vector3<f64>,
    open_requested: bool,
    miss_reported: bool,
    /// Jaw opening in m when the current close began.
    closing_from_m: f64,
}

impl Gripper {
    /// A fully open gripper.
    pub fn new(cfg: GripperConfig) -> Self {
        Self {
            cfg,
            jaws: Jaws::Moving {
                width_m: cfg.stroke_m,
                target_m: cfg.stroke_m,
                force_n: 0.0,
            },
            last: None,
            tcp_velocity_mps: Vector3::zeros(),
            open_requested: false,
            miss_reported: false,
            closing_from_m: cfg.stroke_m,
        }
    }

    /// Its configuration.
    pub fn config(&self) -> &GripperConfig {
        &self.cfg
    }

    /// Current jaw opening in m.
    pub fn width_m(&self) -> f64 {
        match self.jaws {
            Jaws::Moving { width_m, .. } | Jaws::Holding { width_m, .. } => width_m,
        }
    }

    /// Current grip force in N (0 unless holding).
    pub fn force_n(&self) -> f64 {
        match self.jaws {
            Jaws::Holding { force_n, .. } => force_n,
            Jaws::Moving { .. } => 0.0,
        }
    }

    /// Whether the jaws are still moving.
    pub fn is_moving(&self) -> bool {
        matches!(self.jaws, Jaws::Moving { width_m, target_m, .. } if width_m != target_m)
    }

    /// What a gripper driver reports (`msg::GripperState::status`): moving, opened, holding an
    /// object, or closed on nothing.
    pub fn status(&self) -> u32 {
        match self.jaws {
            Jaws::Holding { .. } => msg::GripperState::HOLDING,
            Jaws::Moving {
                width_m, target_m, ..
            } if width_m == target_m => {
                if target_m <= 0.0 {
                    msg::GripperState::EMPTY
                } else {
                    msg::GripperState::OPENED
                }
            }
            Jaws::Moving { .. } => msg::GripperState::MOVING,
        }
    }

    /// Applies a command; its effect unfolds over the following `step` calls.
    pub fn command(&mut self, cmd: GripperCommand) {
        let width_m = self.width_m();
        match cmd {
            GripperCommand::Close { force_n } => {
                let force_n = force_n.clamp(self.cfg.min_force_n, self.cfg.max_force_n);
                self.open_requested = false;
                self.jaws = match self.jaws {
                    // Already holding: only the force changes.
                    Jaws::Holding { object, .. } => Jaws::Holding {
                        width_m,
                        force_n,
                        object,
                    },
                    // Already closing (a repeated command): keep the stroke's start and state.
                    Jaws::Moving { target_m, .. } if target_m == 0.0 => Jaws::Moving {
                        width_m,
                        target_m,
                        force_n,
                    },
                    Jaws::Moving { .. } => {
                        self.miss_reported = false;
                        self.closing_from_m = width_m;
                        Jaws::Moving {
                            width_m,
                            target_m: 0.0,
                            force_n,
                        }
                    }
                };
            }
            GripperCommand::Open => match self.jaws {
                // The release is judged in the next step, which knows the TCP pose.
                Jaws::Holding { .. } => self.open_requested = true,
                Jaws::Moving { .. } => {
                    self.jaws = Jaws::Moving {
                        width_m,
                        target_m: self.cfg.stroke_m,
                        force_n: 0.0,
                    }
                }
            },
        }
    }

    /// The held object, if any.
    pub fn payload(&self, scene: &Scene) -> Option<Payload> {
        let Jaws::Holding { object, .. } = self.jaws else {
            return None;
        };
        let o = scene.objects.get(object)?;
        let ObjectState::Held { tcp_t_object, .. } = &o.state else {
            return None;
        };
        Some(Payload {
            object,
            mass_kg: o.spec.mass_kg,
            com_in_tcp_m: tcp_t_object.translation.vector,
        })
    }

    /// TCP velocity in m/s estimated from the last two steps.
    pub fn tcp_velocity_mps(&self) -> Vector3<f64> {
        self.tcp_velocity_mps
    }

    /// The grasp test of object `i` for the TCP at `tcp` moving at the current TCP velocity.
    pub fn check_grasp(
        &self,
        scene: &Scene,
        i: usize,
        t_s: f64,
        tcp: &Isometry3<f64>,
    ) -> Option<GraspCheck> {
        let object = scene.object_pose(i, t_s)?;
        let grasp = scene.grasp_pose(i, t_s)?;
        let v_obj = scene.object_velocity(i, t_s)?;
        let r = grasp.translation.vector - object.translation.vector;
        let v_rel = self.tcp_velocity_mps - v_obj.point_velocity(&r);
        let down = (tcp.rotation * Vector3::z()).dot(&-Vector3::z());
        let d = tcp.translation.vector - grasp.translation.vector;
        let local = grasp.rotation.inverse() * d;
        let spec = &scene.objects.get(i)?.spec.grasp;
        let width = spec.width_m;
        Some(GraspCheck {
            position_error_m: d.norm(),
            offset_in_grasp_m: [local.x, local.y, local.z],
            closing_allowance_m: (0.5 * (self.closing_from_m - width) - self.cfg.closing_margin_m)
                .max(0.0),
            across_allowance_m: self.cfg.across_jaw_tolerance_m + spec.handle_half_length_m,
            yaw_error_rad: symmetric_yaw_error(tcp, &grasp),
            tilt_rad: down.clamp(-1.0, 1.0).acos(),
            relative_speed_mps: v_rel.norm(),
        })
    }

    /// Grip force in N that carries `mass_kg` with the safety factor: `k m g / (2 μ)`.
    pub fn required_force_n(&self, mass_kg: f64) -> f64 {
        self.cfg.hold_safety_factor * mass_kg * G_MPS2 / (2.0 * self.cfg.friction)
    }

    fn judge(&self, c: &GraspCheck) -> Option<MissReason> {
        let [ex, ey, ez] = c.offset_in_grasp_m;
        if ex.abs() > c.across_allowance_m
            || ey.abs() > c.closing_allowance_m
            || ez.abs() > self.cfg.height_tolerance_m
        {
            Some(MissReason::Position)
        } else if c.yaw_error_rad.abs() > self.cfg.yaw_tolerance_rad {
            Some(MissReason::Yaw)
        } else if c.tilt_rad > self.cfg.tilt_tolerance_rad {
            Some(MissReason::Tilt)
        } else if c.relative_speed_mps > self.cfg.relative_speed_tolerance_mps {
            Some(MissReason::RelativeSpeed)
        } else {
            None
        }
    }

    /// Advances the jaws to scene time `t_s` (s) with the TCP at `tcp` (base frame), moves a
    /// held object with the TCP, and resolves contact and release. Returns what happened in this
    /// step, if anything.
    pub fn step(
        &mut self,
        t_s: f64,
        tcp: &Isometry3<f64>,
        scene: &mut Scene,
    ) -> Option<GripperEvent> {
        let mut dt = 0.0;
        let mut yaw_rate = 0.0;
        if let Some((t0, p0)) = self.last {
            dt = t_s - t0;
            if dt > 0.0 {
                self.tcp_velocity_mps = (tcp.translation.vector - p0.translation.vector) / dt;
                yaw_rate = wrap_pi(yaw_of(tcp) - yaw_of(&p0)) / dt;
            }
        }
        self.last = Some((t_s, *tcp));
        let dt = dt.max(0.0);
        let kind = match self.jaws {
            Jaws::Holding { object, .. } if self.open_requested => self.open_on(object, tcp, scene),
            Jaws::Holding {
                object, force_n, ..
            } => self.hold(object, force_n, tcp, yaw_rate, scene),
            Jaws::Moving {
                width_m,
                target_m,
                force_n,
            } => self.move_jaws([width_m, target_m, force_n], dt, t_s, tcp, yaw_rate, scene),
        };
        kind.map(|kind| GripperEvent { t_s, kind })
    }

    /// Opening while holding: the object is released, placed or dropped.
    fn open_on(
        &mut self,
        object: usize,
        tcp: &Isometry3<f64>,
        scene: &mut Scene,
    ) -> Option<GripperEventKind> {
        self.open_requested = false;
        self.jaws = Jaws::Moving {
            width_m: self.width_m(),
            target_m: self.cfg.stroke_m,
            force_n: 0.0,
        };
        let check = release(scene, object, tcp)?;
        if check.placed {
            Some(GripperEventKind::Placed {
                object,
                error_m: check.horizontal_error_m,
            })
        } else {
            Some(GripperEventKind::Dropped {
                object,
                error_m: check.horizontal_error_m,
                drop_height_m: check.drop_height_m,
            })
        }
    }

    /// Holding: the object follows the TCP unless the force no longer carries its weight.
    fn hold(
        &mut self,
        object: usize,
        force_n: f64,
        tcp: &Isometry3<f64>,
        yaw_rate: f64,
        scene: &mut Scene,
    ) -> Option<GripperEventKind> {
        // The force may have been lowered below what carries the weight.
        let mass = scene.objects.get(object).map_or(0.0, |o| o.spec.mass_kg);
        let required_n = self.required_force_n(mass);
        if force_n < required_n {
            release(scene, object, tcp)?;
            self.miss_reported = true;
            self.jaws = Jaws::Moving {
                width_m: self.width_m(),
                target_m: 0.0,
                force_n,
            };
            return Some(GripperEventKind::Slipped {
                object,
                force_n,
                required_n,
            });
        }
        let v = self.tcp_velocity_mps;
        if let Some(ObjectState::Held {
            tcp_t_object,
            pose,
            velocity,
        }) = scene.objects.get_mut(object).map(|o| &mut o.state)
        {
            *pose = tcp * *tcp_t_object;
            *velocity = ObjectVelocity {
                linear_mps: v,
                yaw_rate_rad_s: yaw_rate,
            };
        }
        None
    }

    /// Moving jaws (`[width, target, force]`): travel for `dt`, and while closing, contact with
    /// the nearest free object whose grasp width they pass.
    fn move_jaws(
        &mut self,
        [width_m, target_m, force_n]: [f64; 3],
        dt: f64,
        t_s: f64,
        tcp: &Isometry3<f64>,
        yaw_rate: f64,
        scene: &mut Scene,
    ) -> Option<GripperEventKind> {
        let closing = target_m < width_m;
        let time = if closing {
            self.cfg.close_time_s
        } else {
            self.cfg.open_time_s
        };
        let travel = self.cfg.stroke_m / time * dt;
        let new_w = if closing {
            (width_m - travel).max(target_m)
        } else {
            (width_m + travel).min(target_m)
        };
        self.jaws = Jaws::Moving {
            width_m: new_w,
            target_m,
            force_n,
        };
        if !closing || self.miss_reported {
            return None;
        }
        if let Some(i) = self.contact(scene, width_m, new_w, t_s, tcp) {
            return self.close_on(i, force_n, t_s, tcp, yaw_rate, scene);
        }
        if new_w <= 0.0 {
            self.miss_reported = true;
            return Some(GripperEventKind::Missed {
                object: None,
                reason: MissReason::NothingBetweenJaws,
                check: None,
            });
        }
        None
    }

    /// The free object nearest the TCP whose grasp width the jaws pass in this step (from
    /// `width_m` to `new_w`).
    fn contact(
        &self,
        scene: &Scene,
        width_m: f64,
        new_w: f64,
        t_s: f64,
        tcp: &Isometry3<f64>,
    ) -> Option<usize> {
        let tcp_p = tcp.translation.vector;
        scene
            .objects
            .iter()
            .enumerate()
            .filter(|(_, o)| o.state == ObjectState::Free)
            .filter(|(_, o)| width_m >= o.spec.grasp.width_m && new_w < o.spec.grasp.width_m)
            .filter_map(|(i, _)| {
                let g = scene.grasp_pose(i, t_s)?;
                Some((i, (g.translation.vector - tcp_p).norm()))
            })
            .filter(|(_, d)| *d <= self.cfg.capture_radius_m)
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(i, _)| i)
    }

    /// The jaws touch object `i`: judged, then grasped, missed or slipped.
    fn close_on(
        &mut self,
        i: usize,
        force_n: f64,
        t_s: f64,
        tcp: &Isometry3<f64>,
        yaw_rate: f64,
        scene: &mut Scene,
    ) -> Option<GripperEventKind> {
        let check = self.check_grasp(scene, i, t_s, tcp)?;
        if let Some(reason) = self.judge(&check) {
            self.miss_reported = true;
            return Some(GripperEventKind::Missed {
                object: Some(i),
                reason,
                check: Some(check),
            });
        }
        let o = scene.objects.get(i)?;
        let required_n = self.required_force_n(o.spec.mass_kg);
        if force_n < required_n {
            self.miss_reported = true;
            return Some(GripperEventKind::Slipped {
                object: i,
                force_n,
                required_n,
            });
        }
        let width_m = o.spec.grasp.width_m;
        let object_pose = scene.object_pose(i, t_s)?;
        if let Some(o) = scene.objects.get_mut(i) {
            o.state = ObjectState::Held {
                tcp_t_object: tcp.inverse() * object_pose,
                pose: object_pose,
                velocity: ObjectVelocity {
                    linear_mps: self.tcp_velocity_mps,
                    yaw_rate_rad_s: yaw_rate,
                },
            };
        }
        self.jaws = Jaws::Holding {
            width_m,
            force_n,
            object: i,
        };
        Some(GripperEventKind::Grasped { object: i, check })
    }
}

/// Lets go of a held object at the TCP pose `tcp`: it comes to rest in the place box if the place
/// test passes, else on the table below. Returns the place test, `None` if it was not held.
fn release(scene: &mut Scene, object: usize, tcp: &Isometry3<f64>) -> Option<PlaceCheck> {
    let o = scene.objects.get(object)?;
    let spec = o.spec;
    let ObjectState::Held { tcp_t_object, .. } = o.state else {
        return None;
    };
    let pose = tcp * tcp_t_object;
    let check = scene.check_place(spec, &pose);
    let rest = scene.rest_pose(spec, &pose, check.placed);
    if let Some(o) = scene.objects.get_mut(object) {
        o.state = ObjectState::Resting {
            pose: rest,
            placed: check.placed,
        };
    }
    Some(check)
}
