//! The world as a camera sees it, for a vision stand-in in another process: what the rig writes
//! down a pipe to it (the stand-in's stdin), one JSON line per feed period.
//!
//! The pipe plays the part of light between the scene and the camera, not of a network link:
//! the stand-in process builds the same [`Scene`] from the same seed and computes a free
//! object's motion itself at its exact capture times, as the in-process stand-in does; a line
//! carries what the rig alone knows, the state of every object the gripper has touched (held:
//! where the gripper put it; resting: where it lies), and the pose of every object at the feed
//! time for stand-ins that do not simulate the scene (the Python example). A network partition
//! between the vision host and the robot host does not cut this pipe, as it would not blind a
//! real camera.
//!
//! [`decode_line`] takes bytes from another process: typed errors, no panics; the reader counts
//! and drops a bad line.

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::world::scene::{ObjectState, ObjectVelocity, Scene};

/// Longest accepted line in bytes (a scene of a few objects needs well under 1 kB per object).
pub const MAX_LINE: usize = 16 * 1024;
/// Most objects a line may describe.
pub const MAX_OBJECTS: usize = 32;

/// One object in a [`TruthLine`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObjectTruth {
    /// Scene index.
    pub index: usize,
    /// The object's phrase ("orange drill").
    pub label: String,
    /// `free`, `held` or `resting`.
    pub state: String,
    /// Position in m, base frame, at the feed time.
    pub position_m: [f64; 3],
    /// Orientation as a unit quaternion `w x y z`.
    pub orientation_wxyz: [f64; 4],
    /// Linear velocity in m/s (base frame).
    pub velocity_mps: [f64; 3],
    /// Yaw rate about base z in rad/s.
    pub yaw_rate_rad_s: f64,
}

/// One line of the feed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TruthLine {
    /// Scene time in s of the line.
    pub t_s: f64,
    /// The same instant on this host's CLOCK_MONOTONIC, ns.
    pub monotonic_ns: u64,
    /// Every object of the scene.
    pub objects: Vec<ObjectTruth>,
}

/// Why a line of the feed was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TruthError {
    /// Longer than [`MAX_LINE`].
    #[error("truth line of {0} bytes is longer than {MAX_LINE}")]
    TooLong(usize),
    /// Not JSON of a [`TruthLine`].
    #[error("truth line is not valid: {0}")]
    Syntax(String),
    /// More than [`MAX_OBJECTS`] objects.
    #[error("truth line names {0} objects, more than {MAX_OBJECTS}")]
    TooManyObjects(usize),
    /// A NaN or infinite number, or a quaternion far from unit length.
    #[error("truth line: object {0} has a non-finite value or a non-unit quaternion")]
    BadPose(usize),
    /// A state other than free, held and resting.
    #[error("truth line: object {index} has unknown state {state:?}")]
    UnknownState {
        /// The object's index.
        index: usize,
        /// What the line said.
        state: String,
    },
    /// An index or label that does not match the stand-in's scene.
    #[error("truth line: object {0} is not the one in this scene")]
    WrongObject(usize),
}

impl ObjectTruth {
    /// The pose (base frame).
    pub fn pose(&self) -> Isometry3<f64> {
        let [w, x, y, z] = self.orientation_wxyz;
        let [px, py, pz] = self.position_m;
        Isometry3::from_parts(
            Translation3::new(px, py, pz),
            UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z)),
        )
    }

    /// The velocity.
    pub fn velocity(&self) -> ObjectVelocity {
        ObjectVelocity {
            linear_mps: Vector3::from(self.velocity_mps),
            yaw_rate_rad_s: self.yaw_rate_rad_s,
        }
    }

    fn check(&self) -> Result<(), TruthError> {
        let finite = self
            .position_m
            .iter()
            .chain(&self.orientation_wxyz)
            .chain(&self.velocity_mps)
            .chain(std::iter::once(&self.yaw_rate_rad_s))
            .all(|v| v.is_finite());
        let norm = self.orientation_wxyz.iter().map(|v| v * v).sum::<f64>();
        if !finite || (norm - 1.0).abs() > 1e-6 {
            return Err(TruthError::BadPose(self.index));
        }
        if !matches!(self.state.as_str(), "free" | "held" | "resting") {
            return Err(TruthError::UnknownState {
                index: self.index,
                state: self.state.clone(),
            });
        }
        Ok(())
    }
}

/// The line for `scene` at scene time `t_s` (`monotonic_ns` the same instant on the host).
pub fn line_of(scene: &Scene, t_s: f64, monotonic_ns: u64) -> TruthLine {
    let objects = scene
        .objects
        .iter()
        .enumerate()
        .filter_map(|(index, o)| {
            let pose = scene.object_pose(index, t_s)?;
            let vel = scene.object_velocity(index, t_s)?;
            let q = pose.rotation.quaternion();
            Some(ObjectTruth {
                index,
                label: o.spec.kind.phrase().to_string(),
                state: match o.state {
                    ObjectState::Free => "free",
                    ObjectState::Held { .. } => "held",
                    ObjectState::Resting { .. } => "resting",
                }
                .to_string(),
                position_m: pose.translation.vector.into(),
                orientation_wxyz: [q.w, q.i, q.j, q.k],
                velocity_mps: vel.linear_mps.into(),
                yaw_rate_rad_s: vel.yaw_rate_rad_s,
            })
        })
        .collect();
    TruthLine {
        t_s,
        monotonic_ns,
        objects,
    }
}

/// The line as one line of text (no newline).
pub fn encode_line(line: &TruthLine) -> String {
    serde_json::to_string(line).unwrap_or_default()
}

/// Parses and checks one line.
///
/// # Errors
/// A [`TruthError`] naming what is wrong.
pub fn decode_line(text: &str) -> Result<TruthLine, TruthError> {
    if text.len() > MAX_LINE {
        return Err(TruthError::TooLong(text.len()));
    }
    let line: TruthLine =
        serde_json::from_str(text).map_err(|e| TruthError::Syntax(e.to_string()))?;
    if line.objects.len() > MAX_OBJECTS {
        return Err(TruthError::TooManyObjects(line.objects.len()));
    }
    if !line.t_s.is_finite() {
        return Err(TruthError::Syntax("t_s is not finite".into()));
    }
    for o in &line.objects {
        o.check()?;
    }
    Ok(line)
}

/// Applies what the rig alone knows to the stand-in's own `scene`: objects the gripper holds
/// or has put down take the line's pose; a free object keeps its own (seeded) motion.
///
/// # Errors
/// [`TruthError::WrongObject`] when an index or label does not match `scene` (the stand-in was
/// started for another scene); nothing is changed then.
pub fn apply(scene: &mut Scene, line: &TruthLine) -> Result<(), TruthError> {
    for o in &line.objects {
        match scene.objects.get(o.index) {
            Some(s) if s.spec.kind.phrase() == o.label => {}
            _ => return Err(TruthError::WrongObject(o.index)),
        }
    }
    for o in &line.objects {
        let Some(obj) = scene.objects.get_mut(o.index) else {
            continue;
        };
        obj.state = match o.state.as_str() {
            "held" => ObjectState::Held {
                // Not used by the camera: the pose below is where the gripper put it.
                tcp_t_object: Isometry3::identity(),
                pose: o.pose(),
                velocity: o.velocity(),
            },
            "resting" => ObjectState::Resting {
                pose: o.pose(),
                placed: false,
            },
            _ => ObjectState::Free,
        };
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::scene::{MotionKind, ObjectKind};
    use crate::world::SceneFileConfig;

    fn scene() -> Scene {
        let cfg = SceneFileConfig::from_toml_str(include_str!("../../../../config/scene.toml"))
            .expect("shipped scene config");
        Scene::single(
            &cfg.scene,
            ObjectKind::OrangeDrill,
            MotionKind::Linear,
            None,
            3,
        )
    }

    #[test]
    fn a_line_round_trips_and_carries_a_held_pose_over() {
        let mut rig = scene();
        let pose = Isometry3::translation(0.5, 0.1, 0.3);
        rig.objects[0].state = ObjectState::Held {
            tcp_t_object: Isometry3::identity(),
            pose,
            velocity: ObjectVelocity::ZERO,
        };
        let text = encode_line(&line_of(&rig, 2.0, 42));
        let line = decode_line(&text).expect("valid");
        assert_eq!(line.monotonic_ns, 42);
        let mut standin = scene();
        apply(&mut standin, &line).expect("same scene");
        let seen = standin.object_pose(0, 5.0).expect("object");
        assert!((seen.translation.vector - pose.translation.vector).norm() < 1e-12);
        // A free object keeps its own motion at any time.
        let free = scene();
        let line = line_of(&free, 1.0, 0);
        apply(&mut standin, &line).expect("same scene");
        assert_eq!(standin.object_pose(0, 7.0), free.object_pose(0, 7.0));
    }

    #[test]
    fn bad_lines_are_typed_errors() {
        let good = encode_line(&line_of(&scene(), 1.0, 0));
        assert!(matches!(decode_line("{"), Err(TruthError::Syntax(_))));
        assert!(matches!(
            decode_line(&"x".repeat(MAX_LINE + 1)),
            Err(TruthError::TooLong(_))
        ));
        let nan = good.replacen("\"yaw_rate_rad_s\":", "\"yaw_rate_rad_s\":1e999,\"x\":", 1);
        assert!(decode_line(&nan).is_err());
        let state = good.replace("\"free\"", "\"flying\"");
        assert!(matches!(
            decode_line(&state),
            Err(TruthError::UnknownState { .. })
        ));
        let other = good.replace("orange drill", "blue mug");
        let line = decode_line(&other).expect("well formed");
        assert_eq!(apply(&mut scene(), &line), Err(TruthError::WrongObject(0)));
        // Truncated at every byte: an error, never a panic.
        for n in 0..good.len() {
            if let Some(prefix) = good.get(..n) {
                assert!(decode_line(prefix).is_err());
            }
        }
    }
}
