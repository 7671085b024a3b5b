#!/usr/bin/env bash
# Run a gw-pointing scenario (default: the reference paper's three-spacecraft closed loop,
# 4000 s at 0.1 s) and record it. `scripts/run.sh --help` lists the options.
set -euo pipefail
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck source=scripts/env.sh
. "$REPO/scripts/env.sh"
exec python -m gw_dynamics.runner.run_cli "$@"
