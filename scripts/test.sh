#!/usr/bin/env bash
# Run the whole gw-pointing test suite: unit tests of every package and the integration
# tests that start real nodes through scripts/run.sh. Extra arguments go to pytest
# (e.g. scripts/test.sh -k codec, scripts/test.sh -x).
set -euo pipefail
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck source=scripts/env.sh
. "$REPO/scripts/env.sh"
cd "$REPO"
export ROS_LOG_DIR="$REPO/.cache/test_ros_log"
exec python -m pytest "$@"
