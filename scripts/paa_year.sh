#!/usr/bin/env bash
# Point-ahead angles of the six optical benches over a year (reference paper sec. 3.2, Fig. 5):
# writes DIR/paa.csv, paa.png, paa_stats.json, paa_stats.md. `scripts/paa_year.sh --help`
# lists the options (e.g. --out DIR --days 365.25 --step-s 3600).
set -euo pipefail
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck source=scripts/env.sh
. "$REPO/scripts/env.sh"
exec python -m gw_navigation.evaluation.paa_year "$@"
