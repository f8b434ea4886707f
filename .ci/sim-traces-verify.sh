#!/usr/bin/env bash
# The committed sim_trace fixtures are what the real highway-env does: the
# recorder rebuilds each from its JSON input with highway-env's own classes
# and replays it.
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m pip install --quiet --disable-pip-version-check "highway-env==1.12.2"
SDL_VIDEODRIVER=dummy python3 fixtures/record_sim_trace.py --verify fixtures/sim_trace
