#!/usr/bin/env bash
# Build and run the FRI decoder fuzz target (libFuzzer, coverage-guided) for FUZZ_SECONDS
# (default 60). Works on stable Rust: the SanitizerCoverage passes are stable codegen options;
# no AddressSanitizer (the codec has no unsafe code; overflow and debug assertions are on).
# The corpus grows in fuzz/corpus/ (not committed); crashes land in fuzz/artifacts/.
set -euo pipefail
cd "$(dirname "$0")"
seconds="${FUZZ_SECONDS:-60}"
export CARGO_TARGET_DIR="${FUZZ_TARGET_DIR:-$PWD/target}"
export RUSTFLAGS="--cfg fuzzing -Cpasses=sancov-module \
 -Cllvm-args=-sanitizer-coverage-level=4 \
 -Cllvm-args=-sanitizer-coverage-inline-8bit-counters \
 -Cllvm-args=-sanitizer-coverage-pc-table \
 -Cllvm-args=-sanitizer-coverage-trace-compares"
# An explicit --target keeps RUSTFLAGS (the coverage passes) off build scripts and proc macros.
host="$(rustc -vV | sed -n 's/^host: //p')"
cargo build --release --target "$host" --bin fri_decode
mkdir -p corpus/fri_decode artifacts
"$CARGO_TARGET_DIR/$host/release/fri_decode" \
  -max_total_time="$seconds" -max_len=1600 -print_final_stats=1 \
  -artifact_prefix=artifacts/ corpus/fri_decode seeds
