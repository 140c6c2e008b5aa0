//! The bridge's configuration (`config/bridge.toml`, embedded in the binary as the default) and
//! the listen policy.
//!
//! [`BridgeConfig::load`] reads a file when one is given (it wins) or the embedded text, rejects
//! unknown keys, checks every value and applies the listen policy ([`BridgeConfig::check`]):
//! every zenoh endpoint, listening or connecting, must be on loopback (`127.0.0.0/8`, `[::1]`,
//! `localhost`) unless it is a `tls/` endpoint, `[tls]` names a CA, a certificate and a key with
//! mutual authentication on, and `[access]` is enabled. Anything else is a
//! [`ConfigError::InsecureEndpoint`] and the bridge does not start.

use std::net::IpAddr;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::ros2::keyexpr::is_absolute_name;

/// The default configuration, as shipped in `config/bridge.toml`.
pub const DEFAULT_CONFIG: &str = include_str!("../../config/bridge.toml");

/// Where [`DEFAULT_CONFIG`] comes from, for help texts.
pub const DEFAULT_CONFIG_SOURCE: &str = "config/bridge.toml, embedded in the binary";

/// Why the configuration was refused.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The operating system's reason.
        source: std::io::Error,
    },
    /// Not valid TOML, an unknown key or a value of the wrong type.
    #[error("configuration: {0}")]
    Parse(#[from] toml::de::Error),
    /// A value is out of its range.
    #[error("configuration key {key}: {why}")]
    Invalid {
        /// The key, e.g. `ros.joint_state_hz`.
        key: &'static str,
        /// What is wrong.
        why: String,
    },
    /// An endpoint is not of the form `<protocol>/<address>`, or uses a protocol this build
    /// has no link for.
    #[error("zenoh endpoint {0:?}: expected tcp/<host>:<port> or tls/<host>:<port>")]
    BadEndpoint(String),
    /// An endpoint off loopback without TLS, mutual authentication and access control.
    #[error(
        "refusing zenoh endpoint {endpoint}: it is not on loopback, and off loopback the bridge \
         needs {missing}"
    )]
    InsecureEndpoint {
        /// The endpoint.
        endpoint: String,
        /// What is missing, in words.
        missing: &'static str,
    },
}

/// The zenoh session mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// A peer (rmw_zenoh's mode for ROS 2 nodes).
    Peer,
    /// A client of a router.
    Client,
    /// A router (stands in for `rmw_zenohd`).
    Router,
}

impl Mode {
    /// zenoh's name of the mode.
    #[must_use]
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Peer => "peer",
            Self::Client => "client",
            Self::Router => "router",
        }
    }
}

/// `[ros]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RosConfig {
    /// ROS domain id.
    pub domain_id: u32,
    /// Node name in the ROS 2 graph.
    pub node_name: String,
    /// Absolute namespace of the node.
    pub namespace: String,
    /// Frame of the TCP pose; detections must be in it.
    pub base_frame: String,
    /// Rate of joint states and TCP pose in Hz.
    pub joint_state_hz: f64,
    /// Period in s of re-publishing the current vision query.
    pub query_repeat_s: f64,
}

/// `[topics]`: absolute ROS 2 topic names.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Topics {
    /// Out: `sensor_msgs/msg/JointState`.
    pub joint_states: String,
    /// Out: `geometry_msgs/msg/PoseStamped`.
    pub tcp_pose: String,
    /// Out: `std_msgs/msg/String`, planner status.
    pub status: String,
    /// Out: `std_msgs/msg/String`, the current vision query.
    pub vision_query: String,
    /// Out: `std_msgs/msg/String`, answers to commands.
    pub command_answer: String,
    /// In: `std_msgs/msg/String`, commands.
    pub command: String,
    /// In: `vision_msgs/msg/Detection3DArray`.
    pub detections: String,
}

impl Topics {
    /// Every topic with its key in the file.
    #[must_use]
    pub fn all(&self) -> [(&'static str, &str); 7] {
        [
            ("topics.joint_states", &self.joint_states),
            ("topics.tcp_pose", &self.tcp_pose),
            ("topics.status", &self.status),
            ("topics.vision_query", &self.vision_query),
            ("topics.command_answer", &self.command_answer),
            ("topics.command", &self.command),
            ("topics.detections", &self.detections),
        ]
    }
}

/// `[zenoh]`.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ZenohConfig {
    /// Session mode.
    pub mode: Mode,
    /// Endpoints to listen on.
    pub listen: Vec<String>,
    /// Endpoints to connect to.
    pub connect: Vec<String>,
}

/// `[tls]`: PEM files; empty paths mean none.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TlsConfig {
    /// The CA certificate.
    pub root_ca_certificate: PathBuf,
    /// This host's certificate.
    pub certificate: PathBuf,
    /// This host's private key.
    pub private_key: PathBuf,
    /// Require a certificate from every peer.
    pub mutual: bool,
}

impl TlsConfig {
    /// True when the CA, the certificate and the key are all given.
    #[must_use]
    pub fn is_set(&self) -> bool {
        [
            &self.root_ca_certificate,
            &self.certificate,
            &self.private_key,
        ]
        .iter()
        .all(|p| !p.as_os_str().is_empty())
    }
}

/// `[access]`.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AccessConfig {
    /// Access control on.
    pub enabled: bool,
    /// Certificate common names that may publish detections.
    pub vision_common_names: Vec<String>,
    /// Certificate common names that may send commands.
    pub operator_common_names: Vec<String>,
    /// Peers on the loopback interface may send commands.
    pub local_may_command: bool,
}

/// `[tcp]`: the tool centre point in the flange frame.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TcpConfig {
    /// Position in m.
    pub position: [f64; 3],
    /// Rotation about the flange z axis in rad.
    pub yaw: f64,
}

/// `[limits]`.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LimitsConfig {
    /// Detections per array.
    pub max_detections: u32,
    /// How far in the future a detection stamp may lie, s.
    pub max_stamp_lead_s: f64,
    /// How old a detection stamp may be, s.
    pub max_stamp_age_s: f64,
    /// Samples buffered per incoming topic.
    pub queue: usize,
    /// Period of the counters line in s (0 = only at exit).
    pub status_line_period_s: f64,
}

/// The whole `config/bridge.toml`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BridgeConfig {
    /// iceoryx2 service prefix.
    pub prefix: String,
    /// Robot model URDF (empty: the embedded one).
    pub urdf: PathBuf,
    /// `[ros]`.
    pub ros: RosConfig,
    /// `[topics]`.
    pub topics: Topics,
    /// `[zenoh]`.
    pub zenoh: ZenohConfig,
    /// `[tls]`.
    pub tls: TlsConfig,
    /// `[access]`.
    pub access: AccessConfig,
    /// `[tcp]`.
    pub tcp: TcpConfig,
    /// `[limits]`.
    pub limits: LimitsConfig,
}

/// The default of every key: the embedded file.
fn defaults() -> toml::Table {
    // The embedded file is tested to parse.
    toml::from_str(DEFAULT_CONFIG).unwrap_or_default()
}

/// `over` laid over `base`, table by table.
fn merge(base: &mut toml::Table, over: toml::Table) {
    for (k, v) in over {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

impl BridgeConfig {
    /// The configuration from `path` (keys it omits take the embedded defaults) or, without a
    /// path, the embedded file; checked with [`BridgeConfig::check`].
    ///
    /// # Errors
    /// [`ConfigError`] for an unreadable file, bad TOML, unknown keys, values out of range or
    /// an endpoint the listen policy refuses.
    pub fn load(path: Option<&Path>) -> Result<Self, ConfigError> {
        let text = match path {
            Some(p) => std::fs::read_to_string(p).map_err(|source| ConfigError::Read {
                path: p.to_path_buf(),
                source,
            })?,
            None => DEFAULT_CONFIG.to_owned(),
        };
        Self::from_toml(&text)
    }

    /// The configuration from TOML text (omitted keys take the embedded defaults), checked.
    ///
    /// # Errors
    /// As [`BridgeConfig::load`].
    pub fn from_toml(text: &str) -> Result<Self, ConfigError> {
        let over: toml::Table = toml::from_str(text)?;
        let mut table = defaults();
        merge(&mut table, over);
        let cfg: Self = toml::Value::Table(table).try_into()?;
        cfg.check()?;
        Ok(cfg)
    }

    /// Checks ranges, names and the listen policy.
    ///
    /// # Errors
    /// [`ConfigError::Invalid`], [`ConfigError::BadEndpoint`] or
    /// [`ConfigError::InsecureEndpoint`].
    pub fn check(&self) -> Result<(), ConfigError> {
        self.check_values()?;
        self.check_topics()?;
        for ep in self.zenoh.listen.iter().chain(&self.zenoh.connect) {
            self.check_endpoint(ep)?;
        }
        Ok(())
    }

    fn check_values(&self) -> Result<(), ConfigError> {
        let invalid = |key, why: &str| ConfigError::Invalid {
            key,
            why: why.to_owned(),
        };
        let r = &self.ros;
        if !(r.joint_state_hz.is_finite() && r.joint_state_hz > 0.0 && r.joint_state_hz <= 1000.0) {
            return Err(invalid("ros.joint_state_hz", "must be in (0, 1000]"));
        }
        let l = &self.limits;
        let positive = [
            ("ros.query_repeat_s", r.query_repeat_s),
            ("limits.max_stamp_lead_s", l.max_stamp_lead_s),
            ("limits.max_stamp_age_s", l.max_stamp_age_s),
        ];
        for (key, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(invalid(key, "must be a positive number of seconds"));
            }
        }
        if !(l.status_line_period_s.is_finite() && l.status_line_period_s >= 0.0) {
            return Err(invalid("limits.status_line_period_s", "must be 0 or more"));
        }
        if l.queue == 0 || l.max_detections == 0 {
            return Err(invalid(
                "limits",
                "queue and max_detections must be at least 1",
            ));
        }
        if !self
            .tcp
            .position
            .iter()
            .chain([&self.tcp.yaw])
            .all(|v| v.is_finite())
        {
            return Err(invalid("tcp", "position and yaw must be finite"));
        }
        if self.zenoh.listen.is_empty() && self.zenoh.connect.is_empty() {
            return Err(invalid(
                "zenoh",
                "needs at least one listen or connect endpoint",
            ));
        }
        Ok(())
    }

    fn check_topics(&self) -> Result<(), ConfigError> {
        for (key, topic) in self.topics.all() {
            if !is_absolute_name(topic, false) {
                return Err(ConfigError::Invalid {
                    key,
                    why: format!("{topic:?} is not an absolute ROS 2 topic name"),
                });
            }
        }
        Ok(())
    }

    fn check_endpoint(&self, endpoint: &str) -> Result<(), ConfigError> {
        let ep = Endpoint::parse(endpoint)?;
        if ep.is_loopback() {
            return Ok(());
        }
        let missing = if ep.protocol != "tls" {
            Some("a tls/ endpoint (plain tcp is for loopback only)")
        } else if !self.tls.is_set() {
            Some("[tls] root_ca_certificate, certificate and private_key")
        } else if !self.tls.mutual {
            Some("[tls] mutual = true (mutual authentication)")
        } else if !self.access.enabled {
            Some("[access] enabled = true (access control)")
        } else {
            None
        };
        match missing {
            Some(missing) => Err(ConfigError::InsecureEndpoint {
                endpoint: endpoint.to_owned(),
                missing,
            }),
            None => Ok(()),
        }
    }
}

/// A zenoh endpoint split into its parts: `<protocol>/<host>:<port>[?metadata][#config]`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Endpoint<'a> {
    /// `tcp` or `tls`.
    pub protocol: &'a str,
    /// Host name or address, without brackets.
    pub host: &'a str,
}

impl<'a> Endpoint<'a> {
    /// Splits an endpoint.
    ///
    /// # Errors
    /// [`ConfigError::BadEndpoint`] for another protocol or a missing host or port.
    pub fn parse(endpoint: &'a str) -> Result<Self, ConfigError> {
        let bad = || ConfigError::BadEndpoint(endpoint.to_owned());
        let (protocol, rest) = endpoint.split_once('/').ok_or_else(bad)?;
        if protocol != "tcp" && protocol != "tls" {
            return Err(bad());
        }
        let address = rest.split(['?', '#']).next().unwrap_or_default();
        let (host, port) = address.rsplit_once(':').ok_or_else(bad)?;
        if port.parse::<u16>().is_err() || host.is_empty() {
            return Err(bad());
        }
        let host = host
            .strip_prefix('[')
            .and_then(|h| h.strip_suffix(']'))
            .unwrap_or(host);
        Ok(Self { protocol, host })
    }

    /// True for `localhost` and loopback addresses; an interface bound in the endpoint's
    /// configuration part does not change the address.
    #[must_use]
    pub fn is_loopback(&self) -> bool {
        self.host.eq_ignore_ascii_case("localhost")
            || self.host.parse::<IpAddr>().is_ok_and(|a| a.is_loopback())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_embedded_file_is_the_default_and_valid() {
        let cfg = BridgeConfig::load(None).unwrap();
        assert_eq!(cfg.zenoh.listen, ["tcp/127.0.0.1:7447"]);
        assert_eq!(cfg.ros.domain_id, 0);
        assert_eq!(cfg.topics.detections, "/lbr/detections");
        assert_eq!(cfg.zenoh.mode, Mode::Peer);
        assert!(!cfg.access.enabled);
    }

    #[test]
    fn a_partial_file_keeps_the_other_defaults_and_unknown_keys_fail() {
        let cfg = BridgeConfig::from_toml("[ros]\ndomain_id = 7\n").unwrap();
        assert_eq!(cfg.ros.domain_id, 7);
        assert_eq!(cfg.ros.node_name, "lbr_bridge");
        let e = BridgeConfig::from_toml("[ros]\ndomian_id = 7\n").unwrap_err();
        assert!(e.to_string().contains("domian_id"), "{e}");
    }

    #[test]
    fn endpoints_split_and_loopback_is_recognised() {
        for ep in [
            "tcp/127.0.0.1:7447",
            "tcp/127.9.0.1:1",
            "tcp/[::1]:7447",
            "tcp/localhost:7447",
            "tcp/127.0.0.1:7447#iface=lo",
        ] {
            assert!(Endpoint::parse(ep).unwrap().is_loopback(), "{ep}");
        }
        for ep in [
            "tcp/0.0.0.0:7447",
            "tcp/[::]:7447",
            "tcp/10.0.0.2:7447",
            "tls/host:1",
        ] {
            assert!(!Endpoint::parse(ep).unwrap().is_loopback(), "{ep}");
        }
        for ep in [
            "udp/127.0.0.1:7447",
            "tcp/127.0.0.1",
            "127.0.0.1:7447",
            "tcp/:7447",
        ] {
            assert!(matches!(
                Endpoint::parse(ep),
                Err(ConfigError::BadEndpoint(_))
            ));
        }
    }

    #[test]
    fn bad_values_name_their_key() {
        let e = BridgeConfig::from_toml("[ros]\njoint_state_hz = 0.0\n").unwrap_err();
        assert!(e.to_string().contains("ros.joint_state_hz"), "{e}");
        let e = BridgeConfig::from_toml("[topics]\ncommand = \"lbr/command\"\n").unwrap_err();
        assert!(e.to_string().contains("topics.command"), "{e}");
    }
}
