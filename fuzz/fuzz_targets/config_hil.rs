//! Fuzz target for the mock robot's configuration loader (`HilConfig::from_toml`, config/hil.toml
//! `[mock_fri]`: session, quality, dynamics, faults, recorder): any UTF-8 text (invalid bytes
//! replaced).
//!
//! Checks: nothing panics; errors carry a message; an accepted configuration re-validates
//! (validation is deterministic) and its fault settings validate on their own.
#![no_main]

use lbrgrasp_hil::robot::HilConfig;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    match HilConfig::from_toml(&text) {
        Err(e) => assert!(!e.is_empty()),
        Ok(cfg) => {
            if let Err(e) = cfg.mock_fri.validate() {
                panic!("accepted config fails re-validation: {e}");
            }
            if let Err(e) = cfg.mock_fri.faults.validate() {
                panic!("accepted config has invalid faults: {e}");
            }
        }
    }
});
