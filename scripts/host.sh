#!/usr/bin/env bash
# Carry one host of a run over hosts that starts its part itself ("launcher: join" in the
# host plan): join the coordinator, run the processes it places here, send their files back.
#   scripts/host.sh --join ADDRESS:PORT --host NAME --key-file FILE [--workdir DIR]
#   scripts/host.sh --make-key FILE
# `scripts/host.sh --help` lists the options.
set -euo pipefail
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck source=scripts/env.sh
. "$REPO/scripts/env.sh"
exec python -m gw_dynamics.runner.host_cli "$@"
