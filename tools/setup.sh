#!/usr/bin/env bash
# Installs every Debian package lfsrecon needs to build and test (idempotent; Debian 12, as root or
# with sudo). Usage: tools/setup.sh [--fuzz] [--peers]
#   --fuzz   also clang + libFuzzer runtime for the fuzz targets
#   --peers  also CGAL / PCL / Open3D for the peer benchmarks (large; never needed for the tests)
set -euo pipefail

packages=(build-essential cmake ninja-build pkg-config
          libeigen3-dev libtbb-dev libnanoflann-dev
          libgtest-dev libgmock-dev libbenchmark-dev
          libcli11-dev nlohmann-json3-dev)
for arg in "$@"; do
  case "$arg" in
    --fuzz) packages+=(clang libclang-rt-14-dev llvm) ;;
    --peers) packages+=(libcgal-dev libpcl-dev libopen3d-dev) ;;
    *) echo "setup.sh: unknown option $arg" >&2; exit 2 ;;
  esac
done

missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -eq 0 ]; then
  echo "setup.sh: all ${#packages[@]} packages present"
  exit 0
fi

SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
echo "setup.sh: installing ${missing[*]}"
$SUDO apt-get update -qq
DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
