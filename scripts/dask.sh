#!/usr/bin/env bash
# Dask's own command line (`dask scheduler`, `dask worker ADDRESS`, ...) in the gw-pointing
# environment, for a campaign cluster started by hand (scripts/campaign.sh --scheduler):
#
#   scripts/dask.sh scheduler                                  on one host: prints tcp://HOST:8786
#   scripts/dask.sh worker tcp://HOST:8786 --nworkers 2 --nthreads 1     on every host
#
# Each host needs a checkout of the same revision (a worker of other code refuses the runs).
# Exit status: dask's.
set -euo pipefail
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
case "${1:-}" in
  -h|--help|"") sed -n '2,/^set -euo/{/^set -euo/d;s/^# \{0,1\}//;p}' "${BASH_SOURCE[0]}"
                [ -n "${1:-}" ] && exit 0 || exit 2 ;;
esac
# shellcheck source=scripts/env.sh
. "$REPO/scripts/env.sh"
exec dask "$@"
