#!/usr/bin/env bash
# Installs every Debian 12 package icid needs to build, test and run. Idempotent:
# packages already present are skipped, so a second run does no network traffic.
set -euo pipefail

PACKAGES=(
  build-essential cmake ninja-build pkg-config git
  libopencv-dev libeigen3-dev
  libaravis-dev libusb-1.0-0-dev aravis-tools aravis-tools-cli
  libgpiod-dev libmodbus-dev mbpoll python3-pymodbus python3-numpy python3-yaml python3-pil
  libspdlog-dev libfmt-dev libyaml-cpp-dev zlib1g-dev
  cyclonedds-dev cyclonedds-tools
  libsystemd-dev systemd
  libgtest-dev libgmock-dev googletest libbenchmark-dev libreaderwriterqueue-dev libboost-dev
  clang clang-format libclang-rt-14-dev
  libcpp-httplib-dev chromium python3-websocket
  iproute2 util-linux
  opencv-doc # sample photographs: the photo-* simulator presets' textures (docs/simulator.md)
)

missing=()
for p in "${PACKAGES[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done

if ((${#missing[@]} == 0)); then
  echo "install-deps: all ${#PACKAGES[@]} packages present"
  exit 0
fi

SUDO=""
if [[ $(id -u) -ne 0 ]]; then SUDO="sudo"; fi
echo "install-deps: installing ${missing[*]}"
$SUDO apt-get update -qq
DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
