# lbrgrasp — top-level entry points. `make demo` and `make test` work on a fresh machine:
# `setup` installs what the machine lacks (the no_std target, Python bindings for the vision example).
SHELL := /bin/bash
CARGO ?= cargo
NOSTD_TARGET := thumbv7em-none-eabihf

.PHONY: all setup demo demo-realtime test fmt-check clippy nostd unit bench fuzz campaign faults deploy clean python-setup test-bridge e2e-realtime test-zenoh test-netns campaign-zenoh

all: test

setup:
	@rustup target list --installed 2>/dev/null | grep -qx $(NOSTD_TARGET) || rustup target add $(NOSTD_TARGET)
	@rustup component list --installed 2>/dev/null | grep -q '^clippy' || rustup component add clippy
	@rustup component list --installed 2>/dev/null | grep -q '^rustfmt' || rustup component add rustfmt
	@$(MAKE) --no-print-directory python-setup

# Official iceoryx2 Python bindings, same release as the Rust crate (examples/vision_node.py and
# the planner's end-to-end test with it).
# eclipse-zenoh of the zenoh crate's release and rosbags (CDR, RIHS01) for
# examples/vision_node_zenoh.py and the bridge's interop tests.
python-setup:
	@python3 -c "import iceoryx2" 2>/dev/null || python3 -m pip install --quiet "iceoryx2==0.10.0"
	@python3 -c "import zenoh" 2>/dev/null || python3 -m pip install --quiet "eclipse-zenoh==1.10.2"
	@python3 -c "import rosbags" 2>/dev/null || python3 -m pip install --quiet "rosbags==0.11.9"

# Release binaries of the rig; TARGET_DIR follows CARGO_TARGET_DIR when it is set.
TARGET_DIR ?= $(or $(CARGO_TARGET_DIR),target)
RIG_BINS := -p lbrgrasp-controller -p lbrgrasp-planner -p lbrgrasp-hil

# One grasp-and-place trial on the full rig (real controller + planner processes) with an object
# on a linear conveyor; ends with a RESULT line and leaves target/hil/<run>/report.md with plots.
# Lockstep: simulated time conducted by the mock robot, so the grasp is the same on every run and
# on any host, and faster than real time.
demo: setup
	$(CARGO) build --release $(RIG_BINS)
	$(TARGET_DIR)/release/lbr-hil run --object "orange drill" --motion linear --seed 1 \
		--clock lockstep --bin-dir $(TARGET_DIR)/release --config-dir config

# The same trial on the wall clock, as on the cell: real reply latencies and quality window.
# The 500 ms quality window keeps a shared 2-core VM's occasional 20-30 ms stalls from ending the
# FRI session (the mock robot's default is 100 ms; KUKA's own thresholds are not public).
HIL_QUALITY_WINDOW_MS ?= 500
demo-realtime: setup
	$(CARGO) build --release $(RIG_BINS)
	$(TARGET_DIR)/release/lbr-hil run --object "orange drill" --motion linear --seed 1 \
		--quality-window-ms $(HIL_QUALITY_WINDOW_MS) --bin-dir $(TARGET_DIR)/release --config-dir config

# Tests whose verdict is the host's timing (kept out of `make test`): the short campaign on the
# wall clock, the mock robot's period, the pose-to-segment latency of the real solver.
e2e-realtime: setup
	$(CARGO) build --release $(RIG_BINS)
	$(CARGO) test --release -p lbrgrasp-tests --test hil_realtime -- --ignored
	$(CARGO) test --release -p lbrgrasp-hil --test mock_fri -- --ignored
	$(CARGO) test --release -p lbrgrasp-hil --lib -- --ignored robot::timing
	$(CARGO) test --release -p lbrgrasp-planner --test daemon -- --include-ignored
	$(CARGO) test --release -p lbrgrasp-controller --test loopback -- --ignored

# The seed's 10 objects x 5 motions on the rig. The campaign JSON (one object per trial, and the
# success rate) goes to target/hil/campaign.json; the per-trial reports and the summary table
# (campaign.md) to target/hil/campaign-50/. CLOCK=realtime runs it on the wall clock.
CLOCK ?= lockstep
campaign: setup
	$(CARGO) build --release $(RIG_BINS)
	@mkdir -p target/hil
	$(TARGET_DIR)/release/lbr-hil campaign --trials 50 --seed 1 --json --out target/hil/campaign-50 \
		--clock $(CLOCK) --quality-window-ms $(HIL_QUALITY_WINDOW_MS) --bin-dir $(TARGET_DIR)/release \
		--config-dir config > target/hil/campaign.json
	@cat target/hil/campaign-50/campaign.md

# The fault scenarios on the full rig (real controller + planner processes, real UDP and
# iceoryx2): per scenario survived/detail/figures in target/hil/faults.json, report folders in
# target/hil/faults/. Exit status 1 if any scenario did not survive. FAULTS_ONLY="a b" runs some.
FAULTS_ONLY ?=
faults: setup
	$(CARGO) build --release $(RIG_BINS)
	@mkdir -p target/hil
	$(TARGET_DIR)/release/lbr-hil faults --json --seed 1 --out target/hil/faults \
		$(foreach s,$(FAULTS_ONLY),--only $(s)) \
		--quality-window-ms $(HIL_QUALITY_WINDOW_MS) --bin-dir $(TARGET_DIR)/release \
		--config-dir config > target/hil/faults.json

fmt-check: setup
	$(CARGO) fmt --all -- --check

clippy: setup
	$(CARGO) clippy --workspace --all-targets -- -D warnings

nostd: setup
	$(CARGO) build -p lbrgrasp-shared --no-default-features --target $(NOSTD_TARGET)
	$(CARGO) build -p lbrgrasp-controller --lib --no-default-features --target $(NOSTD_TARGET)

unit: setup
	$(CARGO) test --workspace

test: fmt-check clippy nostd unit

# The lbr-bridge process (zenoh side, `zenoh` feature of lbrgrasp-bridge): clippy and its loopback,
# TLS/access-control and input tests. `make test` covers the bridge's wire format and conversions
# without building zenoh; this target builds zenoh (a long first build).
test-bridge: setup
	$(CARGO) clippy -p lbrgrasp-bridge --all-targets --features zenoh -- -D warnings
	$(CARGO) test --release -p lbrgrasp-bridge --features zenoh

# The vision stand-in over zenoh on the full rig (binaries built with --features zenoh): a
# grasp over loopback, one driven by examples/vision_node_zenoh.py, a detection flood, the
# telemetry read by tests/python/telemetry_listener.py (rosbags' hashes and CDR), and —
# as root with iproute2, skipped with the reason otherwise — the stand-in in a network
# namespace of its own over TLS with access control, and a partition (veth down mid-approach).
ZENOH_FEATURES := --features lbrgrasp-hil/zenoh,lbrgrasp-bridge/zenoh
test-zenoh: setup
	$(CARGO) clippy -p lbrgrasp-hil -p lbrgrasp-tests --all-targets --features lbrgrasp-hil/zenoh -- -D warnings
	$(CARGO) test --release -p lbrgrasp-hil --features zenoh --lib world::vision
	$(CARGO) test --release -p lbrgrasp-tests --test zenoh_rig -- --ignored --test-threads 1 \
		--skip campaign_over_zenoh

# The two network-namespace tests of test-zenoh alone (root and iproute2; skipped with the reason
# otherwise): the stand-in across a veth pair over TLS with access control, and a partition.
test-netns: setup
	$(CARGO) test --release -p lbrgrasp-tests --test zenoh_rig -- --ignored --test-threads 1 \
		the_stand_in_in_another_namespace a_partition_mid_approach

# 10 wall-clock trials with the stand-in in another network namespace over zenoh (TLS, access
# control) against the same 10 over iceoryx2: success rates and pose → segment latency p50/p99
# in results/campaign-zenoh-10-<date>-<commit>.json (root needed for the namespace).
ZENOH_CAMPAIGN_JSON ?= results/campaign-zenoh-10-$(shell date -u +%F)-$(shell git rev-parse --short HEAD).json
campaign-zenoh: setup
	LBR_ZENOH_CAMPAIGN_JSON=$(abspath $(ZENOH_CAMPAIGN_JSON)) $(CARGO) test --release \
		-p lbrgrasp-tests --test zenoh_rig -- --ignored --nocapture campaign_over_zenoh
	@cat $(ZENOH_CAMPAIGN_JSON) | head -5

bench: setup
	$(CARGO) bench --workspace

# Coverage-guided fuzzing (libFuzzer) of every decoder of outside input: FRI datagrams, IPC
# payloads and the planner daemon's receivers, trajectory segments and the controller's reference
# manager, the command language, and the controller, planner, scene and mock-robot config loaders.
# FUZZ_SECONDS per target (default 60), FUZZ_TARGETS="a b" for some; fails if any target crashes.
fuzz: setup
	bash fuzz/run.sh

# Soak: grasp after grasp on the full rig (objects x motions as in the campaign) with
# faults drawn per trial (FRI loss 0-2 % each way, jitter <= 0.5 ms, vision outliers and dropout
# bursts) for SOAK_MINUTES (default 30). Counts in target/hil/soak.json and
# target/hil/soak-<SOAK_MINUTES>min/soak.txt; fails on any safety stop, FRI session loss or
# process crash (grasp failures are counted, not fatal).
.PHONY: soak
SOAK_MINUTES ?= 30
SOAK_SEED ?= 1
soak: setup
	$(CARGO) build --release $(RIG_BINS)
	@mkdir -p target/hil
	$(TARGET_DIR)/release/lbr-hil soak --minutes $(SOAK_MINUTES) --seed $(SOAK_SEED) --json \
		--out target/hil/soak-$(SOAK_MINUTES)min --quality-window-ms $(HIL_QUALITY_WINDOW_MS) \
		--bin-dir $(TARGET_DIR)/release --config-dir config > target/hil/soak.json; \
		status=$$?; cat target/hil/soak-$(SOAK_MINUTES)min/soak.txt; exit $$status

# Build release binaries and install them, config and systemd units on an RT host over ssh/rsync
# (deploy/README.md "Running on a real iiwa"). Usage: make deploy HOST=user@rt-host [PREFIX=/opt/lbrgrasp]
deploy: setup
	@test -n "$(HOST)" || { echo "usage: make deploy HOST=user@rt-host [PREFIX=/opt/lbrgrasp]" >&2; exit 2; }
	$(CARGO) build --release -p lbrgrasp-controller -p lbrgrasp-planner
	bash deploy/install.sh "$(HOST)" "$(or $(PREFIX),/opt/lbrgrasp)"

clean:
	$(CARGO) clean
