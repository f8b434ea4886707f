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
exec "$(dirname "$0")/digest_compare.sh" ctrail-host host/examples/recall_digest.rs \
  "cycle digests ($seeds seeds, up to $cycles cycles, 4 scenarios, seen, unseen and aggressive)" \
  "$rev" digest "$seeds" "$cycles"
