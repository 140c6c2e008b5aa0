//! `lbr-hil run` refuses bad input before it starts anything (debug binary of this package; the
//! full-rig trials are the release-built end-to-end tests in `tests/`).

use std::process::Command;

#[test]
fn run_refuses_an_unknown_object_with_a_message() {
    let out = Command::new(env!("CARGO_BIN_EXE_lbr-hil"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args(["run", "--object", "purple unicorn", "--motion", "linear"])
        .output()
        .expect("lbr-hil runs");
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("unknown object") && err.contains("orange drill"),
        "{err}"
    );
}
