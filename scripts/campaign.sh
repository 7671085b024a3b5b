#!/usr/bin/env bash
# A dispersion campaign: N runs of a scenario (default paper_dispersed), each run one task on
# Dask distributed — a LocalCluster of one worker per core, or an existing cluster with
# --scheduler tcp://HOST:8786 (see scripts/dask.sh). Results land in DIR/runs/ as runs finish;
# the same command resumes. `scripts/campaign.sh --help` lists the options.
set -euo pipefail
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck source=scripts/env.sh
. "$REPO/scripts/env.sh"
exec python -m gw_navigation.evaluation.campaign "$@"
