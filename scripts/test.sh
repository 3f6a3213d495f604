#!/usr/bin/env bash
# Sets up everything and runs the whole test suite (the README's test command; CI calls it).
set -euo pipefail
. "$(dirname "${BASH_SOURCE[0]}")/env.sh"
"$repo/scripts/setup.sh"
# The Rerun CLI (PyPI rerun-sdk, same version as the SDK) lets the tests run `rerun rrd verify`
# on the recordings they write; without it those checks are skipped with a message.
if ! command -v rerun >/dev/null 2>&1; then
  python3 -m pip install --quiet --disable-pip-version-check "rerun-sdk==0.36.3" ||
    echo "[test] could not install rerun-sdk: 'rerun rrd verify' checks will be skipped" >&2
  command -v pyenv >/dev/null 2>&1 && pyenv rehash || true
fi
# ur-rtde (SDU Robotics' RTDE client, PyPI) reads joint positions from `p2pt ursim` in
# app/tests/ursim.rs: an unmodified third-party client against the emulator.
if ! python3 -c "import rtde_receive" >/dev/null 2>&1; then
  python3 -m pip install --quiet --disable-pip-version-check "ur-rtde==1.6.5" ||
    echo "[test] could not install ur-rtde: the ur_rtde check will be skipped" >&2
fi
cd "$repo"
# The README's two commands must share one build (no crate compiled twice for different features).
scripts/check-features.sh
cargo test --workspace --all-targets --locked "$@"
cargo test --workspace --doc --locked
