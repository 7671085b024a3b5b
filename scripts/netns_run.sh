#!/usr/bin/env bash
# Run a scenario split over four hosts, each a network namespace of this machine (universe:
# link delay + recorder; spacecraft A, B, C), over DDS on a bridge; needs root:
#   scripts/netns_run.sh [run.sh options] [--latency-ms N] [--cut-host HOST --cut-at-s T] --out DIR
# `scripts/netns_run.sh --help` lists the options.
set -euo pipefail
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck source=scripts/env.sh
. "$REPO/scripts/env.sh"
exec python -m gw_dynamics.runner.netns_cli "$@"
