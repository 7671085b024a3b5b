#!/usr/bin/env bash
# Run the whole gw-pointing test suite: unit tests of every package (gw_*/test) and the
# integration tests (tests/) that start real nodes through scripts/run.sh and the other
# scripts. .ci/run calls it. ~1020 tests, 25-40 min on 2 cores.
#
#   scripts/test.sh                       the whole suite: the unit tests on every core
#                                         (pytest-xdist), then the integration tests one
#                                         at a time (each starts its own processes)
#   scripts/test.sh -k codec              pytest arguments are passed on (-k, -x, PATH, ...)
#   scripts/test.sh gw_navigation/test    one package's unit tests (seconds to minutes)
#   scripts/test.sh --pytest-help         pytest's own options
#   scripts/test.sh --help                this text
#
# Exit status: pytest's (0 all passed; 1 a test failed; 2 interrupted; 4 bad usage;
# 5 no test collected); for the whole suite the first phase's that is not 0.
set -euo pipefail
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
case "${1:-}" in
  -h|--help) sed -n '2,/^set -euo/{/^set -euo/d;s/^# \{0,1\}//;p}' "${BASH_SOURCE[0]}"; exit 0 ;;
  --pytest-help) shift; set -- --help "$@" ;;
esac
# shellcheck source=scripts/env.sh
. "$REPO/scripts/env.sh"
cd "$REPO"
export ROS_LOG_DIR="$REPO/.cache/test_ros_log"
if [ $# -gt 0 ]; then
  exec python -m pytest "$@"
fi
rc=0
python -m pytest -n "$(nproc)" gw_dynamics/test gw_navigation/test gw_dfacs/test || rc=$?
case $rc in 0|1) ;; *) exit $rc ;; esac        # interrupted or broken: stop here
rc2=0
# the slowest integration tests are listed at the end: the suite has a budget (README)
python -m pytest --durations=12 tests || rc2=$?
[ $rc != 0 ] && exit $rc
exit $rc2
