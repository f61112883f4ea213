#!/bin/bash
# Issue 16's measurement: base, full and full+confirm on val_unseen and test_unseen at embedded scale 1,
# scored under the claim protocol and the post-hoc rule, paired deltas by raco-cli compare.
set -e
CLI=${CLI:-target/release/raco-cli}
BUNDLE=${BUNDLE:-models/embedded}
OUT=${OUT:-out/confirm}
# e.g. EXTRA="--backbone learned:models/learned-hett" with BUNDLE=models/learned-hett/raco
EXTRA=${EXTRA:-}
mkdir -p $OUT
for split in val_unseen test_unseen; do
  for v in base full full+confirm; do
    $CLI eval -q --embedded-scale 1 --split $split --variant $v --bundle $BUNDLE $EXTRA --runs $OUT/$split.$v.jsonl --json $OUT/$split.$v.eval.json > $OUT/$split.$v.eval.txt
    for a in claim rule; do
      $CLI score -q --embedded-scale 1 --split $split --trajectories $OUT/$split.$v.jsonl --method raco-$v --association $a --json $OUT/$split.$v.$a.json > /dev/null
    done
  done
  for a in claim rule; do
    $CLI compare $OUT/$split.full.$a.json $OUT/$split.full+confirm.$a.json > $OUT/$split.confirm_vs_full.$a.txt
    $CLI compare $OUT/$split.base.$a.json $OUT/$split.full+confirm.$a.json > $OUT/$split.confirm_vs_base.$a.txt
    $CLI compare $OUT/$split.base.$a.json $OUT/$split.full.$a.json > $OUT/$split.full_vs_base.$a.txt
  done
done
