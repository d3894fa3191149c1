#!/usr/bin/env bash
# Builds the Uno firmware (1 Mbaud and 115200 baud, single-channel and quadrature encoder
# variants, the test builds) and the simavr emulator host
# into firmware/build/. Called by the test suite when they are missing or stale; needs the
# Debian packages of scripts/system-deps.sh (gcc-avr avr-libc arduino-core-avr libsimavr-dev).
set -euo pipefail
cd "$(dirname "$0")/../firmware"
for tool in avr-gcc avr-g++ avr-size; do
  command -v "$tool" >/dev/null || { echo "missing $tool: run 'bash scripts/system-deps.sh' as root" >&2; exit 2; }
done
[ -f /usr/include/simavr/sim_avr.h ] || { echo "missing libsimavr-dev: run 'bash scripts/system-deps.sh' as root" >&2; exit 2; }
# into $FALCON_TWIN_BUILD when set (as falcon_twin.resources does), else firmware/build
BUILD_DIR="${FALCON_TWIN_BUILD:-build}"
mkdir -p "$BUILD_DIR"
# one build at a time: several test runs may share this tree
exec 9>"$BUILD_DIR/.lock"
flock 9
make -s all-bauds sim ${FALCON_TWIN_BUILD:+BUILD="$(cd "$BUILD_DIR" && pwd)"} "$@"
