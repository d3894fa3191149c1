#!/usr/bin/env bash
# Installs the Debian packages the project needs, only those that are missing.
# Each later area appends its packages to PACKAGES. Needs root (or sudo) when something is missing.
set -euo pipefail
PACKAGES=(python3-venv)
# firmware (issue 6): AVR toolchain + Arduino core, simavr emulator, native tests, libFuzzer
PACKAGES+=(gcc-avr binutils-avr avr-libc arduino-core-avr simavr libsimavr-dev libsimavrparts1 make g++ doctest-dev clang libclang-rt-14-dev)
# digital twin (issue 8): headless browser for the meshcat replay tests
PACKAGES+=(chromium)
# envs (issue 5): headless GL for MuJoCo's offscreen renderer (MUJOCO_GL=egl, Mesa)
PACKAGES+=(libegl1 libegl-mesa0 libgl1-mesa-dri)
missing=()
for p in "${PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
# python3 -m venv may already work without the Debian package (e.g. a pyenv Python).
if [ ${#missing[@]} -eq 1 ] && [ "${missing[0]}" = python3-venv ] && python3 -c 'import venv, ensurepip' 2>/dev/null; then
  missing=()
fi
if [ ${#missing[@]} -gt 0 ]; then
  echo "installing Debian packages: ${missing[*]}"
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${missing[@]}"
fi
