#!/usr/bin/env bash
# Offline H-infinity design of the DFACS attitude and MOSA2 loops (gw_dfacs.design.synthesis).
#   scripts/synthesize_hinf.sh            re-synthesise, verify, write gw_dfacs/config/controller.yaml
#   scripts/synthesize_hinf.sh --check    re-synthesise and compare with the committed file
#   scripts/synthesize_hinf.sh --help     options
# Exit status 1 when the synthesis fails, a requirement is missed or (--check) the file differs.
set -euo pipefail
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck source=scripts/env.sh
. "$REPO/scripts/env.sh"
cd "$REPO"
exec python -m gw_dfacs.design.synthesis "$@"
