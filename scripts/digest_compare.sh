#!/usr/bin/env bash
# Runs a digest example on an export of commit REV (the example copied in,
# so it may be newer than REV) and on the working tree, and compares the
# two outputs line by line. The two wrappers name what is digested:
# scripts/sim_digest_compare.sh (simulator states) and
# scripts/recall_digest_compare.sh (the planner's reports and plans).
#
#   scripts/digest_compare.sh PACKAGE EXAMPLE_FILE WHAT REV [ARGS...]
#
# PACKAGE: the cargo package of the example; EXAMPLE_FILE: its path in the
# repository; WHAT: how the summary line names the digests; ARGS: passed
# to the example. REV_TARGET_DIR, if set, is the target directory of REV's
# build (kept between runs, so that comparing with one commit after another
# rebuilds only what changed); by default a fresh one in the temporary copy.
set -euo pipefail
package=${1:?usage: scripts/digest_compare.sh PACKAGE EXAMPLE_FILE WHAT REV [ARGS...]}
file=${2:?example file}
what=${3:?what the digests are}
rev=${4:?commit to compare with}
shift 4
root=$(git rev-parse --show-toplevel)
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
git -C "$root" archive "$rev" | tar -x -C "$tmp"
mkdir -p "$tmp/$(dirname "$file")"
cp "$root/$file" "$tmp/$file"
example=$(basename "$file" .rs)
run_in() {
  local dir=$1 target=$2
  shift 2
  (cd "$dir" && CARGO_TARGET_DIR="$target" cargo run -q --release -p "$package" \
    --example "$example" -- "$@")
}
run_in "$tmp" "${REV_TARGET_DIR:-$tmp/target}" "$@" > "$tmp/rev.txt"
run_in "$root" "${CARGO_TARGET_DIR:-$root/target}" "$@" > "$tmp/here.txt"
lines=$(wc -l < "$tmp/here.txt")
if cmp -s "$tmp/rev.txt" "$tmp/here.txt"; then
  echo "identical to $rev: $lines $what"
else
  echo "differs from $rev:"
  diff "$tmp/rev.txt" "$tmp/here.txt" | head -5
  exit 1
fi
