#!/usr/bin/env bash
# Builds tests/nostd-link (no std, no allocator, no libc, its own _start),
# runs it, and checks that the controls fail to link as they must. Its
# panic handler calls an undefined symbol: the link proves that no panic is
# reachable from what the binary calls in the core.
set -euo pipefail
cd "$(dirname "$0")/../tests/nostd-link"
cargo build --release
./target/release/ctrail-nostd-link
if ldd ./target/release/ctrail-nostd-link >/dev/null 2>&1; then
  echo "the bare binary is dynamically linked"; exit 1
fi

control() {
  local feature=$1 want=$2 log
  log=$(mktemp)
  if cargo build --release --features "$feature" >"$log" 2>&1; then
    echo "control $feature linked, but must not"; exit 1
  fi
  if ! grep -q "$want" "$log"; then
    echo "control $feature failed for another reason:"; cat "$log"; exit 1
  fi
  echo "control $feature fails as it must: $want"
  rm -f "$log"
}
control control-alloc "no global memory allocator found"
control control-std "duplicate lang item"
# The panic handler calls an undefined symbol, so one reachable panic
# (an index the optimiser cannot see) must fail the link.
control control-panic "undefined symbol: ctrail_panic_is_reachable"
