# Targets mirror CI. `make help` lists them.
PYTHON ?= python3
CLI := target/release/raco-cli
DATA := data/embedded
OUT := out

.PHONY: help setup setup-run cli run demo train train-all train-disc seeds seeds-all seeds-learned seeds-disc results-all train-backbone train-backbone-seeds results reproduce test test-rust test-python test-types bench fuzz scale fmt lint clean

help: ## List the targets
	@grep -E '^[a-z-]+:.*## ' $(MAKEFILE_LIST) | awk -F':.*## ' '{printf "  make %-12s %s\n", $$1, $$2}'

# Two levels. `setup-run` is what the main job needs: the ONNX Runtime library (the onnxruntime
# wheel, python/requirements-run.txt) and one release build of raco-cli. `setup` adds the rest:
# the test and training packages (python/requirements.txt includes requirements-{test,train}.txt),
# the raco_py bindings and raco_training.
# raco_py is installed as users install it: `pip install .` (the root pyproject.toml, maturin).
# No build isolation: maturin comes from requirements-test.txt, so pip downloads nothing more.
# It builds in the same target/ as the CLI and `cargo test`: crates/workspace-hack gives the three
# builds one feature set, so maturin compiles only pyo3, numpy and raco-py (about 30 s) on top of
# the CLI's build, and `cargo test` only the tests and their dev-dependencies. (pyo3 itself is
# built twice in turn: maturin sets PYO3_BUILD_EXTENSION_MODULE, which changes how it links.)
cli: ## Build the CLI (release): target/release/raco-cli
	cargo build --release --locked -p raco-cli

setup-run: cli ## Only what `make run` / `make reproduce` need: onnxruntime (pip) and the CLI
	$(PYTHON) -m pip install --quiet --disable-pip-version-check -r python/requirements-run.txt -c python/constraints.txt

setup: setup-run ## Everything: also the test and training packages, raco_py and raco_training
	$(PYTHON) -m pip install --quiet --disable-pip-version-check -r python/requirements.txt -c python/constraints.txt
	$(PYTHON) -m pip install --quiet --disable-pip-version-check --no-build-isolation --force-reinstall --no-deps .
	$(PYTHON) -m pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation -e python/training

# PYTHON is passed on: the CLI finds ONNX Runtime in that interpreter's onnxruntime wheel.
run: setup-run ## The main job: RACO online on test_unseen of the embedded dataset, with the committed bundle
	PYTHON=$(PYTHON) $(CLI) eval --split test_unseen --json $(OUT)/eval_test_unseen.json

# models/disc/embedded's torch and onnx (python/constraints-embedded.txt), installed beside the
# pinned rest into one folder that goes first on PYTHONPATH for its fit alone (about 5 GB, once).
# EMBEDDED_PINS holds the pins alone (no comments) and is rewritten only when they change, so an
# edit of constraints.txt's comments does not reinstall the folder.
EMBEDDED_ENV := target/train-embedded
EMBEDDED_PINS := $(EMBEDDED_ENV).pins.txt
$(EMBEDDED_PINS): python/constraints.txt python/constraints-embedded.txt
	mkdir -p target
	grep -v -E '^(torch|onnx)==' python/constraints.txt | grep -E '^[a-z]' > $@.new
	grep -E '^[a-z]' python/constraints-embedded.txt >> $@.new
	if cmp -s $@.new $@; then rm $@.new; else mv $@.new $@; fi
$(EMBEDDED_ENV)/.installed: $(EMBEDDED_PINS) | setup
	rm -rf $(EMBEDDED_ENV) && mkdir -p $(EMBEDDED_ENV)
	$(PYTHON) -m pip install --quiet --disable-pip-version-check --target $(EMBEDDED_ENV) torch onnx -c $(EMBEDDED_PINS)
	touch $@
# The compiled-in simulator is sim_hett_camera.toml (Stage 2 through the shared camera model);
# sim_hett.toml is the same simulator with the yaw-free disc, the default until 2026-12-24, whose
# bundles are kept under models/disc (docs/raco.md "Stage 2's view").
DISC_PARAMS = crates/raco-runtime/data/sim_hett.toml
# torch picks its CPU kernels by the instruction set it finds; the committed bundles were trained
# on AVX2 machines, and on an AVX-512 one a plain retrain gives another selector (its losses differ
# from the first epoch at 1e-4) and so other models wherever the selector's output is a feature
# (boundary gate, terminal scorer, verifier). These cap torch's kernels at AVX2 (each sets the
# highest instruction set its library may use, so on an AVX2 CPU they change nothing): on the
# AVX-512 machine of 2026-12-24 the selector then came back byte for byte, and the three models
# after it with float-level differences only, the same thresholds and the same test_unseen flights
# (docs/raco.md, "Training a bundle"). Not yet checked for the learned backbone's training.
TORCH_ISA = ATEN_CPU_CAPABILITY=avx2 ONEDNN_MAX_CPU_ISA=AVX2 MKL_ENABLE_INSTRUCTIONS=AVX2
RACO_TRAINING = $(TORCH_ISA) $(PYTHON) -m raco_training
FIT = PYTHONPATH=python/training $(RACO_TRAINING) fit --embedded-scale 1

train: setup ## Retrain the embedded dataset's bundle into models/embedded (world 0, training seed 17, scale-1 Train Seen)
	$(FIT) --out models/embedded

# World seeds 0-2 x training seeds 17, 18; w0-t17 is models/embedded (`make train`), not trained twice.
SEED_BUNDLES = w0-t18 w1-t17 w1-t18 w2-t17 w2-t18

train-all: setup ## Retrain every bundle of `raco-cli seeds`: models/embedded and models/seeds/w{W}-t{T} (world seed W, training seed T; scale-1 Train Seen)
	$(FIT) --out models/embedded
	for b in $(SEED_BUNDLES); do w=$${b#w}; w=$${w%%-*}; t=$${b##*-t}; \
	  $(FIT) --embedded-seed $$w --seed $$t --out models/seeds/$$b || exit 1; done

comma := ,
space := $(subst ,, )
DISC_BUNDLES = models/disc/embedded $(addprefix models/disc/seeds/,$(SEED_BUNDLES))

# models/disc/embedded with the torch and onnx it was trained with (python/constraints-embedded.txt).
train-disc: setup $(EMBEDDED_ENV)/.installed ## Retrain the bundles for the disc Stage-2 view (sim_hett.toml): models/disc/embedded and models/disc/seeds/w{W}-t{T}
	PYTHONPATH=$(EMBEDDED_ENV):python/training $(RACO_TRAINING) fit --embedded-scale 1 --sim-params $(DISC_PARAMS) --out models/disc/embedded
	for b in $(SEED_BUNDLES); do w=$${b#w}; w=$${w%%-*}; t=$${b##*-t}; \
	  $(FIT) --sim-params $(DISC_PARAMS) --embedded-seed $$w --seed $$t --out models/disc/seeds/$$b || exit 1; done

seeds: setup-run ## The multi-seed headline: out/seeds/seeds.{md,json} (world x simulator x training seeds at scale 1)
	PYTHON=$(PYTHON) $(CLI) seeds --out $(OUT)/seeds

SEEDS_ALSO = pre-only,boundary-only,pre+boundary,full-no-type-filter,full+confirm,nearest-type,nearest-type+geometry-terminal

seeds-all: setup-run ## The same grid with every ablation, full+confirm and the map-aware heuristics: out/seeds-all/seeds.{md,json} (world seed 0 alone, a third of it, took 128.85 s on 2 cores)
	PYTHON=$(PYTHON) $(CLI) seeds --also $(SEEDS_ALSO) --out $(OUT)/seeds-all

seeds-disc: setup-run ## make seeds-all's grid with the disc Stage-2 view (sim_hett.toml) and the bundles trained for it: out/seeds-disc/seeds.{md,json}
	PYTHON=$(PYTHON) $(CLI) seeds --sim-params $(DISC_PARAMS) --bundles $(subst $(space),$(comma),$(DISC_BUNDLES)) --also $(SEEDS_ALSO) --out $(OUT)/seeds-disc

SEEDS_LEARNED_ALSO = full+confirm,nearest-type+geometry-terminal
seeds-learned: setup-run ## The grid with the learned backbones (models/learned-hett, models/learned-seeds/w*), each with its own bundles: out/seeds-learned/seeds.{md,json}
	PYTHON=$(PYTHON) $(CLI) seeds --backbone learned --also $(SEEDS_LEARNED_ALSO) --out $(OUT)/seeds-learned

train-backbone: setup ## Retrain the learned backbone (models/learned-hett, on scale-1 Train Seen) and the RACO bundles trained for it (its raco/ and raco-t18/, training seeds 17 and 18)
	$(RACO_TRAINING) train-backbone --out models/learned-hett --embedded-scale 1
	$(RACO_TRAINING) fit --backbone learned:models/learned-hett --embedded-scale 1 --out models/learned-hett/raco
	$(RACO_TRAINING) fit --backbone learned:models/learned-hett --embedded-scale 1 --seed 18 --out models/learned-hett/raco-t18

train-backbone-seeds: setup ## Retrain the learned backbones of world seeds 1 and 2 (models/learned-seeds/wW) and the RACO bundles of each (its raco/ and raco-t18/)
	for w in 1 2; do \
	  $(RACO_TRAINING) train-backbone --out models/learned-seeds/w$$w --embedded-scale 1 --embedded-seed $$w || exit 1; \
	  $(RACO_TRAINING) fit --backbone learned:models/learned-seeds/w$$w --embedded-scale 1 --embedded-seed $$w --out models/learned-seeds/w$$w/raco || exit 1; \
	  $(RACO_TRAINING) fit --backbone learned:models/learned-seeds/w$$w --embedded-scale 1 --embedded-seed $$w --seed 18 --out models/learned-seeds/w$$w/raco-t18 || exit 1; done

reproduce: setup-run ## Every paper table and figure and the seeds grid: out/reproduce/report.{md,json,html}, seeds.json, figures/ (cached runs reused; the grid is not cached)
	PYTHON=$(PYTHON) $(CLI) reproduce --seeds --out $(OUT)/reproduce

results: reproduce ## Regenerate the README's results tables from out/reproduce/report.json (and out/seeds-all, if there)
	$(PYTHON) python/tools/results_table.py --report $(OUT)/reproduce/report.json --seeds-all $(OUT)/seeds-all/seeds.md

results-all: ## make results with the every-variant grid of make seeds-all first (in that order, also under -j)
	$(MAKE) seeds-all && $(MAKE) results

demo: cli ## LG-UVI alone: synth, build, stats, teacher score
	$(CLI) synth --force --out $(DATA)
	$(CLI) build --data $(DATA) --out $(OUT)/lguvi
	$(CLI) stats --data $(DATA)
	$(CLI) score --data $(DATA) --split val_seen --method teacher --json $(OUT)/teacher_val_seen.json

test: setup test-rust test-python test-types ## Every test: Rust (unit, integration, property), Python (reference parity, doctests, docs), stubs

test-rust:
	cargo test --workspace --release --locked

test-python:
	RACO_CLI=$(CURDIR)/$(CLI) RACO_PY_REQUIRED=1 PYTHONPATH=$(CURDIR)/python/training $(PYTHON) -m pytest

# The installed raco_py's stubs against its native module, and mypy --strict over raco_py and a
# typed usage file (raco_training is not annotated for --strict).
test-types: ## raco_py's stubs against the installed module (stubtest) and mypy --strict
	$(PYTHON) -m mypy.stubtest raco_py --allowlist crates/raco-py/stubtest-allowlist.txt
	$(PYTHON) -m mypy --strict --cache-dir target/mypy -p raco_py
	$(PYTHON) -m mypy --strict --cache-dir target/mypy tests/python/typing_usage.py

# BENCH_ARGS passes options to the script (--repeats, --reproduce-repeats 0, --scale, --threads).
bench: setup ## End-to-end eval/score/build/reproduce at --scale 1, the Python reference, the runtime loop: out/bench/bench.json
	PYTHON=$(PYTHON) $(PYTHON) python/tools/bench_report.py --out $(OUT)/bench $(BENCH_ARGS)

FUZZ_SECONDS ?= 60
fuzz: ## Fuzz every input parser for FUZZ_SECONDS each, one core (nightly + cargo-fuzz; docs/fuzzing.md)
	fuzz/run.sh $(FUZZ_SECONDS)

SCALES ?= 0.1 0.3 1 3 10
scale: setup ## Peak RSS and wall time of synth/build/score/eval at SCALES (docs/scale.md)
	$(PYTHON) python/tools/scale_report.py --scales $(SCALES) --work $(OUT)/scale --json $(OUT)/scale.json

fmt: ## Format the Rust code
	cargo fmt --all

lint: ## rustfmt check, clippy and rustdoc (no broken or private intra-doc link)
	cargo fmt --all -- --check
	cargo clippy --workspace --all-targets --locked -- -D warnings
	RUSTDOCFLAGS="-D warnings" cargo doc --workspace --no-deps --locked

clean:
	rm -rf target $(OUT) $(DATA)
