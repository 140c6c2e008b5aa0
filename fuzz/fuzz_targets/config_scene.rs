//! Fuzz target for the HIL scene configuration loader (`SceneFileConfig::from_toml_str`,
//! config/scene.toml: world, gripper, vision stand-in): any UTF-8 text (invalid bytes replaced).
//!
//! Checks: nothing panics; errors carry a message; an accepted configuration builds a scene for
//! every object and motion, whose object poses are finite over the first seconds.
#![no_main]

use lbrgrasp_hil::world::scene::{MotionKind, ObjectKind, Scene};
use lbrgrasp_hil::world::SceneFileConfig;
use libfuzzer_sys::fuzz_target;

const MOTIONS: [MotionKind; 5] = [
    MotionKind::Linear,
    MotionKind::Circular,
    MotionKind::RandomWalk,
    MotionKind::MovedOnce,
    MotionKind::Static,
];

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    match SceneFileConfig::from_toml_str(&text) {
        Err(e) => assert!(!e.to_string().is_empty()),
        Ok(cfg) => {
            let object = ObjectKind::ALL
                [usize::from(data.first().copied().unwrap_or(0)) % ObjectKind::ALL.len()];
            for motion in MOTIONS {
                let scene = Scene::single(&cfg.scene, object, motion, None, 1);
                for k in 0..5 {
                    let t = f64::from(k) * 0.7;
                    if let Some(p) = scene.object_pose(0, t) {
                        assert!(
                            p.translation.vector.iter().all(|v| v.is_finite()),
                            "non-finite object pose at {t} s ({motion:?})"
                        );
                    }
                }
            }
        }
    }
});
