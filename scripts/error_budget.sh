#!/usr/bin/env bash
# Error budget of the attitude estimate: the scenario's closed loop (numeric kernel) with each
# error source alone and all together -> mean |estimation error| per axis and its share.
# Default: paper_dispersed, seeds 1-3, 4000 s, spacecraft a, 2 jobs, output
# runs/error_budget_TIME/error_budget.{json,md}. `scripts/error_budget.sh --help` lists the options.
set -euo pipefail
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck source=scripts/env.sh
. "$REPO/scripts/env.sh"
exec python -m gw_navigation.evaluation.error_budget "$@"
