//! The listen policy: off loopback the bridge needs a tls/ endpoint, TLS with mutual
//! authentication and access control, or it refuses to start with a typed error.

use lbrgrasp_bridge::config::{BridgeConfig, ConfigError};

const TLS: &str = "[tls]\nroot_ca_certificate = \"ca.pem\"\ncertificate = \"host.pem\"\n\
                   private_key = \"host.key\"\nmutual = true\n";

fn listen(endpoint: &str, extra: &str) -> Result<BridgeConfig, ConfigError> {
    BridgeConfig::from_toml(&format!("[zenoh]\nlisten = [\"{endpoint}\"]\n{extra}"))
}

fn missing(r: Result<BridgeConfig, ConfigError>) -> &'static str {
    match r {
        Err(ConfigError::InsecureEndpoint { missing, .. }) => missing,
        other => panic!("expected a refusal, got {other:?}"),
    }
}

#[test]
fn loopback_needs_nothing() {
    for ep in ["tcp/127.0.0.1:7447", "tcp/[::1]:7447", "tcp/localhost:7448"] {
        assert!(listen(ep, "").is_ok(), "{ep}");
    }
}

#[test]
fn any_other_interface_is_refused_without_tls_mutual_auth_and_access_control() {
    for ep in ["tcp/0.0.0.0:7447", "tcp/[::]:7447", "tcp/192.168.1.20:7447"] {
        assert!(missing(listen(ep, "")).contains("tls/ endpoint"), "{ep}");
        // TLS files do not make plain TCP acceptable.
        assert!(missing(listen(ep, TLS)).contains("tls/ endpoint"), "{ep}");
    }
    let ep = "tls/0.0.0.0:7447";
    assert!(missing(listen(ep, "")).contains("[tls]"));
    let no_mutual = TLS.replace("mutual = true", "mutual = false");
    assert!(missing(listen(ep, &no_mutual)).contains("mutual"));
    assert!(missing(listen(ep, TLS)).contains("[access]"));
    let access = format!("{TLS}[access]\nenabled = true\n");
    assert!(listen(ep, &access).is_ok());
}

#[test]
fn connecting_off_loopback_follows_the_same_rule() {
    let r = BridgeConfig::from_toml("[zenoh]\nconnect = [\"tcp/10.0.0.2:7447\"]\n");
    assert!(missing(r).contains("tls/ endpoint"));
}

#[test]
fn the_refusal_says_what_is_missing() {
    let e = listen("tcp/0.0.0.0:7447", "").unwrap_err().to_string();
    assert!(
        e.contains("refusing zenoh endpoint tcp/0.0.0.0:7447") && e.contains("not on loopback"),
        "{e}"
    );
}
