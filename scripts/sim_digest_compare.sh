#!/usr/bin/env bash
# Checks that the simulator's states are bit for bit those of commit REV:
# runs core/examples/sim_digest.rs on an export of REV (the example copied
# in) and on the working tree, and compares the digests line by line.
#
#   scripts/sim_digest_compare.sh REV [SEEDS] [STEPS]     (defaults 400, 25)
set -euo pipefail
rev=${1:?usage: scripts/sim_digest_compare.sh REV [SEEDS] [STEPS]}
seeds=${2:-400}
steps=${3:-25}
root=$(git rev-parse --show-toplevel)
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
git -C "$root" archive "$rev" | tar -x -C "$tmp"
mkdir -p "$tmp/core/examples"
cp "$root/core/examples/sim_digest.rs" "$tmp/core/examples/"
run() {
  (cd "$1" && CARGO_TARGET_DIR="$2" cargo run -q --release -p ctrail-core \
    --example sim_digest -- "$seeds" "$steps")
}
run "$tmp" "$tmp/target" > "$tmp/rev.txt"
run "$root" "${CARGO_TARGET_DIR:-$root/target}" > "$tmp/here.txt"
lines=$(wc -l < "$tmp/here.txt")
if cmp -s "$tmp/rev.txt" "$tmp/here.txt"; then
  echo "identical to $rev: $lines step digests ($seeds seeds, $steps steps, 4 scenarios, seen and unseen)"
else
  echo "differs from $rev:"
  diff "$tmp/rev.txt" "$tmp/here.txt" | head -5
  exit 1
fi
