//! Fuzz target for the command language (planner::language, the seed's language step): any text
//! a peer can put on `planner/command`, as UTF-8 (invalid bytes replaced, as a lossy reader
//! would).
//!
//! Checks: nothing panics, every error has a reply text; a parsed object or place phrase is
//! non-empty, fits a vision query (`VisionQuery::track` accepts it), and parses back to itself
//! from the canonical command ("grasp the <object> and put it in the <place>") unless it ends in
//! "please" (stripped once at the end by design).
#![no_main]

use lbrgrasp_planner::language::{self, Command};
use lbrgrasp_shared::msg::VisionQuery;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    match language::parse(&text) {
        Err(e) => assert!(!e.to_string().is_empty()),
        Ok(Command::Stop) => {}
        Ok(Command::Grasp { object, place }) => {
            assert!(!object.is_empty());
            if let Err(e) = VisionQuery::track(1, &object) {
                panic!("parsed object {object:?} does not fit a vision query: {e}");
            }
            let canonical = match &place {
                Some(p) => {
                    assert!(!p.is_empty());
                    format!("grasp the {object} and put it in the {p}")
                }
                None => format!("grasp the {object}"),
            };
            // Politeness is stripped once at each end by design, so a phrase that itself ends
            // in "please" ("… in the box please please") loses it when re-parsed; only the
            // other phrases must survive the round trip unchanged.
            let ends_polite = |p: &str| p == "please" || p.ends_with(" please");
            if place.as_deref().map_or(ends_polite(&object), ends_polite) {
                return;
            }
            match language::parse(&canonical) {
                Ok(Command::Grasp {
                    object: o2,
                    place: p2,
                }) => {
                    assert_eq!(o2, object, "object phrase changes when re-parsed");
                    assert_eq!(p2, place, "place phrase changes when re-parsed");
                }
                other => panic!("canonical command {canonical:?} parses to {other:?}"),
            }
        }
    }
});
