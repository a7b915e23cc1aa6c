#!/usr/bin/env bash
# Installs the Debian 12 packages mepnav builds with, only those that are missing.
#   --with-python  also the PyTorch side (python/mepnav_torch, docs/scaling.md) and its tests:
#                  python3-torch, python3-numpy, python3-opencv, python3-yaml
set -euo pipefail
packages=(build-essential cmake pkg-config libeigen3-dev libopencv-dev libceres-dev libyaml-cpp-dev
          libcli11-dev nlohmann-json3-dev libgtest-dev libbenchmark-dev
          libonnx-dev libprotobuf-dev protobuf-compiler
          libsqlite3-dev libzstd-dev liblz4-dev libbz2-dev
          python3-rosbag python3-geometry-msgs python3-nav-msgs python3-sensor-msgs
          # the sanitizer job (scripts/sanitize.sh: GCC's runtimes) and the fuzz targets (tests/fuzz: clang)
          libasan8 libubsan1 clang-14 libclang-rt-14-dev)
for arg in "$@"; do
  case "$arg" in
    --with-python) packages+=(python3 python3-torch python3-numpy python3-opencv python3-yaml) ;;
    *) echo "install-deps.sh: unknown option '$arg' (known: --with-python)" >&2; exit 2 ;;
  esac
done
missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if ((${#missing[@]})); then
  echo "installing: ${missing[*]}" >&2
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO=sudo
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi
