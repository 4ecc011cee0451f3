#!/usr/bin/env bash
# Set up (or check) the project environment: a venv at .venv with every pinned dependency
# (requirements.lock), the kuka_cell_msgs interface package built into it, and kuka_cell
# installed in editable mode. Idempotent: a second run checks digests and takes seconds.
# Needs no root and writes only inside the project folder (.venv and build/); as root on Debian it also
# installs Debian's chromium when missing (the browser the live view's test drives).
#
#   scripts/setup.sh            set up, or bring up to date
#   scripts/setup.sh --check    only check; exit 2 with the reason when not ready
#   scripts/setup.sh --force    redo every step
#
# Environment: KUKA_CELL_PYTHON (interpreter to build the venv from, default python3.11
# or python3), KUKA_CELL_VENV (default <project>/.venv).
set -euo pipefail

ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
VENV=${KUKA_CELL_VENV:-$ROOT/.venv}
BUILD=$ROOT/build
LOGS=$BUILD/logs
MODE=${1:-setup}
case "$MODE" in setup|--check|--force) ;; *) echo "usage: scripts/setup.sh [--check|--force]" >&2; exit 64 ;; esac

say() { echo "setup: $*"; }
fail() {  # fail <what failed> <what to do> [log file]
  echo "setup: FAILED: $1" >&2
  if [ -n "${3:-}" ] && [ -f "$3" ]; then echo "setup: last lines of $3:" >&2; tail -n 15 "$3" | sed 's/^/    /' >&2; fi
  echo "setup: what to do: $2" >&2
  exit 1
}
not_ready() { echo "setup: environment not ready: $1" >&2; echo "setup: what to do: run scripts/setup.sh" >&2; exit 2; }

digest() {  # digest of the files a step depends on
  (cd "$ROOT" && cat "$@" 2>/dev/null | sha256sum | cut -c1-16)
}
DIG_PIP=$(digest requirements.lock)
DIG_MSG=$(cd "$ROOT" && find msg_defs msg_defs_std scripts/cmake -type f | sort | xargs cat | sha256sum | cut -c1-16)
DIG_PKG=$(digest setup.py setup.cfg package.xml)
STAMPS=$VENV/.kuka_cell
venv_ok() { [ -x "$VENV/bin/python" ] && "$VENV/bin/python" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))' >/dev/null 2>&1; }
stamp_ok() { [ -f "$STAMPS/$1" ] && [ "$(cat "$STAMPS/$1")" = "$2" ]; }
smoke() { (cd /tmp && env -u PYTHONPATH -u AMENT_PREFIX_PATH "$VENV/bin/python" -c \
  'import rclpy, kuka_cell_msgs.msg, kuka_cell_msgs.srv, tf2_msgs.msg, pybullet, torch, stable_baselines3, rosbags, cell_base, kuka_sim, perception_vae, rl_agent, arm_bridge, thesis_harness, cell_apps, fast_simplification, tensorboard, matplotlib, onnx, onnxruntime, pydantic, tyro, importlinter' ) >"$1" 2>&1; }

ensure_browser() {  # Debian's Chromium: kuka-cell view's test loads the live view in it
  command -v chromium >/dev/null 2>&1 && return 0
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    say "installing Debian's chromium (the live view's browser test) ..."
    { apt-get install -y --no-install-recommends chromium || { apt-get update && apt-get install -y --no-install-recommends chromium; }; } \
      >"$LOGS/chromium.log" 2>&1 || fail "apt-get could not install chromium" "read $LOGS/chromium.log" "$LOGS/chromium.log"
  else
    say "no chromium on PATH: the live view's browser test needs it (Debian: sudo apt-get install chromium)"
  fi
}

# ---- check mode: report, change nothing --------------------------------------------------
if [ "$MODE" = "--check" ]; then
  [ -e "$VENV" ] || not_ready "no environment at $VENV"
  venv_ok || not_ready "the environment at $VENV is broken (its python does not run, or is not CPython 3.11)"
  for s in pip:$DIG_PIP msgs:$DIG_MSG package:$DIG_PKG; do
    stamp_ok "${s%%:*}" "${s#*:}" || not_ready "step '${s%%:*}' is missing or out of date in $VENV"
  done
  mkdir -p "$LOGS"; smoke "$LOGS/check.log" || not_ready "imports fail in $VENV: $(tail -n 1 "$LOGS/check.log")"
  say "environment at $VENV is ready"
  exit 0
fi

# ---- fast path -------------------------------------------------------------------------------
if [ "$MODE" != "--force" ] && venv_ok && stamp_ok pip "$DIG_PIP" && stamp_ok msgs "$DIG_MSG" && stamp_ok package "$DIG_PKG"; then
  mkdir -p "$LOGS"
  rm -f "$VENV/bin/ros-discovery"  # see step 2
  if smoke "$LOGS/check.log"; then ensure_browser; say "environment at $VENV is up to date"; exit 0; fi
  say "environment at $VENV fails its import check; repairing"; rm -rf "$STAMPS"
fi
[ "$MODE" = "--force" ] && rm -rf "$STAMPS"
mkdir -p "$LOGS"
T0=$(date +%s)

# ---- 1. interpreter and venv ------------------------------------------------------------------
if ! venv_ok; then
  PY=${KUKA_CELL_PYTHON:-}
  if [ -z "$PY" ]; then
    for cand in python3.11 python3; do
      if command -v "$cand" >/dev/null 2>&1 && "$cand" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))' 2>/dev/null; then PY=$cand; break; fi
    done
  fi
  [ -n "$PY" ] || fail "no CPython 3.11 found" "install Python 3.11 (the ROS 2 Jazzy and pybullet wheels are cp311), or point KUKA_CELL_PYTHON at one"
  command -v "$PY" >/dev/null 2>&1 || [ -x "$PY" ] || fail "KUKA_CELL_PYTHON=$PY does not exist" "point KUKA_CELL_PYTHON at a CPython 3.11 interpreter"
  "$PY" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))' 2>/dev/null \
    || fail "$PY is not CPython 3.11 ($("$PY" -V 2>&1 || true))" "install Python 3.11, or point KUKA_CELL_PYTHON at one"
  if [ -e "$VENV" ]; then
    [ -f "$VENV/pyvenv.cfg" ] || fail "$VENV exists and is not a virtual environment" "move it away, or set KUKA_CELL_VENV"
    say "the environment at $VENV is broken; recreating it"
    rm -rf "$VENV"
  fi
  say "creating $VENV with $("$PY" -V 2>&1)"
  "$PY" -m venv "$VENV" >"$LOGS/venv.log" 2>&1 || fail "could not create a venv with $PY" \
    "install the venv module (Debian: apt-get install python3.11-venv)" "$LOGS/venv.log"
fi
PIP=("$VENV/bin/python" -m pip --disable-pip-version-check --no-input)
mkdir -p "$STAMPS"

# ---- 2. pinned dependencies ---------------------------------------------------------------------
if ! stamp_ok pip "$DIG_PIP"; then
  say "installing pinned dependencies (requirements.lock; about a minute on a fresh machine) ..."
  "${PIP[@]}" install -r "$ROOT/requirements.lock" >"$LOGS/pip.log" 2>&1 || fail "pip could not install requirements.lock" \
    "check the network access to PyPI and the log; torch must resolve to the 2.13.0 CPU build" "$LOGS/pip.log"
  # Fast DDS's wheel installs bin/ros-discovery, a wrapper of a discovery-server binary that the PyPI wheels do not
  # ship ("fast-discovery-server tool not found"): a command that cannot work is not installed
  rm -f "$VENV/bin/ros-discovery"
  echo "$DIG_PIP" >"$STAMPS/pip"
  rm -f "$STAMPS/msgs" "$STAMPS/package"
fi

# ---- 3. the interface package kuka_cell_msgs -----------------------------------------------------
if ! stamp_ok msgs "$DIG_MSG"; then
  command -v cc >/dev/null 2>&1 || command -v gcc >/dev/null 2>&1 || fail "no C compiler (cc/gcc) on PATH" \
    "install one (Debian: apt-get install build-essential); cmake and ninja come from PyPI"
  command -v c++ >/dev/null 2>&1 || command -v g++ >/dev/null 2>&1 || fail "no C++ compiler (c++/g++) on PATH" \
    "install one (Debian: apt-get install build-essential)"
  say "building kuka_cell_msgs and tf2_msgs into $VENV ..."
  build_interfaces() {  # $1: the package's folder, $2: its build folder name
    rm -rf "$BUILD/$2"; mkdir -p "$BUILD/$2"
    (
      cd "$BUILD/$2"
      export AMENT_PREFIX_PATH=$VENV PATH=$VENV/bin:$PATH
      cmake "$ROOT/$1" -G Ninja -DCMAKE_BUILD_TYPE=Release -DBUILD_TESTING=OFF \
        -DCMAKE_PREFIX_PATH="$VENV" -DCMAKE_INSTALL_PREFIX="$VENV" -DPython3_EXECUTABLE="$VENV/bin/python" \
        -DCMAKE_PROJECT_INCLUDE="$ROOT/scripts/cmake/pip_ros_fixups.cmake"
      cmake --build . -j "$(nproc 2>/dev/null || echo 2)"
      cmake --install .
    ) >"$LOGS/$2.log" 2>&1 || fail "building $1 failed" "read $LOGS/$2.log" "$LOGS/$2.log"
  }
  build_interfaces msg_defs msg_defs
  build_interfaces msg_defs_std/tf2_msgs tf2_msgs
  echo "$DIG_MSG" >"$STAMPS/msgs"
fi

# ---- 4. kuka_cell itself, editable ---------------------------------------------------------------
if ! stamp_ok package "$DIG_PKG"; then
  say "installing kuka_cell (editable) ..."
  "${PIP[@]}" install --no-deps --no-build-isolation -e "$ROOT" >"$LOGS/package.log" 2>&1 \
    || fail "pip install -e . failed" "read $LOGS/package.log" "$LOGS/package.log"
  echo "$DIG_PKG" >"$STAMPS/package"
fi

smoke "$LOGS/check.log" || fail "the environment was built but its imports fail" "read $LOGS/check.log; run scripts/setup.sh --force" "$LOGS/check.log"
ensure_browser
say "environment at $VENV is ready ($(( $(date +%s) - T0 )) s)"
