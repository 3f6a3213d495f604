#!/usr/bin/env bash
# Sets up everything and runs the main job on its built-in default (the README's first command).
set -euo pipefail
. "$(dirname "${BASH_SOURCE[0]}")/env.sh"
"$repo/scripts/setup.sh"
cd "$repo"
cargo run --locked -p p2pt-app --bin p2pt -- demo "$@"
