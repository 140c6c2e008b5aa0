#!/usr/bin/env bash
# Build and run every fuzz target (libFuzzer, coverage-guided) for FUZZ_SECONDS each (default 60).
# FUZZ_TARGETS="a b" runs only those. Works on stable Rust: the SanitizerCoverage passes are
# stable codegen options; no AddressSanitizer (the decoders have no unsafe code; overflow and
# debug assertions are on, so arithmetic overflow panics too). Corpora grow in fuzz/corpus/<target>/
# (not committed; the config targets start from the shipped config/*.toml, copied at run time);
# crashes land in fuzz/artifacts/<target>/. Prints one summary line per target and exits
# non-zero if any target crashed.
set -euo pipefail
cd "$(dirname "$0")"
seconds="${FUZZ_SECONDS:-60}"
all="fri_decode ipc_payloads segment language config_controller config_planner config_scene config_hil"
targets="${FUZZ_TARGETS:-$all}"
export CARGO_TARGET_DIR="${FUZZ_TARGET_DIR:-$PWD/target}"
export RUSTFLAGS="--cfg fuzzing -Cpasses=sancov-module \
 -Cllvm-args=-sanitizer-coverage-level=4 \
 -Cllvm-args=-sanitizer-coverage-inline-8bit-counters \
 -Cllvm-args=-sanitizer-coverage-pc-table \
 -Cllvm-args=-sanitizer-coverage-trace-compares"
# An explicit --target keeps RUSTFLAGS (the coverage passes) off build scripts and proc macros.
host="$(rustc -vV | sed -n 's/^host: //p')"
bins=()
for t in $targets; do bins+=(--bin "$t"); done
cargo build --release --target "$host" "${bins[@]}"

# Largest input per target: FRI datagrams ≤ 1600 B; a segment message is 7.2 KB (four of them
# per input); a config file or a command a few KB.
max_len() {
  case "$1" in
    fri_decode) echo 1600 ;;
    segment) echo 30000 ;;
    ipc_payloads) echo 4096 ;;
    language) echo 512 ;;
    *) echo 8192 ;;
  esac
}
seed_config() {
  case "$1" in
    config_controller) echo ../config/controller.toml ;;
    config_planner) echo ../config/planner.toml ;;
    config_scene) echo ../config/scene.toml ;;
    config_hil) echo ../config/hil.toml ;;
  esac
}

summary=()
failed=0
for t in $targets; do
  corpus="corpus/$t"
  mkdir -p "$corpus" "artifacts/$t"
  seed="$(seed_config "$t")"
  if [ -n "$seed" ] && [ -f "$seed" ]; then cp "$seed" "$corpus/seed-$(basename "$seed")"; fi
  dirs=("$corpus")
  if [ -d "seeds/$t" ]; then dirs+=("seeds/$t"); fi
  log="artifacts/$t/last-run.log"
  # Fork mode with -ignore_crashes: a target runs its whole time even after a crash, and the
  # final status line counts the crashes ("oom/timeout/crash: a/b/c"); each crash input is
  # written to artifacts/<target>/ and its panic message is in the log.
  "$CARGO_TARGET_DIR/$host/release/$t" -fork=1 -ignore_crashes=1 \
    -max_total_time="$seconds" -max_len="$(max_len "$t")" \
    -artifact_prefix="artifacts/$t/" "${dirs[@]}" > "$log" 2>&1 || true
  last="$(grep -E '^#[0-9]+: cov:' "$log" | tail -1)"
  runs="$(sed -E 's/^#([0-9]+):.*/\1/' <<< "$last")"
  cov="$(sed -E 's/.* cov: ([0-9]+) .*/\1/' <<< "$last")"
  bad="$(sed -E 's#.*oom/timeout/crash: ([0-9]+)/([0-9]+)/([0-9]+).*#\1 \2 \3#' <<< "$last")"
  read -r ooms timeouts crashes <<< "${bad:-? ? ?}"
  line="$t: ${runs:-?} runs in ${seconds} s, cov ${cov:-?}, crashes ${crashes:-?}, timeouts ${timeouts:-?}, ooms ${ooms:-?}, corpus $(ls "$corpus" | wc -l) inputs"
  if [ -z "$last" ] || [ "${crashes:-1}" != 0 ] || [ "${timeouts:-1}" != 0 ] || [ "${ooms:-1}" != 0 ]; then
    failed=1
    line="$line  <-- FAILED, see $log and artifacts/$t/"
    # Distinct panic sites and messages.
    grep -A1 -E "panicked at" "$log" | grep -v -E '^--$' | paste - - | sort | uniq -c | sed 's/^/      /' || true
  fi
  echo "$line"
  summary+=("$line")
done
echo "fuzz summary (FUZZ_SECONDS=$seconds):"
printf '  %s\n' "${summary[@]}"
exit "$failed"
