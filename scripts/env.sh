# Sourced by the project's scripts: shared locations and the toolchain environment.
# - P2PT_CACHE (default ~/.cache/p2pt) holds the wheels, the assembled libtorch and, unless you set
#   CARGO_TARGET_DIR yourself, the cargo target folder, so that a fresh clone reuses them.
repo=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
export P2PT_CACHE=${P2PT_CACHE:-$HOME/.cache/p2pt}
export CARGO_TARGET_DIR=${CARGO_TARGET_DIR:-$P2PT_CACHE/target}
export CARGO_TERM_COLOR=${CARGO_TERM_COLOR:-never}
if [ -f "$HOME/.cargo/env" ]; then . "$HOME/.cargo/env"; fi
# Vulkan loaders warn without a runtime dir (headless machines, CI): give them a private one.
if [ -z "${XDG_RUNTIME_DIR:-}" ]; then
  XDG_RUNTIME_DIR=$(mktemp -d "${TMPDIR:-/tmp}/p2pt-runtime.XXXXXX")
  export XDG_RUNTIME_DIR
fi
