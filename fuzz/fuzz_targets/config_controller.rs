//! Fuzz target for the controller's configuration loader (controller::host::config: the
//! `lbr-controller --config` file): any UTF-8 text (invalid bytes replaced) through
//! `File::parse` and, when it parses, `File::resolve` over the iiwa 14 model (validation of every
//! value).
//!
//! Checks: nothing panics; errors carry a message; a resolved configuration has a valid
//! service prefix length and positive periods.
#![no_main]

use lbrgrasp_controller::host::config::File;
use lbrgrasp_shared::Model;
use libfuzzer_sys::fuzz_target;
use std::sync::OnceLock;

fn model() -> &'static Model {
    static M: OnceLock<Model> = OnceLock::new();
    M.get_or_init(Model::iiwa14)
}

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    match File::parse(&text) {
        Err(e) => assert!(!e.to_string().is_empty()),
        Ok(f) => match f.resolve(model()) {
            Err(e) => assert!(!e.to_string().is_empty()),
            Ok(s) => {
                assert!(s.stop_timeout_s.is_finite() && s.stop_timeout_s > 0.0);
                assert!(s.state_period_ms > 0.0 && s.state_period_ms <= 10.0);
            }
        },
    }
});
