#!/usr/bin/env bash
# Monte Carlo of the paper's estimator metrics (e_m, e_e, ERR of eq 44, NEES, control error)
# over run seeds: scripts/campaign.sh with the Monte Carlo's defaults (scenario paper,
# 20 seeds x 1000 s, 2 workers, output runs/monte_carlo_SCENARIO_TIME/; --seeds N is
# --runs N, --jobs J is --workers J). `scripts/monte_carlo.sh --help` lists the options.
set -euo pipefail
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck source=scripts/env.sh
. "$REPO/scripts/env.sh"
exec python -m gw_navigation.evaluation.monte_carlo "$@"
