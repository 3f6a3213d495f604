#!/usr/bin/env bash
# Makes the pictures in docs/images with the project's own commands (release build): a seed-0
# expert demonstration per task and two synthetic human clips, then `p2pt render` (3D view, a
# camera with overlays, the Rerun recording) and the app under Xvfb with the folder open.
set -euo pipefail
. "$(dirname "${BASH_SOURCE[0]}")/env.sh"
cd "$repo"
cargo build --release --locked -p p2pt-app
p2pt="$CARGO_TARGET_DIR/release/p2pt"
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
out="$repo/docs/images"
mkdir -p "$out"
"$p2pt" -q sim collect --task hammer --episodes 1 --seed 0 -o "$work/data"
"$p2pt" -q sim collect --task cup --episodes 1 --seed 0 -o "$work/data"
"$p2pt" -q sim human --clips 2 --seed 0 -o "$work/data"
ep="$work/data/hammer_000000.mcap"
"$p2pt" -q render "$ep" --frame 150 --size 960x540 -o "$out/render_3d.png"
"$p2pt" -q render "$ep" --frame 150 --view front --size 640x480 -o "$out/render_front.png"
"$p2pt" -q log-rerun "$ep" -o "$work/ep.rrd"
"$p2pt" -q render "$work/ep.rrd" --timeline frame --time 150 --size 960x540 -o "$out/render_rrd.png"
# The app with the folder (the browser lists all four) and the hammer episode open, playing.
xvfb-run -a -s "-screen 0 1600x900x24" "$p2pt" app --open "$work/data" --open "$ep" --play --size 1600x900 \
  --frames 90 --screenshot "$out/app.png"
echo "pictures in $out"
