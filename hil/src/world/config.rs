//! `config/scene.toml` as one value: the scene, the gripper and the vision stand-in, loaded and
//! validated together.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::world::config_check::ConfigError;
use crate::world::gripper::GripperConfig;
use crate::world::scene::SceneConfig;
use crate::world::vision::VisionConfig;

/// The whole `config/scene.toml`: world, gripper and vision stand-in.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneFileConfig {
    /// Table, workspace, place box and object motions.
    pub scene: SceneConfig,
    /// Gripper timing and grasp tolerances.
    pub gripper: GripperConfig,
    /// Vision stand-in timing and error model.
    pub vision: VisionConfig,
}

impl SceneFileConfig {
    /// Parses and validates a TOML document.
    pub fn from_toml_str(text: &str) -> Result<Self, ConfigError> {
        let cfg: Self = toml::from_str(text)?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Reads, parses and validates a TOML file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_toml_str(&text)
    }

    /// Checks every field's physical range; the error names the offending key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.scene.validate()?;
        self.gripper.validate()?;
        self.vision.validate()
    }
}
