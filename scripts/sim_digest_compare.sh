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
exec "$(dirname "$0")/digest_compare.sh" ctrail-core core/examples/sim_digest.rs \
  "step digests ($seeds seeds, $steps steps, 4 scenarios, seen and unseen)" \
  "$rev" "$seeds" "$steps"
