//! The vision stand-in's generator: what the seed's OWLv2 + FoundationPose pipeline would publish.
//!
//! Follows the seed (§IV-A/B and §V-A, Table I): a language query is grounded by OWLv2 within
//! 0.18–0.57 s depending on the GPU ("within 0.5 s"), then the online FoundationPose tracker
//! reports 6D poses at about 30 Hz (33 ms per frame on an RTX 4090); against OptiTrack the
//! largest position error was about 0.02 m and the largest orientation error 0.15 rad while the
//! object was moved by hand, much lower at rest; OWLv2 found the object in 46 of 50 trials.
//!
//! # Model (every figure in [`VisionConfig`])
//! * [`VisionSim::query`] answers a known phrase of an object in the scene, and never an unknown
//!   phrase. Once per trial (per `VisionSim`) a seeded draw decides whether the detector fails
//!   for the whole trial (`detection_failure_probability`), and how ([`DetectionFailure`]):
//!   * a **segmentation error** (share `segmentation_error_share`): OWLv2's box, and so the
//!     binary mask FoundationPose starts from, covers the wrong region; the tracker then
//!     follows the object with a pose that is off by `segmentation_offset_m` (uniform, in a
//!     random horizontal direction of the object's frame) and `segmentation_yaw_rad` (uniform,
//!     ±), for the whole trial. The planner replans towards it and the grasp misses unless the
//!     offset happens to fall within the gripper's tolerance. This is the seed's failure: "eight
//!     failures, primarily due to segmentation errors from OWLv2", while it "demonstrated the
//!     capability to replan in all 50 trials";
//!   * a **miss** (the rest): the detector never finds the object; nothing is ever published.
//! * The first pose is published `first_detection_s` (uniform in the range) after the query.
//!   From then on frames are captured every `1/rate_hz` (± `rate_jitter_s`) and each is
//!   published `latency_s` (± `latency_jitter_s`) after its capture, in capture order.
//! * The error is a first-order Gauss–Markov process (correlation time `noise_correlation_s`,
//!   like a tracker's slowly wandering bias) whose standard deviation grows linearly with the
//!   object's speed from the `*_static` to the `*_moving` level (reached at
//!   `moving_speed_mps`); its norm is clipped to `position_max_m` / `rotation_max_rad`, the
//!   seed's largest errors.
//! * Dropouts: with `dropout_probability` per frame a burst of `dropout_frames` (uniform)
//!   frames is lost. Outliers: with `outlier_probability` per frame the pose jumps by
//!   `outlier_distance_m` (uniform, random direction) and a large rotation; these are flagged in
//!   [`PoseObservation::outlier`] for evaluation only (the wire carries no such flag).
//!
//! `poll` is a pure generator: given the same seed (drawn from its own ChaCha stream,
//! [`VISION_STREAM`]), configuration and query times it yields bit-identical observations of a
//! free object however often it is polled; the poll times only decide when each one is handed
//! out. (A held object is seen where the gripper last put it, so there the poll rate matters.)

use std::collections::VecDeque;

use nalgebra::{Isometry3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::world::config_check::{
    check_non_negative, check_positive, check_probability, check_range, invalid, ConfigError,
};
use crate::world::scene::{ObjectKind, Scene};

/// Vision stand-in parameters (`[vision]` in `config/scene.toml`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VisionConfig {
    /// Delay in s from the query to the first published pose, `[min, max]` (uniform). Seed
    /// Table I: OWLv2 0.18 s (RTX 4090) to 0.57 s (RTX 3080).
    pub first_detection_s: [f64; 2],
    /// Pose rate in Hz after the first detection (seed: about 30 Hz).
    pub rate_hz: f64,
    /// Uniform jitter in s (±) of each frame period.
    pub rate_jitter_s: f64,
    /// Capture-to-publish latency in s (seed: 0.033 s per frame on an RTX 4090).
    pub latency_s: f64,
    /// Uniform jitter in s (±) of the latency.
    pub latency_jitter_s: f64,
    /// Standard deviation in m per axis of the position error of an object at rest.
    pub position_sigma_static_m: f64,
    /// Standard deviation in m per axis of the position error of a moving object.
    pub position_sigma_moving_m: f64,
    /// Largest position error norm in m outside outliers (seed: about 0.02 m).
    pub position_max_m: f64,
    /// Standard deviation in rad per axis of the orientation error at rest.
    pub rotation_sigma_static_rad: f64,
    /// Standard deviation in rad per axis of the orientation error in motion.
    pub rotation_sigma_moving_rad: f64,
    /// Largest orientation error in rad outside outliers (seed: 0.15 rad in roll).
    pub rotation_max_rad: f64,
    /// Object speed in m/s at which the error reaches its "moving" level.
    pub moving_speed_mps: f64,
    /// Correlation time in s of the error process.
    pub noise_correlation_s: f64,
    /// Probability per frame that a dropout burst starts.
    pub dropout_probability: f64,
    /// Length of a dropout burst in frames, `[min, max]` (uniform).
    pub dropout_frames: [u32; 2],
    /// Probability per frame of an outlier.
    pub outlier_probability: f64,
    /// Size of an outlier's position jump in m, `[min, max]` (uniform).
    pub outlier_distance_m: [f64; 2],
    /// Probability per trial that the detector fails on the object (seed: OWLv2 found it in 46
    /// of 50, i.e. 0.08; the default is lower, see `config/scene.toml`).
    pub detection_failure_probability: f64,
    /// Share of those failures that are segmentation errors (a wrong pose for the whole trial);
    /// the rest are misses (no pose at all). Seed: "primarily due to segmentation errors".
    pub segmentation_error_share: f64,
    /// Size of a segmentation error's position offset in m, `[min, max]` (uniform), horizontal
    /// in the object's frame.
    pub segmentation_offset_m: [f64; 2],
    /// Largest yaw offset in rad of a segmentation error (uniform in ±).
    pub segmentation_yaw_rad: f64,
}

impl Default for VisionConfig {
    fn default() -> Self {
        Self {
            first_detection_s: [0.2, 0.6],
            rate_hz: 30.0,
            rate_jitter_s: 0.003,
            latency_s: 0.033,
            latency_jitter_s: 0.005,
            position_sigma_static_m: 0.002,
            position_sigma_moving_m: 0.006,
            position_max_m: 0.02,
            rotation_sigma_static_rad: 0.01,
            rotation_sigma_moving_rad: 0.05,
            rotation_max_rad: 0.15,
            moving_speed_mps: 0.05,
            noise_correlation_s: 0.1,
            dropout_probability: 0.01,
            dropout_frames: [1, 10],
            outlier_probability: 0.005,
            outlier_distance_m: [0.05, 0.30],
            detection_failure_probability: 0.02,
            segmentation_error_share: 1.0,
            segmentation_offset_m: [0.03, 0.08],
            segmentation_yaw_rad: 0.3,
        }
    }
}

impl VisionConfig {
    /// Checks every field's range.
    pub fn validate(&self) -> Result<(), ConfigError> {
        check_range("vision.first_detection_s", self.first_detection_s)?;
        check_non_negative("vision.first_detection_s[0]", self.first_detection_s[0])?;
        check_positive("vision.rate_hz", self.rate_hz)?;
        check_non_negative("vision.rate_jitter_s", self.rate_jitter_s)?;
        if self.rate_jitter_s >= 0.5 / self.rate_hz {
            return Err(invalid(
                "vision.rate_jitter_s",
                "must be below half the frame period",
            ));
        }
        check_non_negative("vision.latency_s", self.latency_s)?;
        check_non_negative("vision.latency_jitter_s", self.latency_jitter_s)?;
        if self.latency_jitter_s > self.latency_s {
            return Err(invalid(
                "vision.latency_jitter_s",
                "must not exceed vision.latency_s",
            ));
        }
        check_non_negative(
            "vision.position_sigma_static_m",
            self.position_sigma_static_m,
        )?;
        check_non_negative(
            "vision.position_sigma_moving_m",
            self.position_sigma_moving_m,
        )?;
        check_non_negative("vision.position_max_m", self.position_max_m)?;
        check_non_negative(
            "vision.rotation_sigma_static_rad",
            self.rotation_sigma_static_rad,
        )?;
        check_non_negative(
            "vision.rotation_sigma_moving_rad",
            self.rotation_sigma_moving_rad,
        )?;
        check_non_negative("vision.rotation_max_rad", self.rotation_max_rad)?;
        check_positive("vision.moving_speed_mps", self.moving_speed_mps)?;
        check_positive("vision.noise_correlation_s", self.noise_correlation_s)?;
        check_probability("vision.dropout_probability", self.dropout_probability)?;
        let [lo, hi] = self.dropout_frames;
        if lo == 0 || lo > hi {
            return Err(invalid(
                "vision.dropout_frames",
                format!(
                    "must be [min, max] with 1 <= min <= max, got {:?}",
                    self.dropout_frames
                ),
            ));
        }
        check_probability("vision.outlier_probability", self.outlier_probability)?;
        check_range("vision.outlier_distance_m", self.outlier_distance_m)?;
        check_non_negative("vision.outlier_distance_m[0]", self.outlier_distance_m[0])?;
        check_probability(
            "vision.detection_failure_probability",
            self.detection_failure_probability,
        )?;
        check_probability(
            "vision.segmentation_error_share",
            self.segmentation_error_share,
        )?;
        check_range("vision.segmentation_offset_m", self.segmentation_offset_m)?;
        check_non_negative(
            "vision.segmentation_offset_m[0]",
            self.segmentation_offset_m[0],
        )?;
        check_non_negative("vision.segmentation_yaw_rad", self.segmentation_yaw_rad)
    }
}

/// ChaCha stream of the vision stand-in (the scene's motions use stream 0).
pub const VISION_STREAM: u64 = 1;

/// How a query was answered.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum QueryOutcome {
    /// The phrase names a known object in view: poses follow from `first_pose_at_s`.
    Tracking {
        /// Scene index of the object.
        object: usize,
        /// Scene time in s at which the first pose is published.
        first_pose_at_s: f64,
    },
    /// The phrase is not one the detector knows: no answer.
    UnknownPhrase,
    /// A known object, but not in the scene: no answer.
    NotInView,
    /// The detector misses the object this trial (seeded): no answer.
    NotDetected,
}

/// How the detector fails in a trial (drawn once per [`VisionSim`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum DetectionFailure {
    /// The object is never found: no pose is published.
    Missed,
    /// The mask covers the wrong region: every pose is the true one moved by this offset.
    SegmentationError {
        /// Position offset in m, in the object's frame (horizontal).
        offset_m: Vector3<f64>,
        /// Yaw offset in rad about the object's z axis.
        yaw_rad: f64,
    },
}

/// One line for reports: "detector missed the object", "segmentation error, pose 67 mm and
/// 0.14 rad off".
impl std::fmt::Display for DetectionFailure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Missed => f.write_str("detector missed the object"),
            Self::SegmentationError { offset_m, yaw_rad } => write!(
                f,
                "segmentation error, pose {:.0} mm and {:.2} rad off",
                offset_m.norm() * 1e3,
                yaw_rad
            ),
        }
    }
}

/// One published 6D pose.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseObservation {
    /// The object phrase it answers (the query's label).
    pub label: String,
    /// Id of the query it answers.
    pub query_id: u64,
    /// Scene time in s at which the image was captured.
    pub capture_time_s: f64,
    /// Scene time in s at which the pose is published.
    pub publish_time_s: f64,
    /// Object position in m, base frame.
    pub position_m: Vector3<f64>,
    /// Object orientation, base frame.
    pub orientation: UnitQuaternion<f64>,
    /// Detector confidence in `[0, 1]`.
    pub confidence: f32,
    /// Evaluation only: whether this frame is a deliberate outlier.
    pub outlier: bool,
    /// Evaluation only: the true pose at capture time.
    pub truth: Isometry3<f64>,
}

#[derive(Debug, Clone, PartialEq)]
struct Track {
    object: usize,
    label: String,
    query_id: u64,
    next_capture_s: f64,
    dropout_left: u32,
    pos_err: Vector3<f64>,
    rot_err: Vector3<f64>,
    last_publish_s: f64,
}

/// The vision stand-in for one trial.
#[derive(Debug, Clone)]
pub struct VisionSim {
    cfg: VisionConfig,
    rng: ChaCha8Rng,
    failure: Option<DetectionFailure>,
    track: Option<Track>,
    pending: VecDeque<PoseObservation>,
}

fn gauss3(rng: &mut ChaCha8Rng) -> Vector3<f64> {
    Vector3::new(
        StandardNormal.sample(rng),
        StandardNormal.sample(rng),
        StandardNormal.sample(rng),
    )
}

fn clip_norm(v: Vector3<f64>, max: f64) -> Vector3<f64> {
    let n = v.norm();
    if n > max && n > 0.0 {
        v * (max / n)
    } else {
        v
    }
}

fn uniform(rng: &mut ChaCha8Rng, [lo, hi]: [f64; 2]) -> f64 {
    if hi > lo {
        rng.random_range(lo..=hi)
    } else {
        lo
    }
}

impl VisionSim {
    /// A stand-in for one trial; the per-trial detection failure is drawn here. The trial's seed
    /// may be the scene's: the stand-in draws from its own stream ([`VISION_STREAM`]).
    pub fn new(cfg: VisionConfig, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        // Its own ChaCha stream: the same trial seed drives the scene (stream 0) without the two
        // sharing random numbers.
        rng.set_stream(VISION_STREAM);
        // One draw decides whether and how; the kind's figures are drawn only in a failing
        // trial, so the other trials' streams do not depend on them.
        let u = rng.random::<f64>();
        let p = cfg.detection_failure_probability;
        let failure = if u < p * cfg.segmentation_error_share {
            let r = uniform(&mut rng, cfg.segmentation_offset_m);
            let phi = rng.random_range(0.0..std::f64::consts::TAU);
            let yaw = uniform(
                &mut rng,
                [-cfg.segmentation_yaw_rad, cfg.segmentation_yaw_rad],
            );
            Some(DetectionFailure::SegmentationError {
                offset_m: Vector3::new(r * phi.cos(), r * phi.sin(), 0.0),
                yaw_rad: yaw,
            })
        } else if u < p {
            Some(DetectionFailure::Missed)
        } else {
            None
        };
        Self {
            cfg,
            rng,
            failure,
            track: None,
            pending: VecDeque::new(),
        }
    }

    /// Whether and how the detector fails in this trial (drawn from the seed).
    pub fn detection_failure(&self) -> Option<DetectionFailure> {
        self.failure
    }

    /// Its configuration.
    pub fn config(&self) -> &VisionConfig {
        &self.cfg
    }

    /// The object currently tracked (scene index), if any.
    pub fn tracked_object(&self) -> Option<usize> {
        self.track.as_ref().map(|t| t.object)
    }

    /// Asks for `phrase` at scene time `now_s` (s). A new query replaces the previous one and
    /// discards its unpublished frames.
    pub fn query(
        &mut self,
        now_s: f64,
        phrase: &str,
        query_id: u64,
        scene: &Scene,
    ) -> QueryOutcome {
        self.track = None;
        self.pending.clear();
        let Some(kind) = ObjectKind::from_phrase(phrase) else {
            return QueryOutcome::UnknownPhrase;
        };
        let Some(object) = scene.find(phrase) else {
            return QueryOutcome::NotInView;
        };
        if self.failure == Some(DetectionFailure::Missed) {
            return QueryOutcome::NotDetected;
        }
        let delay = uniform(&mut self.rng, self.cfg.first_detection_s);
        let first_pose_at_s = now_s + delay;
        self.track = Some(Track {
            object,
            label: kind.phrase().to_string(),
            query_id,
            // The first frame is captured one latency before it is published.
            next_capture_s: (first_pose_at_s - self.cfg.latency_s).max(now_s),
            dropout_left: 0,
            pos_err: Vector3::zeros(),
            rot_err: Vector3::zeros(),
            last_publish_s: first_pose_at_s,
        });
        QueryOutcome::Tracking {
            object,
            first_pose_at_s,
        }
    }

    /// Stops tracking (e.g. the planner cancelled the task).
    pub fn cancel(&mut self) {
        self.track = None;
        self.pending.clear();
    }

    /// Captures every frame due by `now_s` (s) and returns the oldest observation whose publish
    /// time has come; call in a loop until `None`. The true pose comes from `scene` at the
    /// capture time (a held object: its last pose).
    pub fn poll(&mut self, now_s: f64, scene: &Scene) -> Option<PoseObservation> {
        self.capture_until(now_s, scene);
        if self.pending.front()?.publish_time_s <= now_s {
            self.pending.pop_front()
        } else {
            None
        }
    }

    fn capture_until(&mut self, now_s: f64, scene: &Scene) {
        let cfg = self.cfg;
        let Some(track) = self.track.as_mut() else {
            return;
        };
        let wrong_region = match self.failure {
            Some(DetectionFailure::SegmentationError { offset_m, yaw_rad }) => {
                Isometry3::new(offset_m, Vector3::z() * yaw_rad)
            }
            _ => Isometry3::identity(),
        };
        let rng = &mut self.rng;
        let period = 1.0 / cfg.rate_hz;
        while track.next_capture_s <= now_s {
            let c = track.next_capture_s;
            track.next_capture_s += period + uniform(rng, [-cfg.rate_jitter_s, cfg.rate_jitter_s]);
            let (Some(truth), Some(vel)) = (
                scene.object_pose(track.object, c),
                scene.object_velocity(track.object, c),
            ) else {
                continue;
            };
            // Error process (advanced every frame, dropped or not, so the stream stays aligned).
            let motion = (vel.linear_mps.norm() / cfg.moving_speed_mps).min(1.0);
            let sp = cfg.position_sigma_static_m
                + motion * (cfg.position_sigma_moving_m - cfg.position_sigma_static_m);
            let sr = cfg.rotation_sigma_static_rad
                + motion * (cfg.rotation_sigma_moving_rad - cfg.rotation_sigma_static_rad);
            let a = (-period / cfg.noise_correlation_s).exp();
            let b = (1.0 - a * a).sqrt();
            track.pos_err = clip_norm(a * track.pos_err + b * sp * gauss3(rng), cfg.position_max_m);
            track.rot_err = clip_norm(
                a * track.rot_err + b * sr * gauss3(rng),
                cfg.rotation_max_rad,
            );
            let latency =
                cfg.latency_s + uniform(rng, [-cfg.latency_jitter_s, cfg.latency_jitter_s]);
            let outlier = rng.random::<f64>() < cfg.outlier_probability;
            let jump_dir = gauss3(rng).try_normalize(1e-12).unwrap_or(Vector3::x());
            let jump = uniform(rng, cfg.outlier_distance_m);
            let jump_rot = gauss3(rng).try_normalize(1e-12).unwrap_or(Vector3::z())
                * rng.random_range(0.3..1.5);
            let confidence_draw: f64 = rng.random_range(0.0..1.0);
            if track.dropout_left > 0 {
                track.dropout_left -= 1;
                continue;
            }
            if rng.random::<f64>() < cfg.dropout_probability {
                let [lo, hi] = cfg.dropout_frames;
                track.dropout_left = rng.random_range(lo..=hi).saturating_sub(1);
                continue;
            }
            let (dp, dr) = if outlier {
                (track.pos_err + jump * jump_dir, jump_rot)
            } else {
                (track.pos_err, track.rot_err)
            };
            // What the tracker locked on to: the object itself, or the wrong region.
            let seen = truth * wrong_region;
            let publish = (c + latency).max(track.last_publish_s);
            track.last_publish_s = publish;
            // Confidence falls with the error, as a render-and-compare score would.
            let quality = 1.0 - (dp.norm() / (4.0 * cfg.position_max_m.max(1e-6))).min(1.0);
            let confidence = (0.5 + 0.45 * quality + 0.05 * confidence_draw).clamp(0.0, 1.0);
            self.pending.push_back(PoseObservation {
                label: track.label.clone(),
                query_id: track.query_id,
                capture_time_s: c,
                publish_time_s: publish,
                position_m: seen.translation.vector + dp,
                orientation: UnitQuaternion::from_scaled_axis(dr) * seen.rotation,
                confidence: confidence as f32,
                outlier,
                truth,
            });
        }
    }
}
