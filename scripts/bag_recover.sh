#!/usr/bin/env bash
# Recover the bag of a run that was killed (SIGKILL, crash): merge the readable part of
# its per-node shards into RUN_DIR/bag.   scripts/bag_recover.sh RUN_DIR
set -euo pipefail
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck source=scripts/env.sh
. "$REPO/scripts/env.sh"
exec python -m gw_dynamics.runner.recover_cli "$@"
