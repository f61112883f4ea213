#!/usr/bin/env bash
# Runs cargo-fuzz targets one after another, each on one core for a time budget, and prints
# what each reached. Usage: fuzz/run.sh SECONDS [TARGET...]   (default: every target)
#   SECONDS may be one number for all targets, or TARGET=SECONDS pairs replace the list.
# Logs go to fuzz/logs/<target>.log, new corpus entries to fuzz/corpus/<target>/, crashes to
# fuzz/artifacts/<target>/. Needs a nightly toolchain and cargo-fuzz (`cargo install cargo-fuzz`).
set -euo pipefail
cd "$(dirname "$0")/.."
ALL="objects_json processed_descriptions split_file trajectory_jsonl citynav_result_json manifest backbone_jsonl perturb_spec appearance mcap"
secs=${1:?usage: fuzz/run.sh SECONDS [TARGET|TARGET=SECONDS ...]}
shift
targets=("$@")
[ ${#targets[@]} -eq 0 ] && read -r -a targets <<<"$ALL"
mkdir -p fuzz/logs
# One core: one libFuzzer process and a one-thread rayon pool inside it.
export RAYON_NUM_THREADS=1
cargo +nightly fuzz build -s none -a >/dev/null
printf '%-24s %8s %12s %8s %8s %8s %8s %8s\n' target secs execs exec/s cov ft corpus crashes
for spec in "${targets[@]}"; do
  t=${spec%%=*}
  s=$secs
  [ "$spec" != "$t" ] && s=${spec#*=}
  log=fuzz/logs/$t.log
  mkdir -p "fuzz/corpus/$t" "fuzz/artifacts/$t"
  # -fork=1 with -ignore_crashes keeps going after a crash (each is saved under artifacts/).
  cargo +nightly fuzz run -s none -a "$t" "fuzz/corpus/$t" -- \
    -fork=1 -ignore_crashes=1 -ignore_timeouts=1 -ignore_ooms=1 \
    -max_total_time="$s" -timeout=10 -rss_limit_mb=2048 -dict="fuzz/dict/$t.dict" \
    -artifact_prefix="fuzz/artifacts/$t/" -print_final_stats=1 >"$log" 2>&1 || true
  last=$(grep -E '^#[0-9]+: cov: ' "$log" | tail -1)
  execs=$(sed -E 's/^#([0-9]+):.*/\1/' <<<"$last")
  cov=$(sed -E 's/.* cov: ([0-9]+).*/\1/' <<<"$last")
  ft=$(sed -E 's/.* ft: ([0-9]+).*/\1/' <<<"$last")
  eps=$(sed -E 's/.* exec\/s: ([0-9]+).*/\1/' <<<"$last")
  crashes=$(find "fuzz/artifacts/$t" -type f -name 'crash-*' | wc -l)
  corpus=$(find "fuzz/corpus/$t" -type f | wc -l)
  printf '%-24s %8s %12s %8s %8s %8s %8s %8s\n' "$t" "$s" "${execs:-?}" "${eps:-?}" "${cov:-?}" "${ft:-?}" "$corpus" "$crashes"
done
