#!/usr/bin/env bash
# Installs the system packages rig's tests use on a fresh Debian machine (the Rust toolchain is
# assumed present): tmux (the terminal UI's end-to-end test runs `rig tui` in a pane), the AVR
# toolchain and simulator for the reference firmware test (with make and a host C compiler for
# its simavr harness), sigrok-cli (rig calibrate reads meters through it; its `demo` driver
# stands in for one in the tests), faketime (libfaketime steps the wall clock under a recording
# in a test), and the Python `mcap` reader that checks rig's
# recordings independently of rig's own code, in a virtualenv at .venv/ (Debian's own Python is
# externally managed and refuses `pip install`; the tests look for .venv/bin/python3 first, or
# take the interpreter from RIG_PYTHON). pandas reads `rig export`'s tables as a user would;
# scipy writes the .mat files `rig analyze` reads (scipy.io.savemat) and is the alignment benchmark's baseline.
# Foxglove's own TypeScript readers (@mcap/core, @foxglove/rosmsg2-serialization, ...) read the
# recordings too: node and npm (Debian's, unless a node with its npm is there already; the
# packages ask for node 20), then the versions locked in tests/foxglove/package-lock.json.
set -euo pipefail
SUDO=""
[ "$(id -u)" = 0 ] || SUDO="sudo"
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends \
  gcc-avr avr-libc arduino-core-avr arduino-mk simavr libsimavr-dev libsimavrparts1 libelf-dev \
  pkg-config make gcc libc6-dev python3 python3-venv sigrok-cli tmux faketime >/dev/null
cd "$(dirname "$0")/.."
[ -x .venv/bin/python3 ] || python3 -m venv .venv
.venv/bin/python3 -m pip install --quiet --disable-pip-version-check mcap mcap-ros2-support dynamixel-sdk \
  pandas scipy
command -v npm >/dev/null || $SUDO apt-get install -y -qq --no-install-recommends nodejs npm >/dev/null
# npm ci lays node_modules anew from the lock file each time (a few seconds; from npm's cache
# when the packages are in it). No package needs its install script.
npm ci --prefix tests/foxglove --prefer-offline --ignore-scripts --no-audit --no-fund --loglevel=error
