//! Generates the FRI protobuf types (`shared::fri` internals) from `proto/fri.proto`.
//!
//! protox (pure Rust) builds the descriptor set, so no `protoc` is needed; micropb-gen turns it into
//! no_std, no-alloc Rust with heapless containers. Capacities follow the SDK's nanopb bounds
//! (docs/fri-protocol.md §2.5). Fields the project never reads or writes (I/O values,
//! transformations, the ≤2.5 trailer) are skipped so the generated structs stay small
//! (§10 pitfall 5); on decode they are unknown fields and are skipped on the wire.
use std::path::PathBuf;

use micropb_gen::{Config, Generator};

fn main() {
    let proto = "proto/fri.proto";
    println!("cargo:rerun-if-changed={proto}");
    println!("cargo:rerun-if-changed=build.rs");

    let out_dir = PathBuf::from(std::env::var_os("OUT_DIR").expect("cargo sets OUT_DIR"));
    let fdset = out_dir.join("fri.fdset");
    let bytes = protox::Compiler::new(["proto"])
        .and_then(|mut c| {
            c.include_imports(true).open_file(proto)?;
            Ok(c.encode_file_descriptor_set())
        })
        .expect("proto/fri.proto must compile");
    std::fs::write(&fdset, bytes).expect("write descriptor set");

    let mut gen = Generator::new();
    gen.use_container_heapless();
    // Joint arrays: exactly 7 on the LBR iiwa; an 8th element is a capacity error on decode.
    gen.configure(".fri.JointValues.value", Config::new().max_len(7));
    gen.configure(".fri.RobotInfo.driveState", Config::new().max_len(7));
    gen.configure(".fri.CartesianVector.element", Config::new().max_len(6));
    for skipped in [
        ".fri.MessageMonitorData.readIORequest",
        ".fri.FRIMonitoringMessage.requestedTransformations",
        ".fri.FRIMonitoringMessage.endOfMessageData",
        ".fri.MessageCommandData.commandedTransformations",
        ".fri.MessageCommandData.writeIORequest",
        ".fri.FRICommandMessage.endOfMessageData",
        ".fri.Transformation",
        ".fri.FriIOValue",
        ".fri.MessageEndOf",
        ".fri.Checksum",
    ] {
        gen.configure(skipped, Config::new().skip(true));
    }
    gen.compile_fdset_file(&fdset, out_dir.join("fri_pb.rs"))
        .expect("micropb-gen must generate proto/fri.proto");
}
