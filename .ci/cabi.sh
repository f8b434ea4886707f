#!/usr/bin/env bash
# The C ABI (adapters/cabi): its layout tests and clippy, the static library
# for the host and for thumbv7em-none-eabihf (the Cortex-M4F of ECUs), and
# the C smoke test linked against the host library, compiled with
# -Wall -Wextra -Werror and run.
set -euo pipefail
cd "$(dirname "$0")/../adapters/cabi"
cargo fmt --check
cargo test --lib
cargo clippy --lib --tests -- -D warnings
cargo build --release
cargo build --release --target thumbv7em-none-eabihf
ls -l target/thumbv7em-none-eabihf/release/libctrail_cabi.a
cc -std=c11 -Wall -Wextra -Werror -pthread -Iinclude tests/smoke.c target/release/libctrail_cabi.a -lm -o target/smoke
./target/smoke
