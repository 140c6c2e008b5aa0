//! The simulated world in front of the robot: the scene (table, place box, objects and their
//! motions), the gripper that acts on it, the vision stand-in that observes it, and
//! `config/scene.toml`, which configures all three.

pub mod config;
pub mod config_check;
pub mod gripper;
pub mod post;
pub mod scene;
pub mod vision;

pub use self::config::SceneFileConfig;
pub use self::config_check::ConfigError;
