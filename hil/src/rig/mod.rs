//! The hardware-in-the-loop rig: one grasp-and-place trial with the real `lbr-controller` and
//! `lbr-planner run` processes against the in-process mock robot, world, gripper and camera
//! (`lbr-hil run`).
//!
//! One trial ([`run_trial`], phases in [`trial`]):
//! 1. writes the run's own `controller.toml` / `planner.toml` into the report folder (the
//!    shipped files with the run's iceoryx2 prefix, and the planner's place set to the scene's
//!    place box), so every run is reproducible from its folder;
//! 2. starts the [`MockRobot`] on loopback (free ports), then the controller (pointed at the
//!    mock, `--rt try`) and the planner, their output captured to `<name>.{stdout,stderr}.log`;
//! 3. waits for MONITORING_READY, starts the FRI overlay, waits for COMMANDING_ACTIVE and for
//!    the first `controller/state` and `planner/status`;
//! 4. starts scene time and the vision stand-in, sends "Please grasp the <object>" on
//!    `planner/command`, and runs the world loop every [`WORLD_PERIOD`]: TCP pose = FK of the
//!    mock's measured q times the planner's TCP offset, gripper commands from the planner, the
//!    gripper's grasp/place physics, the grasped object's mass onto the simulated robot, and the
//!    trace for the report;
//! 5. ends on planner Done/Failed, a safety stop, an FRI session loss, a child exiting, the
//!    timeout or an external stop request, stops the children (SIGTERM, wait, SIGKILL), and
//!    writes the report folder.
//!
//! Success is judged by the world, not by the planner: grasped and placed are the gripper's
//! events, and a trial with a safety stop or a session loss is a failure even if the object
//! ended in the box.

pub mod bus;
pub mod children;
pub mod controller_exit;
pub mod error;
pub mod hook;
pub mod host;
pub mod hub;
pub mod paths;
pub mod report;
pub mod run_configs;
pub mod spec;
pub mod torque;
pub mod trial;
pub mod world_loop;
pub mod zenoh_vision;

pub use self::error::RigError;
pub use self::hook::{HookCtx, HookError, NoHook, RigSetup, TrialHook};
pub use self::paths::RigPaths;
pub use self::run_configs::{ipc_prefix, run_grasp_height_m, run_place_m};
pub use self::spec::{Clock, TrialResult, TrialSpec};
pub use self::torque::TorqueFigures;
pub use self::trial::{run_trial, run_trial_with};
pub use self::world_loop::WORLD_PERIOD;
pub use self::zenoh_vision::{VisionTransport, ZenohVisionSpec};

#[cfg(test)]
mod tests {
    use std::path::{Path, PathBuf};
    use std::time::Duration;

    use nalgebra::Vector3;

    use super::children::{ChildProc, StopOutcome};
    use super::run_configs::{floats, read_table, write_run_configs};
    use super::*;
    use crate::world::scene::ObjectKind;
    use crate::world::SceneFileConfig;

    fn temp_dir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("lbrhil-rig-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).expect("temp dir");
        d
    }

    #[test]
    fn prefixes_are_valid_service_names_and_unique_per_run() {
        let p = ipc_prefix("orange drill/linear s1 ÄÖ");
        assert!(p.len() <= 64);
        assert!(p
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c)));
        assert!(p.contains(&std::process::id().to_string()));
        assert_ne!(ipc_prefix("a"), ipc_prefix("b"));
        let long = ipc_prefix(&"x".repeat(200));
        assert!(long.len() <= 64 && !long.ends_with('-'));
    }

    #[test]
    fn run_configs_carry_prefix_place_grasp_height_and_tcp() {
        let cfg = temp_dir("cfg");
        let out = temp_dir("out");
        std::fs::write(
            cfg.join("planner.toml"),
            "prefix = \"lbrgrasp\"\ndefault_place = \"box\"\n[task]\nretarget_position_m = 0.02\n\
             [tcp]\nposition = [0.0, 0.01, 0.2]\nyaw = 0.5\n\
             [places.box]\nposition = [0.3, -0.4, 0.1]\nyaw = 0.0\n",
        )
        .expect("write");
        std::fs::write(cfg.join("controller.toml"), "[gains]\nzeta = 1.0\n").expect("write");
        let paths = RigPaths {
            bin_dir: cfg.clone(),
            config_dir: cfg.clone(),
        };
        let scene = SceneFileConfig::from_toml_str(include_str!("../../../config/scene.toml"))
            .expect("shipped scene config");
        let r = write_run_configs(&paths, &out, "lbrhil-1-x", &scene, ObjectKind::OrangeDrill)
            .expect("configs");
        let plan = read_table(&r.planner_toml).expect("planner.toml");
        assert_eq!(plan["prefix"].as_str(), Some("lbrhil-1-x"));
        let place = floats(Some(&plan["places"]["box"]["position"])).expect("place");
        let [cx, cy, cz] = scene.scene.place.center_m;
        assert_eq!(place[0], cx);
        assert_eq!(place[1], cy);
        assert!(place[2] > cz);
        assert_eq!(
            plan["task"]["grasp_height_m"].as_float(),
            Some(ObjectKind::OrangeDrill.spec().grasp.offset_m[2])
        );
        // Keys the rig does not own are kept.
        assert_eq!(plan["task"]["retarget_position_m"].as_float(), Some(0.02));
        assert_eq!(r.retarget_m, 0.02);
        let t = r.flange_t_tcp;
        assert!((t.translation.vector - Vector3::new(0.0, 0.01, 0.2)).norm() < 1e-12);
        assert!((t.rotation.angle() - 0.5).abs() < 1e-12);
        let ctrl = read_table(&r.controller_toml).expect("controller.toml");
        assert_eq!(ctrl["ipc"]["prefix"].as_str(), Some("lbrhil-1-x"));
        assert_eq!(ctrl["gains"]["zeta"].as_float(), Some(1.0));
        // A planner config without a default place is refused with a message.
        std::fs::write(cfg.join("planner.toml"), "prefix = \"x\"\n").expect("write");
        let e = write_run_configs(&paths, &out, "p", &scene, ObjectKind::Plier)
            .err()
            .expect("refused")
            .to_string();
        assert!(e.contains("default_place"), "{e}");
    }

    #[test]
    fn a_post_goes_into_the_run_planner_config_as_obstacles_the_planner_accepts() {
        let out = temp_dir("post");
        let paths = RigPaths {
            bin_dir: out.clone(),
            config_dir: PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../config")),
        };
        let mut scene = SceneFileConfig::from_toml_str(include_str!("../../../config/scene.toml"))
            .expect("shipped scene config");
        scene.scene.post = Some(crate::world::post::PostConfig::DEFAULT);
        let r = write_run_configs(&paths, &out, "lbrhil-1-p", &scene, ObjectKind::OrangeDrill)
            .expect("configs");
        let cfg = lbrgrasp_planner::daemon::PlannerConfig::load(&r.planner_toml.to_string_lossy())
            .expect("the planner accepts the run's planner.toml");
        let c = cfg
            .collision_params()
            .expect("valid")
            .expect("collision on");
        // The table top, the post and the box's four walls; the drill as a held-object sphere.
        assert_eq!(c.obstacles.iter().flatten().count(), 6);
        assert!(c
            .bodies
            .iter()
            .flatten()
            .any(|b| b.tool && b.radius_m > 0.12));
        // Without a post, nothing is added.
        scene.scene.post = None;
        let r = write_run_configs(&paths, &out, "lbrhil-1-p", &scene, ObjectKind::OrangeDrill)
            .expect("configs");
        let plan = read_table(&r.planner_toml).expect("planner.toml");
        assert!(plan.get("obstacles").is_none());
    }

    #[test]
    fn the_planner_knows_every_object_as_the_scene_builds_it() {
        // The planner's [objects] (what a deployment takes from the object models) must match
        // the rig's catalogue, or the closing test would aim at a capture region the jaws do not
        // have.
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/planner.toml");
        let cfg = lbrgrasp_planner::daemon::PlannerConfig::load(path).expect("shipped config");
        assert_eq!(cfg.objects.len(), ObjectKind::ALL.len());
        let scene = SceneFileConfig::from_toml_str(include_str!("../../../config/scene.toml"))
            .expect("shipped scene config");
        assert_eq!(
            cfg.task.gripper_pad_half_width_m,
            scene.gripper.across_jaw_tolerance_m
        );
        let close_speed = scene.gripper.stroke_m / scene.gripper.close_time_s;
        assert!((cfg.task.gripper_close_speed_mps - close_speed).abs() < 1e-12);
        for kind in ObjectKind::ALL {
            let spec = kind.spec();
            let g = cfg
                .objects
                .get(spec.phrase)
                .unwrap_or_else(|| panic!("\"{}\" not in [objects]", spec.phrase));
            assert_eq!(g.grasp_width_m, spec.grasp.width_m, "{}", spec.phrase);
            assert_eq!(
                g.handle_half_length_m, spec.grasp.handle_half_length_m,
                "{}",
                spec.phrase
            );
        }
    }

    #[test]
    fn missing_binaries_are_named_with_the_build_command() {
        let d = temp_dir("bin");
        let paths = RigPaths {
            bin_dir: d.clone(),
            config_dir: d,
        };
        let e = paths
            .binary("lbr-controller")
            .expect_err("missing")
            .to_string();
        assert!(
            e.contains("lbr-controller") && e.contains("-p lbrgrasp-controller"),
            "{e}"
        );
    }

    #[test]
    fn child_is_terminated_then_reaped() {
        let d = temp_dir("child");
        let mut c = ChildProc::spawn(
            "sleeper",
            Path::new("/bin/sh"),
            &["-c".into(), "echo hello >&2; exec sleep 30".into()],
            &d,
            Duration::from_secs(2),
        )
        .expect("spawn");
        std::thread::sleep(Duration::from_millis(200));
        assert_eq!(c.exited(), None);
        assert_eq!(c.stop(), Some(StopOutcome::Terminated(None)));
        assert!(c.stderr_tail(1).contains("hello"));
        // One that ignores SIGTERM is killed after the grace period.
        let mut stubborn = ChildProc::spawn(
            "stubborn",
            Path::new("/bin/sh"),
            &["-c".into(), "trap '' TERM; sleep 30".into()],
            &d,
            Duration::from_millis(300),
        )
        .expect("spawn");
        std::thread::sleep(Duration::from_millis(200));
        assert_eq!(stubborn.stop(), Some(StopOutcome::Killed));
    }
}
