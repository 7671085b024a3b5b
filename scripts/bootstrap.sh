#!/usr/bin/env bash
# gw-pointing environment bootstrap: one shared, idempotent set-up used by every script.
#
#   scripts/bootstrap.sh            set up (or check) everything, quietly when nothing changed
#   scripts/bootstrap.sh --force    redo every step
#   scripts/bootstrap.sh --quiet    no progress lines (errors are still printed)
#   scripts/bootstrap.sh --help     this text
#
# Every other script runs it first (through scripts/env.sh), so a fresh clone needs no
# separate set-up step. On 2 cores a first set-up takes ~2-5 min on a quiet machine (wheels
# under 1 min with uv, colcon build ~2 min, numeric kernels 1-1.5 min), up to ~10 min under load;
# later calls check the stamps in ~1 s.
#
# Steps, each skipped when its inputs have not changed since the last success:
#   1. system tools (Python 3.11 with venv and headers, cmake, a C/C++ compiler, make):
#      installed with apt-get when running as root, otherwise named in an error;
#   2. a virtual environment in .venv/ (git-ignored) with the pinned wheels of
#      scripts/requirements.txt + scripts/constraints.txt (installed by uv, pip if uv cannot);
#   3. the CMake path fix for the ROS wheels (their exported CMake files carry the wheel build
#      machine's include paths);
#   4. colcon build of ros_ws/ (its src/ links to the top-level packages);
#   5. the numeric kernels compiled by numba into .cache/numba (so that a first run's
#      processes do not all compile them at once).
# Then, for the tests only and optional (a missing one is said, and its test says why it
# skips): the Foxglove protocol's npm client (npm ci in tests/foxglove_client) and, where no
# sshd is installed, Debian's openssh-server unpacked into .cache/sshd (netns_run.sh --ssh).
# Stamps live in .venv/.gw_stamps/. A lock serialises concurrent calls.
set -euo pipefail

REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="$REPO/.venv"
STAMPS="$VENV/.gw_stamps"
FORCE=0
QUIET=0
for arg in "$@"; do
  case "$arg" in
    --force) FORCE=1 ;;
    -q|--quiet) QUIET=1 ;;
    -h|--help) sed -n '2,/^set -euo/{/^set -euo/d;s/^# \{0,1\}//;p}' "${BASH_SOURCE[0]}"
               echo "Exit status: 0 set up; 1 a step failed (the error names it and its log); 2 bad usage."
               exit 0 ;;
    *) printf 'scripts/bootstrap.sh: error: unknown option %s (see scripts/bootstrap.sh --help)\n' "$arg" >&2
       exit 2 ;;
  esac
done

T_START=$SECONDS
DID=0
log() { [ $QUIET = 1 ] || printf '[bootstrap] %s\n' "$*" >&2; }
die() { printf '[bootstrap] ERROR: %s\n' "$*" >&2; exit 1; }
# `heartbeat WHAT &` prints every 20 s that WHAT is still going (kill it when done)
heartbeat() {
  local t0=$SECONDS
  exec 9>&-             # a background helper never holds the set-up lock (fd 9)
  while sleep 20; do log "  ... $1 ($((SECONDS - t0)) s so far)"; done
}

hash_files() {  # stable hash of the named files' paths and contents
  (cd "$REPO" && for f in "$@"; do printf '%s\n' "$f"; cat "$f"; done) | sha256sum | cut -d' ' -f1
}

mkdir -p "$REPO/.cache"
exec 9>"$REPO/.cache/bootstrap.lock"
flock 9

# ---------------------------------------------------------------- 1. system tools
find_python() {
  for py in python3.11 python3; do
    if command -v "$py" >/dev/null 2>&1 &&
       "$py" -c 'import sys; sys.exit(0 if sys.version_info[:2] == (3, 11) else 1)' 2>/dev/null; then
      command -v "$py"; return 0
    fi
  done
  return 1
}

missing_tools() {
  local miss=()
  local py
  py="$(find_python || true)"
  if [ -z "$py" ]; then
    miss+=("python3.11")
  else
    "$py" -c 'import venv, ensurepip' 2>/dev/null || miss+=("python3-venv")
    local inc
    inc="$("$py" -c 'import sysconfig; print(sysconfig.get_paths()["include"])')"
    [ -f "$inc/Python.h" ] || miss+=("python3-dev")
  fi
  command -v cmake >/dev/null 2>&1 || miss+=("cmake")
  command -v g++ >/dev/null 2>&1 || miss+=("g++")
  command -v gcc >/dev/null 2>&1 || miss+=("gcc")
  command -v make >/dev/null 2>&1 || miss+=("make")
  command -v flock >/dev/null 2>&1 || miss+=("util-linux")
  printf '%s\n' "${miss[@]:-}"
}

MISSING="$(missing_tools | tr '\n' ' ' | xargs || true)"
if [ -n "$MISSING" ]; then
  if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then
    DID=1
    log "step 1/5: installing system packages with apt-get: $MISSING"
    pkgs=()
    for m in $MISSING; do
      case "$m" in
        python3.11) pkgs+=(python3 python3-venv python3-dev) ;;
        *) pkgs+=("$m") ;;
      esac
    done
    DEBIAN_FRONTEND=noninteractive apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${pkgs[@]}" >/dev/null
    MISSING="$(missing_tools | tr '\n' ' ' | xargs || true)"
    [ -z "$MISSING" ] || die "still missing after apt-get: $MISSING"
  else
    die "missing system tools: $MISSING. Install them (Debian: apt-get install python3 python3-venv python3-dev cmake g++ make) or run this script as root."
  fi
fi
PYTHON="$(find_python)"

# ---------------------------------------------------------------- 2. virtual environment
if [ ! -x "$VENV/bin/python" ]; then
  log "creating virtual environment .venv with $PYTHON"
  "$PYTHON" -m venv "$VENV"
fi
mkdir -p "$STAMPS"
PIP_HASH="$(hash_files scripts/requirements.txt scripts/constraints.txt)"
if [ $FORCE = 1 ] || [ "$(cat "$STAMPS/pip" 2>/dev/null || true)" != "$PIP_HASH" ]; then
  DID=1
  # uv (pinned in constraints.txt) installs the same pins ~8x faster than pip and byte-compiles
  # on every core; it reads no pip configuration, so the indexes pip is configured with are
  # handed to it. pip does the job when uv cannot.
  UV_VERSION="$(sed -n 's/^uv==//p' "$REPO/scripts/constraints.txt")"
  uv_args() {  # the index options of pip's configuration (files and PIP_* variables), for uv
    "$VENV/bin/python" - <<'PY'
import ast, subprocess, sys
out = subprocess.run([sys.executable, '-m', 'pip', 'config', 'list'], capture_output=True,
                     text=True).stdout
conf = {}
for line in out.splitlines():
    key, _, value = line.partition('=')
    origin, _, name = key.partition('.')
    try:
        value = ast.literal_eval(value)
    except (ValueError, SyntaxError):
        continue
    if origin == ':env:' or name not in conf:       # PIP_* variables override the files
        conf[name] = value
for name in ('index-url', 'extra-index-url', 'find-links'):
    for v in str(conf.get(name, '')).split():
        print(f'--{name}')
        print(v)
PY
  }
  via=pip
  if [ -n "$UV_VERSION" ]; then
    log "step 2/5: installing the pinned wheels into .venv with uv $UV_VERSION (first time: ~1 min)"
    if [ $QUIET = 0 ]; then heartbeat "uv pip install" & hb=$!; fi
    if "$VENV/bin/python" -m pip install -q --disable-pip-version-check "uv==$UV_VERSION" \
          > "$REPO/.cache/uv_install.log" 2>&1 &&
       mapfile -t UVARGS < <(uv_args) &&
       "$VENV/bin/uv" pip install --quiet --python "$VENV/bin/python" --compile-bytecode \
          --index-strategy unsafe-best-match "${UVARGS[@]}" \
          -r "$REPO/scripts/requirements.txt" -c "$REPO/scripts/constraints.txt" \
          >> "$REPO/.cache/uv_install.log" 2>&1; then
      via=uv
    else
      log "  uv could not install them (log .cache/uv_install.log); pip will"
    fi
    [ $QUIET = 1 ] || kill "$hb" 2>/dev/null || true
  fi
  if [ $via = pip ]; then
    log "step 2/5: installing the pinned wheels into .venv with pip (first time: ~1-2 min)"
    if [ $QUIET = 0 ]; then heartbeat "pip install" & hb=$!; fi
    "$VENV/bin/python" -m pip install -q --disable-pip-version-check \
        -r "$REPO/scripts/requirements.txt" -c "$REPO/scripts/constraints.txt" 2>&1 |
      grep -v "is ignored: it is neither a file nor a directory" >&2 || true
    [ $QUIET = 1 ] || kill "$hb" 2>/dev/null || true
  fi
  "$VENV/bin/python" -c "import rclpy, numpy, scipy, mcap, control, slycot, erfa, rosbags, yaml, distributed, foxglove" ||
    die "the virtual environment is incomplete after the install (see messages above)"
  rm -f "$STAMPS/cmake" "$STAMPS/colcon"
  echo "$PIP_HASH" > "$STAMPS/pip"
fi

# ---------------------------------------------------------------- 3. CMake path fix
if [ $FORCE = 1 ] || [ ! -f "$STAMPS/cmake" ]; then
  PYINC="$("$VENV/bin/python" -c 'import sysconfig; print(sysconfig.get_paths()["include"])')"
  NPINC="$("$VENV/bin/python" -c 'import numpy; print(numpy.get_include())')"
  n=0
  for f in $(grep -l "/opt/python/cp311-cp311" "$VENV"/share/*/cmake/*.cmake 2>/dev/null || true); do
    sed -i -e "s#/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include#$NPINC#g" \
           -e "s#/opt/python/cp311-cp311/include/python3.11#$PYINC#g" "$f"
    n=$((n + 1))
  done
  log "step 3/5: CMake path fix applied to $n files"
  touch "$STAMPS/cmake"
fi

# ---------------------------------------------------------------- 4. colcon build
# Rebuild when anything colcon installs (not only Python sources, which are symlinked) changes:
# package manifests, setup files, message definitions, config files.
PKG_DIRS=$(cd "$REPO" && for p in gw_msgs gw_dynamics gw_navigation gw_dfacs; do if [ -d "$p" ]; then echo "$p"; fi; done)
# shellcheck disable=SC2086
BUILD_INPUTS=$(cd "$REPO" && find $PKG_DIRS \
    \( -name __pycache__ -o -name test -o -name '*.egg-info' \) -prune -o -type f \
    \( -name package.xml -o -name setup.py -o -name setup.cfg -o -name CMakeLists.txt \
       -o -name '*.msg' -o -path '*/resource/*' -o -path '*/config/*' \) -print | LC_ALL=C sort)
# shellcheck disable=SC2086
COLCON_HASH="$( (echo "$REPO"; hash_files $BUILD_INPUTS; cat "$STAMPS/pip") | sha256sum | cut -d' ' -f1)"
if [ $FORCE = 1 ] || [ "$(cat "$STAMPS/colcon" 2>/dev/null || true)" != "$COLCON_HASH" ] ||
   [ ! -f "$REPO/ros_ws/install/setup.bash" ]; then
  DID=1
  log "step 4/5: colcon build of ros_ws (first time: 1-6 min on 2 cores; log .cache/colcon_build.log)"
  mkdir -p "$REPO/ros_ws/src"
  # A removed or renamed message or console script would survive in the install space:
  # when the set of such files changes, rebuild those packages from scratch.
  MSG_SET="$(cd "$REPO" && ls gw_msgs/msg; grep -h "=.*:main" gw_*/setup.py 2>/dev/null)"
  if [ "$(cat "$STAMPS/msgset" 2>/dev/null || true)" != "$MSG_SET" ]; then
    rm -rf "$REPO/ros_ws/build" "$REPO/ros_ws/install"
  fi
  for p in gw_msgs gw_dynamics gw_navigation gw_dfacs; do
    if [ -d "$REPO/$p" ]; then ln -sfn "../../$p" "$REPO/ros_ws/src/$p"; fi
  done
  # MAKEFLAGS without colcon's "-l" load limit: on a loaded machine make would otherwise
  # build one target of gw_msgs at a time. (Running the numba warm-up beside the gw_msgs
  # build was tried: on 2 cores both took longer, the set-up no shorter.)
  (
    cd "$REPO/ros_ws"
    export VIRTUAL_ENV="$VENV" PATH="$VENV/bin:$PATH"
    export CMAKE_PREFIX_PATH="$VENV" AMENT_PREFIX_PATH="$VENV"
    export COLCON_LOG_PATH="$REPO/ros_ws/log" MAKEFLAGS="-j$(nproc)"
    unset PYTHONPATH
    "$VENV/bin/colcon" build --symlink-install --event-handlers console_direct- \
        --cmake-args -DPython3_EXECUTABLE="$VENV/bin/python" -DBUILD_TESTING=OFF \
        > "$REPO/.cache/colcon_build.log" 2>&1 &
    build=$!
    # the package start/finish lines as they come, and a heartbeat while gw_msgs compiles
    if [ $QUIET = 0 ]; then
      tail -n +1 -F --pid=$build "$REPO/.cache/colcon_build.log" 2>/dev/null 9>&- |
        grep --line-buffered -E '^(Starting|Finished|Failed|Aborted)' |
        sed -u 's/^/[bootstrap]   /' >&2 &
      heartbeat "colcon build" &
      hb=$!
    fi
    rc=0; wait $build || rc=$?
    [ $QUIET = 1 ] || kill "$hb" 2>/dev/null || true
    exit $rc
  ) || { tail -n 40 "$REPO/.cache/colcon_build.log" >&2; die "colcon build failed (full log: .cache/colcon_build.log)"; }
  echo "$COLCON_HASH" > "$STAMPS/colcon"
  printf '%s' "$MSG_SET" > "$STAMPS/msgset"
fi

# ---------------------------------------------------------------- 5. compiled kernels
# numba compiles the numeric kernels on first use and caches them; do it once here so that
# a dozen node processes do not all compile at the same time on their first run.
JIT_HASH="$( (cd "$REPO" && find gw_dynamics gw_navigation gw_dfacs \( -name '*_jit.py' -o -name jit.py \) \
    -not -path '*/test/*' | LC_ALL=C sort | xargs cat; cat "$STAMPS/pip") | sha256sum | cut -d' ' -f1)"
if [ $FORCE = 1 ] || [ "$(cat "$STAMPS/jit" 2>/dev/null || true)" != "$JIT_HASH" ]; then
  DID=1
  log "step 5/5: compiling the numeric kernels with numba (first time: ~1 min; cached in .cache/numba)"
  (
    export NUMBA_CACHE_DIR="$REPO/.cache/numba" AMENT_PREFIX_PATH="$VENV"
    set +u; . "$REPO/ros_ws/install/setup.bash"; set -u
    "$VENV/bin/python" -u -m gw_dynamics.runner.jit_warmup 2>&1 | tee "$REPO/.cache/jit_warmup.log" |
      { if [ $QUIET = 1 ]; then cat >/dev/null; else sed -u 's/^/[bootstrap]   /' >&2; fi; }
    exit "${PIPESTATUS[0]}"
  ) || { tail -n 30 "$REPO/.cache/jit_warmup.log" >&2; die "compiling the numeric kernels failed (log: .cache/jit_warmup.log)"; }
  echo "$JIT_HASH" > "$STAMPS/jit"
fi
# ---------------------------------------------------------------- test client (npm)
# The Foxglove client the live-view test connects with is the protocol's own npm packages
# (not gw-pointing's code), pinned in tests/foxglove_client/package-lock.json. Optional: with
# no npm, or no registry, that test says what is missing.
NPM_HASH="$(hash_files tests/foxglove_client/package.json tests/foxglove_client/package-lock.json)"
if [ -f "$REPO/tests/foxglove_client/package-lock.json" ] &&
   { [ $FORCE = 1 ] || [ "$(cat "$STAMPS/npm" 2>/dev/null || true)" != "$NPM_HASH" ] ||
     [ ! -d "$REPO/tests/foxglove_client/node_modules" ]; }; then
  if command -v npm > /dev/null 2>&1; then
    DID=1
    log "test client: npm ci in tests/foxglove_client (the Foxglove protocol's own client, a few s)"
    if npm ci --prefix "$REPO/tests/foxglove_client" --no-audit --no-fund --loglevel=error \
         > "$REPO/.cache/npm_ci.log" 2>&1; then
      echo "$NPM_HASH" > "$STAMPS/npm"
    else
      log "  npm ci failed (log .cache/npm_ci.log): the live-view test cannot run its client"
    fi
  else
    log "no npm here: the live-view test cannot run its Foxglove client (node + npm)"
  fi
fi
# ---------------------------------------------------------------- test server (sshd)
# The ssh launcher of a run over hosts is tested against a real OpenSSH server that
# scripts/netns_run.sh --ssh HOST starts inside that host's network namespace. Where no sshd
# is installed, Debian's openssh-server (and libwrap0, which it links) is unpacked into
# .cache/sshd with `apt-get download` + `dpkg-deb -x`: no package is installed, no service
# started. Optional: without apt, that test says what is missing.
if ! command -v sshd > /dev/null 2>&1 && [ ! -x /usr/sbin/sshd ] &&
   [ ! -x "$REPO/.cache/sshd/usr/sbin/sshd" ] && command -v apt-get > /dev/null 2>&1 &&
   command -v dpkg-deb > /dev/null 2>&1; then
  DID=1
  log "test server: unpacking Debian's openssh-server into .cache/sshd (for the ssh launcher's test, a few s)"
  SSHD_TMP="$(mktemp -d "$REPO/.cache/sshd.XXXXXX")"
  if (cd "$SSHD_TMP" && apt-get download openssh-server libwrap0 > "$REPO/.cache/sshd_download.log" 2>&1 &&
      for deb in ./*.deb; do dpkg-deb -x "$deb" root || exit 1; done) &&
     [ -x "$SSHD_TMP/root/usr/sbin/sshd" ]; then
    rm -rf "$REPO/.cache/sshd" && mv "$SSHD_TMP/root" "$REPO/.cache/sshd"
  else
    log "  could not fetch openssh-server (log .cache/sshd_download.log): the ssh launcher test cannot run"
  fi
  rm -rf "$SSHD_TMP"
fi
[ $DID = 0 ] || log "ready: set up in $((SECONDS - T_START)) s"
