# Targets mirror CI. `make help` lists them.
PYTHON ?= python3
CLI := target/release/raco-cli
DATA := data/embedded
OUT := out

.PHONY: help setup run demo train results reproduce test test-rust test-python bench fuzz scale fmt lint clean

help: ## List the targets
	@grep -E '^[a-z-]+:.*## ' $(MAKEFILE_LIST) | awk -F':.*## ' '{printf "  make %-12s %s\n", $$1, $$2}'

setup: ## Install the Python packages, build the CLI (release) and install the raco_py bindings
	$(PYTHON) -m pip install --quiet --disable-pip-version-check -r python/requirements.txt
	cargo build --release --locked -p raco-cli
	rm -rf target/wheels
	cd crates/raco-py && maturin build --release --locked --quiet --target-dir ../../target/maturin --out ../../target/wheels
	$(PYTHON) -m pip install --quiet --disable-pip-version-check --force-reinstall --no-deps target/wheels/raco_py-*.whl
	$(PYTHON) -m pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation -e python/training

run: setup ## The main job: RACO online on test_unseen of the embedded dataset, with the committed bundle
	$(CLI) eval --split test_unseen --json $(OUT)/eval_test_unseen.json

train: setup ## Retrain the embedded dataset's bundle into models/embedded
	PYTHONPATH=python/training $(PYTHON) -m raco_training fit --out models/embedded --embedded-scale 1

reproduce: setup ## Every paper table and figure: out/reproduce/report.{md,json,html}, figures/ (cached runs reused)
	$(CLI) reproduce --out $(OUT)/reproduce

results: reproduce ## Regenerate the README's results tables from out/reproduce/report.json
	$(PYTHON) python/tools/results_table.py --report $(OUT)/reproduce/report.json

demo: setup ## LG-UVI alone: synth, build, stats, teacher score
	$(CLI) synth --out $(DATA)
	$(CLI) build --data $(DATA) --out $(OUT)/lguvi
	$(CLI) stats --data $(DATA)
	$(CLI) score --data $(DATA) --split val_seen --method teacher --json $(OUT)/teacher_val_seen.json

test: setup test-rust test-python ## Every test: Rust (unit, integration, property) and Python (reference parity)

test-rust:
	cargo test --workspace --release --locked

test-python:
	RACO_CLI=$(CURDIR)/$(CLI) RACO_PY_REQUIRED=1 PYTHONPATH=$(CURDIR)/python/training $(PYTHON) -m pytest

bench: setup ## LG-UVI build + score at --scale 1 vs the Python reference; RACO online eval of test_unseen at --scale 1
	cargo bench --locked -p lguvi-core --bench build_score
	cargo bench --locked -p raco-runtime --bench online_eval

FUZZ_SECONDS ?= 60
fuzz: ## Fuzz every input parser for FUZZ_SECONDS each, one core (nightly + cargo-fuzz; docs/fuzzing.md)
	fuzz/run.sh $(FUZZ_SECONDS)

SCALES ?= 0.1 0.3 1 3 10
scale: setup ## Peak RSS and wall time of synth/build/score/eval at SCALES (docs/scale.md)
	$(PYTHON) python/tools/scale_report.py --scales $(SCALES) --work $(OUT)/scale --json $(OUT)/scale.json

fmt: ## Format the Rust code
	cargo fmt --all

lint: ## rustfmt check and clippy
	cargo fmt --all -- --check
	cargo clippy --workspace --all-targets --locked -- -D warnings

clean:
	rm -rf target $(OUT) $(DATA)
