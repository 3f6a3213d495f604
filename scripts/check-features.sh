#!/usr/bin/env bash
# Checks that the README's two commands share one build: the demo (`cargo run -p p2pt-app`, normal
# dependencies only) and the tests (`cargo test --workspace --all-targets`, dev-dependencies too)
# must resolve every crate they both use with the same features. A dev-dependency that turns on an
# extra feature of a shared crate (say `approx/default` or `getrandom/std`) would make each command
# recompile that crate and everything above it for itself.
# Exits 1 and lists the crates whose features differ. Needs only `cargo tree` (no compilation).
set -euo pipefail
. "$(dirname "${BASH_SOURCE[0]}")/env.sh"
cd "$repo"

features() { # cargo tree arguments...; prints "name version features" per line, sorted
  cargo tree --locked "$@" -f '{p} {f}' --prefix none |
    sed -e 's/ (proc-macro)//' -e 's/ (\*)//' -e 's/ (\/[^)]*)//' | sort -u
}

demo=$(mktemp) tests=$(mktemp)
trap 'rm -f "$demo" "$tests"' EXIT
features -p p2pt-app -e no-dev >"$demo"
features --workspace >"$tests"

python3 - "$demo" "$tests" <<'EOF'
import sys

def load(path):
    sets = {}
    for line in open(path):
        parts = line.split()
        if len(parts) < 2:
            continue
        key = f"{parts[0]} {parts[1]}"
        sets.setdefault(key, set()).add(parts[2] if len(parts) > 2 else "")
    return sets

demo, tests = load(sys.argv[1]), load(sys.argv[2])
bad = [k for k in sorted(demo) if k in tests and demo[k] != tests[k]]
for k in bad:
    print(f"[check-features] {k}: demo build {sorted(demo[k])} vs test build {sorted(tests[k])}", file=sys.stderr)
if bad:
    print(f"[check-features] {len(bad)} crate(s) resolve to other features in the test build than in the demo build:"
          " each command would compile them (and every crate above them) for itself. Give the shared crate the"
          " same features in [dependencies] and [dev-dependencies].", file=sys.stderr)
    sys.exit(1)
print(f"[check-features] demo and test builds share all {len(demo)} crates' features", file=sys.stderr)
EOF
