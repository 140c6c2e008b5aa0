//! Why a rig trial could not be set up or run at all (a failed trial is not an error: it is a
//! [`crate::rig::TrialResult`] with its reason).

use std::path::PathBuf;

use lbrgrasp_shared::ipc::IpcError;

use crate::rig::children::ChildError;
use crate::rig::report::ReportError;
use crate::robot::config_error::InvalidConfig;
use crate::robot::MockError;
use crate::world::ConfigError;

/// A rig set-up problem that makes the trial meaningless.
#[derive(Debug, thiserror::Error)]
pub enum RigError {
    /// The lockstep hub could not start.
    #[error("lockstep hub: {0}")]
    Lockstep(String),
    /// The current executable, from which the binaries are found, cannot be located.
    #[error("cannot locate the current executable: {0}")]
    CurrentExe(std::io::Error),
    /// The current executable's path has no parent folder.
    #[error("current executable has no folder")]
    ExeFolder,
    /// No configuration folder was given and none was found.
    #[error(
        "cannot find the config folder (tried ./config and <bin_dir>/../../config); pass \
         --config-dir"
    )]
    NoConfigDir,
    /// A binary the rig starts is not built.
    #[error("{} not found (build it: cargo build --release -p {package})", path.display())]
    MissingBinary {
        /// Where it was looked for.
        path: PathBuf,
        /// The package that builds it.
        package: &'static str,
    },
    /// A file or folder could not be read, written or created.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A configuration file is not valid TOML.
    #[error("{}: {source}", path.display())]
    Toml {
        /// The file.
        path: PathBuf,
        /// The parse error.
        source: toml::de::Error,
    },
    /// A configuration file parsed but lacks what the rig needs (the message names the key).
    #[error("{0}")]
    Config(String),
    /// `hil.toml` is out of range.
    #[error("{}: {source}", path.display())]
    RobotConfig {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        source: InvalidConfig,
    },
    /// The run's mock robot settings are out of range.
    #[error(transparent)]
    InvalidRobot(#[from] InvalidConfig),
    /// `scene.toml` did not load.
    #[error(transparent)]
    Scene(#[from] ConfigError),
    /// No loopback UDP port is free.
    #[error("no free UDP port: {0}")]
    NoUdpPort(std::io::Error),
    /// The mock robot did not start.
    #[error(transparent)]
    Robot(#[from] MockError),
    /// An iceoryx2 node, service or port could not be opened.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// A child process could not be started.
    #[error(transparent)]
    Child(#[from] ChildError),
    /// A scenario hook refused to go on before the children started.
    #[error("{0}")]
    Hook(String),
    /// A run configuration could not be written.
    #[error(transparent)]
    Report(#[from] ReportError),
}

impl RigError {
    /// An I/O error on `path`.
    pub fn io(path: impl Into<PathBuf>) -> impl FnOnce(std::io::Error) -> RigError {
        let path = path.into();
        move |source| RigError::Io { path, source }
    }
}
