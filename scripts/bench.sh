#!/usr/bin/env bash
# Benchmark one scenario (default: paper, 200 s simulated) in the distributed and composed
# ROS 2 layouts and in the middleware-free numeric kernel: real-time factors, wall and CPU
# time, peak memory, lost messages. `scripts/bench.sh --help` lists the options.
set -euo pipefail
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck source=scripts/env.sh
. "$REPO/scripts/env.sh"
exec python -m gw_dynamics.bench "$@"
