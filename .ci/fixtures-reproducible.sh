#!/usr/bin/env bash
# The independent Python reference regenerates the committed fixtures
# byte for byte (same seed), so they are what its source says.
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
exit $status
