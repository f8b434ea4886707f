#!/usr/bin/env bash
# The Python client of ctrail's shared-memory interface (adapters/python):
# its ctypes mirrors against the layouts the Rust side writes, its minimal
# client and a refusal against `ctrail serve`, a lock-step episode equal to
# ctrail-controller's bit for bit, and the real highway-env driven over
# iceoryx2 equal to the JSON-lines bridge. Uses the debug binaries that
# `cargo test --workspace` built (CTRAIL_BIN_DIR to point elsewhere).
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m pip install --quiet --disable-pip-version-check "iceoryx2==0.10.0" "highway-env==1.12.2"
# The whole workspace, as the tests built it (a -p build would rebuild
# with other features); the Rust side of the layout check is one of those tests.
cargo build -q --workspace --bins
SDL_VIDEODRIVER=dummy python3 -m unittest discover -s adapters/python/tests -p "test_*.py" -v
