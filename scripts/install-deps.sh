#!/usr/bin/env bash
# Installs the Debian 12 packages mepnav builds with, only those that are missing.
set -euo pipefail
packages=(build-essential cmake pkg-config libeigen3-dev libopencv-dev libceres-dev libyaml-cpp-dev
          libcli11-dev nlohmann-json3-dev libgtest-dev libbenchmark-dev
          # the sanitizer job (scripts/sanitize.sh: GCC's runtimes) and the fuzz targets (tests/fuzz: clang)
          libasan8 libubsan1 clang-14 libclang-rt-14-dev)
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
