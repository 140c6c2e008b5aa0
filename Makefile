# lbrgrasp — top-level entry points. `make demo` and `make test` work on a fresh machine:
# `setup` installs what the machine lacks (the no_std target, Python bindings for the vision example).
SHELL := /bin/bash
CARGO ?= cargo
NOSTD_TARGET := thumbv7em-none-eabihf

.PHONY: all setup demo test fmt-check clippy nostd unit bench fuzz campaign faults deploy clean python-setup

all: test

setup:
	@rustup target list --installed 2>/dev/null | grep -qx $(NOSTD_TARGET) || rustup target add $(NOSTD_TARGET)
	@rustup component list --installed 2>/dev/null | grep -q '^clippy' || rustup component add clippy
	@rustup component list --installed 2>/dev/null | grep -q '^rustfmt' || rustup component add rustfmt

# Official iceoryx2 Python bindings, same release as the Rust crate (examples/vision_node.py and
# the planner's end-to-end test with it).
python-setup:
	@python3 -c "import iceoryx2" 2>/dev/null || python3 -m pip install --quiet "iceoryx2==0.10.0"

demo: setup
	$(CARGO) build --release -p lbrgrasp-planner
	./target/release/lbr-planner model fk --q 0.3,-0.5,0.7,1.0,-0.4,0.8,-0.2
	./target/release/lbr-planner model gravity --q 0.3,-0.5,0.7,1.0,-0.4,0.8,-0.2

fmt-check: setup
	$(CARGO) fmt --all -- --check

clippy: setup
	$(CARGO) clippy --workspace --all-targets -- -D warnings

nostd: setup
	$(CARGO) build -p lbrgrasp-shared --no-default-features --target $(NOSTD_TARGET)

unit: setup
	$(CARGO) test --workspace

test: fmt-check clippy nostd unit

bench: setup
	$(CARGO) bench --workspace

clean:
	$(CARGO) clean
