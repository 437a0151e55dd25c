#!/usr/bin/env bash
# Installs the Debian 12 packages nmpcd needs (only those missing) and builds
# it in build/ (Release, -j2). Run as root or with sudo available.
#   scripts/setup.sh [--no-build] [--amrisim]
# --amrisim: also what building AriaCoda + AMRISim and running AMRISim headless needs
#            (scripts/build_third_party.sh, scripts/amrisim_test.sh).
set -euo pipefail
cd "$(dirname "$0")/.."
build=1; amrisim=0
for a in "$@"; do
  case "$a" in
    --no-build) build=0 ;;
    --amrisim) amrisim=1 ;;
    *) echo "usage: $0 [--no-build] [--amrisim]" >&2; exit 2 ;;
  esac
done

packages=(build-essential cmake pkg-config coinor-libipopt-dev libeigen3-dev libboost-dev
          libboost-system-dev libspdlog-dev nlohmann-json3-dev libsuitesparse-dev catch2 python3 python3-matplotlib
          chromium)  # chromium: the live view's browser test (tests/js/test_viewer.mjs; ~80 MB)
((amrisim)) && packages+=(autoconf automake libtool libgtk2.0-dev xvfb xauth iproute2)
missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if ((${#missing[@]})); then
  sudo=""
  [ "$(id -u)" -ne 0 ] && sudo="sudo"
  echo "setup: installing ${missing[*]}"
  $sudo apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends "${missing[@]}"
else
  echo "setup: all Debian packages present"
fi

((build)) || exit 0
cmake -S . -B build -DCMAKE_BUILD_TYPE=Release
cmake --build build -j2
