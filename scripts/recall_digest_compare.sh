#!/usr/bin/env bash
# Checks that the planner's outputs are bit for bit those of commit REV:
# runs host/examples/recall_digest.rs on an export of REV (the example
# copied in) and on the working tree, and compares the digests line by line.
# Each line digests one cycle's TrustReport, Plan and the feasibility c_kin
# of every action (floats as bits); the run also steps the simulator, so a
# change of state shows too.
#
#   scripts/recall_digest_compare.sh REV [SEEDS] [CYCLES]     (defaults 200, 3)
set -euo pipefail
rev=${1:?usage: scripts/recall_digest_compare.sh REV [SEEDS] [CYCLES]}
seeds=${2:-200}
cycles=${3:-3}
root=$(git rev-parse --show-toplevel)
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
git -C "$root" archive "$rev" | tar -x -C "$tmp"
mkdir -p "$tmp/host/examples"
cp "$root/host/examples/recall_digest.rs" "$tmp/host/examples/"
run() {
  (cd "$1" && CARGO_TARGET_DIR="$2" cargo run -q --release -p ctrail-host \
    --example recall_digest -- digest "$seeds" "$cycles")
}
run "$tmp" "$tmp/target" > "$tmp/rev.txt"
run "$root" "${CARGO_TARGET_DIR:-$root/target}" > "$tmp/here.txt"
lines=$(wc -l < "$tmp/here.txt")
if cmp -s "$tmp/rev.txt" "$tmp/here.txt"; then
  echo "identical to $rev: $lines cycle digests ($seeds seeds, up to $cycles cycles, 4 scenarios, seen, unseen and aggressive)"
else
  echo "differs from $rev:"
  diff "$tmp/rev.txt" "$tmp/here.txt" | head -5
  exit 1
fi
