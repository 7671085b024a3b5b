#!/usr/bin/env bash
# Replay a recorded bag into live nodes and compare their outputs with the recording:
#   scripts/replay.sh BAG --nodes navigation,dfacs [--spacecraft a] --out DIR [-p NAME:=VALUE]
# `scripts/replay.sh --help` lists the options.
set -euo pipefail
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck source=scripts/env.sh
. "$REPO/scripts/env.sh"
exec python -m gw_dynamics.runner.replay_cli "$@"
