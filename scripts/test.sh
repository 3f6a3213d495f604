#!/usr/bin/env bash
# Sets up everything and runs the whole test suite (the README's test command; CI calls it).
set -euo pipefail
. "$(dirname "${BASH_SOURCE[0]}")/env.sh"
"$repo/scripts/setup.sh"
cd "$repo"
cargo test --workspace --all-targets --locked "$@"
cargo test --workspace --doc --locked
