//! The zenoh session configuration made from the bridge's configuration.
//!
//! Mode, listen and connect endpoints exactly as configured (never zenoh's default of listening
//! on every interface), multicast scouting off (nothing is announced to the local network), TLS
//! files and mutual authentication from `[tls]`, and the access control of [`crate::access`]
//! when `[access]` is enabled. The listen policy itself is checked by
//! [`BridgeConfig::check`](crate::config::BridgeConfig::check) before this is called.

use zenoh::{Config, Wait};

use crate::access::acl;
use crate::config::BridgeConfig;
use crate::zenoh_ros::ZenohError;

fn set(config: &mut Config, key: &str, json5: &str) -> Result<(), ZenohError> {
    config
        .insert_json5(key, json5)
        .map_err(|e| ZenohError::Zenoh {
            what: format!("configuration key {key}"),
            why: e.to_string(),
        })
}

fn json(v: &impl serde::Serialize) -> String {
    serde_json::to_string(v).unwrap_or_default()
}

/// The zenoh configuration of the bridge's session.
///
/// # Errors
/// [`ZenohError::Zenoh`] if zenoh refuses a value.
pub fn zenoh_config(cfg: &BridgeConfig) -> Result<Config, ZenohError> {
    let mut c = Config::default();
    let z = &cfg.zenoh;
    set(&mut c, "mode", &json(&z.mode.as_str()))?;
    set(&mut c, "listen/endpoints", &json(&z.listen))?;
    set(&mut c, "connect/endpoints", &json(&z.connect))?;
    set(&mut c, "scouting/multicast/enabled", "false")?;
    if cfg.tls.is_set() {
        let t = &cfg.tls;
        let path = |p: &std::path::Path| json(&p.to_string_lossy());
        let tls = "transport/link/tls";
        set(
            &mut c,
            &format!("{tls}/root_ca_certificate"),
            &path(&t.root_ca_certificate),
        )?;
        set(
            &mut c,
            &format!("{tls}/listen_certificate"),
            &path(&t.certificate),
        )?;
        set(
            &mut c,
            &format!("{tls}/listen_private_key"),
            &path(&t.private_key),
        )?;
        set(
            &mut c,
            &format!("{tls}/connect_certificate"),
            &path(&t.certificate),
        )?;
        set(
            &mut c,
            &format!("{tls}/connect_private_key"),
            &path(&t.private_key),
        )?;
        set(&mut c, &format!("{tls}/enable_mtls"), &json(&t.mutual))?;
    }
    if cfg.access.enabled {
        let a = acl(cfg.ros.domain_id, &cfg.topics, &cfg.access);
        set(&mut c, "access_control", &a.to_string())?;
    }
    Ok(c)
}

/// Opens the session.
///
/// # Errors
/// [`ZenohError::Zenoh`] for a refused configuration or an endpoint that cannot be opened
/// (e.g. the port is taken).
pub fn open(cfg: &BridgeConfig) -> Result<zenoh::Session, ZenohError> {
    let c = zenoh_config(cfg)?;
    zenoh::open(c).wait().map_err(|e| ZenohError::Zenoh {
        what: format!("opening the session (listen {:?})", cfg.zenoh.listen),
        why: e.to_string(),
    })
}
