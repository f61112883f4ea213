# Targets mirror CI. `make help` lists them.
PYTHON ?= python3
CLI := target/release/raco-cli
DATA := data/embedded
OUT := out

.PHONY: help setup run test test-rust test-python bench fmt lint clean

help: ## List the targets
	@grep -E '^[a-z-]+:.*## ' $(MAKEFILE_LIST) | awk -F':.*## ' '{printf "  make %-12s %s\n", $$1, $$2}'

setup: ## Install the Python packages the project uses and build the CLI (release)
	$(PYTHON) -m pip install --quiet --disable-pip-version-check -r python/requirements.txt
	cargo build --release --locked -p raco-cli

run: setup ## The main job on the embedded dataset: synth, build, stats, teacher score
	$(CLI) synth --out $(DATA)
	$(CLI) build --data $(DATA) --out $(OUT)/lguvi
	$(CLI) stats --data $(DATA)
	$(CLI) score --data $(DATA) --split val_seen --method teacher --json $(OUT)/teacher_val_seen.json

test: setup test-rust test-python ## Every test: Rust (unit, integration, property) and Python (reference parity)

test-rust:
	cargo test --workspace --release --locked

test-python:
	RACO_CLI=$(CURDIR)/$(CLI) $(PYTHON) -m pytest

bench: setup ## Build + score of all four splits at --scale 1, against the Python reference
	cargo bench --locked -p lguvi-core --bench build_score

fmt: ## Format the Rust code
	cargo fmt --all

lint: ## rustfmt check and clippy
	cargo fmt --all -- --check
	cargo clippy --workspace --all-targets --locked -- -D warnings

clean:
	rm -rf target $(OUT) $(DATA)
