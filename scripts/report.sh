#!/usr/bin/env bash
# Report of a run from its bag: the paper's Figs 9-11 and Table 2, the estimator comparison,
# point-ahead angles, acquisition timeline -> RUN/report/*.png and RUN/report/report.md.
#   scripts/report.sh RUN_DIR [--recompute] [--spacecraft a]
set -euo pipefail
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck source=scripts/env.sh
. "$REPO/scripts/env.sh"
exec python -m gw_navigation.evaluation.report "$@"
