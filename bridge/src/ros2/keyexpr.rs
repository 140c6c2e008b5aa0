//! rmw_zenoh key expressions, as the ROS 2 Jazzy release of `rmw_zenoh_cpp` (0.2.x) forms them.
//!
//! Topic data is put on
//!
//! ```text
//! <domain_id>/<topic name without leading and trailing '/'>/<DDS type name>/<RIHS01 hash>
//! 0/lbr/joint_states/sensor_msgs::msg::dds_::JointState_/RIHS01_a13e...
//! ```
//!
//! and every node and endpoint holds a liveliness token
//!
//! ```text
//! @ros2_lv/<domain_id>/<zid>/<node id>/<entity id>/<kind>/<enclave>/<namespace>/<node name>
//!     [/<topic name>/<DDS type name>/<RIHS01 hash>/<QoS>]        (endpoints only)
//! ```
//!
//! where `kind` is `NN` (node), `MP` (publisher), `MS` (subscription), `SS` (service server) or
//! `SC` (service client); a node's token has its node id in both id places; `/` inside the
//! enclave, namespace, node and topic names is written as `%` (so the root namespace `/` is `%`
//! and `/lbr/status` is `%lbr%status`); and the QoS part is
//!
//! ```text
//! <reliability>:<durability>:<history>,<depth>:<deadline s>,<ns>:<lifespan s>,<ns>:<liveliness>,<lease s>,<ns>
//! ```
//!
//! with each item left empty when it equals rmw_zenoh's default (reliable, volatile, keep last,
//! depth 42, infinite durations, automatic liveliness) and the rmw enum numbers otherwise.

use std::fmt::Write as _;

use thiserror::Error;

use super::type_hash::TypeHash;

/// Prefix of every rmw_zenoh liveliness token.
pub const LIVELINESS_PREFIX: &str = "@ros2_lv";

/// Why a name cannot go into a key expression.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum KeyExprError {
    /// Not `package/msg/Name` with plain identifier parts.
    #[error("not a ROS 2 message type name (package/msg/Name): {0:?}")]
    BadTypeName(String),
    /// Not an absolute ROS 2 topic name (`/a/b`, parts of letters, digits and `_`).
    #[error("not an absolute ROS 2 topic name: {0:?}")]
    BadTopicName(String),
    /// Not an absolute ROS 2 namespace (`/` or `/a/b`).
    #[error("not an absolute ROS 2 namespace: {0:?}")]
    BadNamespace(String),
    /// Not a ROS 2 node name (letters, digits and `_`, not starting with a digit).
    #[error("not a ROS 2 node name: {0:?}")]
    BadNodeName(String),
    /// Not a zenoh session id as zenoh prints it (1 to 32 lower-case hex digits).
    #[error("not a zenoh session id: {0:?}")]
    BadZid(String),
}

fn is_identifier(s: &str) -> bool {
    let mut chars = s.chars();
    chars
        .next()
        .is_some_and(|c| c.is_ascii_alphabetic() || c == '_')
        && chars.all(|c| c.is_ascii_alphanumeric() || c == '_')
}

/// True for `/a/b/c` whose parts are identifiers, and for `/` when `allow_root`.
#[must_use]
pub fn is_absolute_name(s: &str, allow_root: bool) -> bool {
    if s == "/" {
        return allow_root;
    }
    s.strip_prefix('/')
        .is_some_and(|rest| rest.split('/').all(is_identifier))
}

/// The DDS type name rmw_zenoh uses for `package/msg/Name`: `package::msg::dds_::Name_`.
///
/// # Errors
/// [`KeyExprError::BadTypeName`] unless the input is three identifier parts joined by `/`.
pub fn dds_type_name(ros_type: &str) -> Result<String, KeyExprError> {
    let bad = || KeyExprError::BadTypeName(ros_type.to_owned());
    let mut parts = ros_type.split('/');
    let (Some(package), Some(kind), Some(name), None) =
        (parts.next(), parts.next(), parts.next(), parts.next())
    else {
        return Err(bad());
    };
    if ![package, kind, name].iter().all(|p| is_identifier(p)) {
        return Err(bad());
    }
    Ok(format!("{package}::{kind}::dds_::{name}_"))
}

/// The key expression a topic's samples are put on.
///
/// # Errors
/// [`KeyExprError::BadTopicName`] or [`KeyExprError::BadTypeName`].
pub fn topic_key_expr(
    domain_id: u32,
    topic: &str,
    ros_type: &str,
    hash: &TypeHash,
) -> Result<String, KeyExprError> {
    if !is_absolute_name(topic, false) {
        return Err(KeyExprError::BadTopicName(topic.to_owned()));
    }
    let dds = dds_type_name(ros_type)?;
    let topic = topic.trim_matches('/');
    Ok(format!("{domain_id}/{topic}/{dds}/{hash}"))
}

/// `/` replaced by `%`, as in liveliness tokens.
#[must_use]
pub fn mangle(name: &str) -> String {
    name.replace('/', "%")
}

/// Kinds of graph entity.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EntityKind {
    /// A node (`NN`).
    Node,
    /// A message publisher (`MP`).
    Publisher,
    /// A message subscription (`MS`).
    Subscription,
    /// A service server (`SS`).
    ServiceServer,
    /// A service client (`SC`).
    ServiceClient,
}

impl EntityKind {
    /// The token's kind part.
    #[must_use]
    pub fn code(self) -> &'static str {
        match self {
            Self::Node => "NN",
            Self::Publisher => "MP",
            Self::Subscription => "MS",
            Self::ServiceServer => "SS",
            Self::ServiceClient => "SC",
        }
    }
}

/// Reliability (rmw enum numbers).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reliability {
    /// Retried until delivered (rmw_zenoh's default).
    Reliable = 1,
    /// May drop.
    BestEffort = 2,
}

/// Durability (rmw enum numbers).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Durability {
    /// Late joiners get the last samples.
    TransientLocal = 1,
    /// Only live samples (rmw_zenoh's default).
    Volatile = 2,
}

/// History (rmw enum numbers).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum History {
    /// Keep the last `depth` samples (rmw_zenoh's default).
    KeepLast = 1,
    /// Keep everything.
    KeepAll = 2,
}

/// The QoS an endpoint announces. Deadline, lifespan and liveliness are always rmw_zenoh's
/// defaults (infinite, automatic) for the bridge's endpoints.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos {
    /// Reliability.
    pub reliability: Reliability,
    /// Durability.
    pub durability: Durability,
    /// History.
    pub history: History,
    /// History depth.
    pub depth: u32,
}

impl Qos {
    /// rmw_zenoh's default depth; a depth equal to it is written as an empty item.
    pub const RMW_ZENOH_DEFAULT_DEPTH: u32 = 42;

    /// ROS 2's default profile: reliable, volatile, keep last 10.
    pub const DEFAULT: Self = Self {
        reliability: Reliability::Reliable,
        durability: Durability::Volatile,
        history: History::KeepLast,
        depth: 10,
    };

    /// The token's QoS part.
    #[must_use]
    pub fn key_part(&self) -> String {
        let mut s = String::new();
        if self.reliability != Reliability::Reliable {
            let _ = write!(s, "{}", self.reliability as u8);
        }
        s.push(':');
        if self.durability != Durability::Volatile {
            let _ = write!(s, "{}", self.durability as u8);
        }
        s.push(':');
        if self.history != History::KeepLast {
            let _ = write!(s, "{}", self.history as u8);
        }
        s.push(',');
        if self.depth != Self::RMW_ZENOH_DEFAULT_DEPTH {
            let _ = write!(s, "{}", self.depth);
        }
        // Deadline, lifespan, liveliness and lease duration at their defaults.
        s.push_str(":,:,:,,");
        s
    }
}

/// The node that the bridge's endpoints belong to in the ROS 2 graph.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NodeIdentity {
    /// ROS domain id.
    pub domain_id: u32,
    /// The zenoh session id, as zenoh prints it.
    pub zid: String,
    /// The node's id within the session.
    pub node_id: u64,
    /// Security enclave (`/` when none).
    pub enclave: String,
    /// Absolute namespace (`/` for the root).
    pub namespace: String,
    /// Node name.
    pub name: String,
}

/// A topic endpoint of a node.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Endpoint<'a> {
    /// The endpoint's id within the session (distinct from every node id too).
    pub entity_id: u64,
    /// Publisher or subscription.
    pub kind: EntityKind,
    /// Absolute topic name.
    pub topic: &'a str,
    /// `package/msg/Name`.
    pub ros_type: &'a str,
    /// The type's RIHS01 hash.
    pub hash: TypeHash,
    /// Announced QoS.
    pub qos: Qos,
}

impl NodeIdentity {
    fn validate(&self) -> Result<(), KeyExprError> {
        let zid_ok = (1..=32).contains(&self.zid.len())
            && self
                .zid
                .chars()
                .all(|c| c.is_ascii_digit() || ('a'..='f').contains(&c));
        if !zid_ok {
            return Err(KeyExprError::BadZid(self.zid.clone()));
        }
        if !is_absolute_name(&self.enclave, true) {
            return Err(KeyExprError::BadNamespace(self.enclave.clone()));
        }
        if !is_absolute_name(&self.namespace, true) {
            return Err(KeyExprError::BadNamespace(self.namespace.clone()));
        }
        if !is_identifier(&self.name) {
            return Err(KeyExprError::BadNodeName(self.name.clone()));
        }
        Ok(())
    }

    fn token_head(&self, entity_id: u64, kind: EntityKind) -> String {
        format!(
            "{LIVELINESS_PREFIX}/{}/{}/{}/{entity_id}/{}/{}/{}/{}",
            self.domain_id,
            self.zid,
            self.node_id,
            kind.code(),
            mangle(&self.enclave),
            mangle(&self.namespace),
            mangle(&self.name),
        )
    }

    /// The node's own liveliness token.
    ///
    /// # Errors
    /// A [`KeyExprError`] for a malformed zid, enclave, namespace or node name.
    pub fn node_token(&self) -> Result<String, KeyExprError> {
        self.validate()?;
        Ok(self.token_head(self.node_id, EntityKind::Node))
    }

    /// The liveliness token of one of the node's topic endpoints.
    ///
    /// # Errors
    /// A [`KeyExprError`] for a malformed node identity, topic or type name.
    pub fn endpoint_token(&self, ep: &Endpoint<'_>) -> Result<String, KeyExprError> {
        self.validate()?;
        if !is_absolute_name(ep.topic, false) {
            return Err(KeyExprError::BadTopicName(ep.topic.to_owned()));
        }
        let dds = dds_type_name(ep.ros_type)?;
        Ok(format!(
            "{}/{}/{dds}/{}/{}",
            self.token_head(ep.entity_id, ep.kind),
            mangle(ep.topic),
            ep.hash,
            ep.qos.key_part()
        ))
    }
}
