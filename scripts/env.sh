# Source this file (bash) to use the gw-pointing environment in a shell:
#   . scripts/env.sh
# It runs the idempotent bootstrap (a few seconds when nothing changed), activates the venv
# and the colcon workspace, and sets the ROS environment the scripts and tests rely on.
_gw_repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# A script's -h/--help needs no set-up check once the environment exists; its -q/--quiet
# silences the bootstrap's progress too.
_gw_help=0; _gw_quiet=()
for _gw_a in "$@"; do
  case "$_gw_a" in -h|--help) _gw_help=1 ;; -q|--quiet) _gw_quiet=(--quiet) ;; esac
done
if [ $_gw_help = 1 ] && [ -x "$_gw_repo/.venv/bin/python" ] && [ -f "$_gw_repo/ros_ws/install/setup.bash" ]; then
  GW_SKIP_BOOTSTRAP=1
fi
if [ -z "${GW_SKIP_BOOTSTRAP:-}" ]; then
  "$_gw_repo/scripts/bootstrap.sh" "${_gw_quiet[@]}" || return 1 2>/dev/null || exit 1
fi
unset _gw_help _gw_quiet _gw_a
export GW_REPO="$_gw_repo"
export VIRTUAL_ENV="$_gw_repo/.venv"
export PATH="$VIRTUAL_ENV/bin:$PATH"
# setup.bash keeps the venv out of AMENT_PREFIX_PATH unless it is there before sourcing.
export AMENT_PREFIX_PATH="$VIRTUAL_ENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
export CMAKE_PREFIX_PATH="$VIRTUAL_ENV${CMAKE_PREFIX_PATH:+:$CMAKE_PREFIX_PATH}"
_gw_u=0; case $- in *u*) _gw_u=1; set +u;; esac
# shellcheck disable=SC1091
. "$_gw_repo/ros_ws/install/setup.bash"
[ $_gw_u = 1 ] && set -u
unset _gw_u
export ROS_LOG_DIR="${ROS_LOG_DIR:-$_gw_repo/.cache/ros_log}"
# compiled numeric kernels (numba) are cached here; scripts/bootstrap.sh warms the cache
export NUMBA_CACHE_DIR="${NUMBA_CACHE_DIR:-$_gw_repo/.cache/numba}"
# numpy's OpenBLAS picks its kernels by the CPU it runs on, and kernels round differently:
# the same ones everywhere (Haswell's: any x86-64 CPU with AVX2 and FMA) keep runs on hosts of
# different CPUs bit for bit the same (a user's own OPENBLAS_CORETYPE is kept)
if [ -z "${OPENBLAS_CORETYPE:-}" ] && grep -qw avx2 /proc/cpuinfo 2>/dev/null &&
   grep -qw fma /proc/cpuinfo 2>/dev/null; then
  export OPENBLAS_CORETYPE=Haswell
fi
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
unset _gw_repo
