//! Where the rig finds the controller and planner binaries and the configuration files.

use std::path::{Path, PathBuf};

use crate::rig::error::RigError;

/// Where the rig finds the binaries and configuration files.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RigPaths {
    /// Folder holding `lbr-controller` and `lbr-planner` (normally target/<profile>/).
    pub bin_dir: PathBuf,
    /// Folder holding `controller.toml`, `planner.toml`, `scene.toml` and `hil.toml`.
    pub config_dir: PathBuf,
}

impl RigPaths {
    /// Resolves the folders: explicit values win; otherwise the binaries are next to the
    /// current executable (one level up when it runs from `target/<profile>/deps/`, as test
    /// binaries do), and the configuration is `./config`, else `<bin_dir>/../../config` (the
    /// repository's `config/` seen from `target/<profile>/`).
    pub fn locate(bin_dir: Option<PathBuf>, config_dir: Option<PathBuf>) -> Result<Self, RigError> {
        let bin_dir = match bin_dir {
            Some(d) => d,
            None => {
                let exe = std::env::current_exe().map_err(RigError::CurrentExe)?;
                let dir = exe
                    .parent()
                    .map(Path::to_path_buf)
                    .ok_or(RigError::ExeFolder)?;
                if dir.file_name().is_some_and(|n| n == "deps") {
                    dir.parent().map(Path::to_path_buf).unwrap_or(dir)
                } else {
                    dir
                }
            }
        };
        let config_dir = match config_dir {
            Some(d) => d,
            None => {
                let here = PathBuf::from("config");
                let from_bin = bin_dir.join("../../config");
                if here.join("scene.toml").is_file() {
                    here
                } else if from_bin.join("scene.toml").is_file() {
                    from_bin
                } else {
                    return Err(RigError::NoConfigDir);
                }
            }
        };
        Ok(Self {
            bin_dir,
            config_dir,
        })
    }

    /// Path of binary `name` in [`RigPaths::bin_dir`], checked to exist.
    pub fn binary(&self, name: &str) -> Result<PathBuf, RigError> {
        let p = self.bin_dir.join(name);
        if p.is_file() {
            Ok(p)
        } else {
            Err(RigError::MissingBinary {
                path: p,
                package: match name {
                    "lbr-controller" => "lbrgrasp-controller",
                    "lbr-bridge" => "lbrgrasp-bridge --features zenoh",
                    "lbr-hil" => "lbrgrasp-hil --features zenoh",
                    _ => "lbrgrasp-planner",
                },
            })
        }
    }
}
