#!/usr/bin/env bash
# Benchmark one scenario (default: paper, 200 s simulated) in the spacecraft, distributed and
# composed ROS 2 layouts and in the middleware-free numeric kernel: real-time factors, wall and CPU
# time, peak memory, lost messages. `scripts/bench.sh --help` lists the options.
# `scripts/bench.sh --mcap-writer` instead compares gw-pointing's MCAP writer with the mcap
# library's (us per message; gw_dynamics/bag/writer_bench.py).
set -euo pipefail
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck source=scripts/env.sh
. "$REPO/scripts/env.sh"
if [ "${1:-}" = "--mcap-writer" ]; then
  shift
  exec python -m gw_dynamics.bag.writer_bench "$@"
fi
exec python -m gw_dynamics.runner.bench "$@"
