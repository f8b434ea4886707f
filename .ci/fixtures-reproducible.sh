#!/usr/bin/env bash
# The independent Python reference regenerates the committed fixtures
# byte for byte (same seed), so they are what its source says; so does the
# generator of the sample dataset recordings.
set -euo pipefail
cd "$(dirname "$0")/.."
out=$(mktemp -d)
python3 fixtures/generate.py --seed 7 --out "$out" >/dev/null
status=0
for kind_dir in "$out"/*/; do
  kind=$(basename "$kind_dir")
  if ! diff -r -q "$kind_dir" "fixtures/$kind" >/dev/null; then
    echo "fixtures/$kind differs from what generate.py writes:"; diff -r -q "$kind_dir" "fixtures/$kind" || true
    status=1
  fi
done
rm -rf "$out"
[ $status -eq 0 ] && echo "fixtures reproduce from fixtures/generate.py --seed 7"

# The sample highD and rounD recordings, from their own generator.
out=$(mktemp -d)
python3 fixtures/datasets/make_samples.py --out "$out"
for kind in highd round; do
  if ! diff -r -q "$out/$kind" "fixtures/datasets/$kind" >/dev/null; then
    echo "fixtures/datasets/$kind differs from what make_samples.py writes:"
    diff -r -q "$out/$kind" "fixtures/datasets/$kind" || true
    status=1
  fi
done
rm -rf "$out"
[ $status -eq 0 ] && echo "sample recordings reproduce from fixtures/datasets/make_samples.py"
exit $status
