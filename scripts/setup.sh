#!/usr/bin/env bash
# Sets up everything the project needs on a fresh machine (idempotent):
# the Rust toolchain check, system packages for building, and a CPU libtorch for tch.
set -euo pipefail
. "$(dirname "${BASH_SOURCE[0]}")/env.sh"

command -v cargo >/dev/null || { echo "cargo is required (Rust 1.95)" >&2; exit 1; }
need=()
command -v cc >/dev/null || need+=(build-essential)
command -v pkg-config >/dev/null || need+=(pkg-config)
command -v python3 >/dev/null || need+=(python3 python3-pip)
command -v unzip >/dev/null || need+=(unzip)
if [ ${#need[@]} -gt 0 ]; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    echo "[setup] installing ${need[*]}" >&2
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${need[@]}" >/dev/null
  else
    echo "[setup] please install: ${need[*]}" >&2; exit 1
  fi
fi
"$repo/scripts/setup-libtorch.sh"
