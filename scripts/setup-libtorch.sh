#!/usr/bin/env bash
# Assemble a CPU libtorch for tch 0.26 (PyTorch 2.13.0) from PyPI wheels, verify it, and link it at
# <repo>/.libtorch, which .cargo/config.toml points LIBTORCH at.
#
# - Idempotent: a verified install is reused (the wheels are cached too).
# - Honours a user's own LIBTORCH (e.g. a CUDA build): it is checked, and .libtorch is pointed at it.
# - Keeps the CPU libraries only: the CUDA libraries are left out so that torch-sys links the CPU build;
#   libcudart.so.13 and libcupti.so.13 are added because libtorch_cpu.so needs them at load time.
#
# Environment:
#   LIBTORCH            use this libtorch instead of assembling one
#   P2PT_CACHE          cache folder (default: ~/.cache/p2pt); the libtorch lands in $P2PT_CACHE/libtorch-2.13.0-cpu
set -euo pipefail

TORCH_VERSION=2.13.0
repo=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cache=${P2PT_CACHE:-$HOME/.cache/p2pt}
dest="$cache/libtorch-$TORCH_VERSION-cpu"
wheels="$cache/wheels"
link="$repo/.libtorch"

say() { printf '[setup-libtorch] %s\n' "$*" >&2; }
die() { say "error: $*"; exit 1; }

check_libtorch() { # $1 = folder; prints nothing, returns 0 when usable
  local d=$1
  [ -f "$d/lib/libtorch_cpu.so" ] && [ -f "$d/lib/libc10.so" ] && [ -f "$d/lib/libtorch.so" ] &&
    [ -f "$d/include/torch/csrc/api/include/torch/torch.h" ] && [ -f "$d/include/ATen/ATen.h" ]
}

point_link_at() {
  local target=$1
  if [ -L "$link" ] || [ ! -e "$link" ]; then
    ln -sfn "$target" "$link"
  elif [ "$(cd "$link" && pwd -P)" != "$(cd "$target" && pwd -P)" ]; then
    die "$link exists and is not a symlink; remove it and rerun"
  fi
}

if [ -n "${LIBTORCH:-}" ] && [ "$(cd "$LIBTORCH" 2>/dev/null && pwd -P)" != "$(cd "$link" 2>/dev/null && pwd -P)" ]; then
  check_libtorch "$LIBTORCH" || die "LIBTORCH=$LIBTORCH is not a libtorch folder (lib/libtorch_cpu.so, include/torch/... missing)"
  if [ -f "$LIBTORCH/build-version" ] && ! grep -q "^$TORCH_VERSION" "$LIBTORCH/build-version"; then
    die "LIBTORCH=$LIBTORCH is PyTorch $(cat "$LIBTORCH/build-version"), tch 0.26 needs $TORCH_VERSION"
  fi
  say "using your LIBTORCH=$LIBTORCH"
  point_link_at "$LIBTORCH"
  exit 0
fi

if [ -f "$dest/.verified" ] && check_libtorch "$dest"; then
  say "libtorch $TORCH_VERSION (CPU) already at $dest"
  point_link_at "$dest"
  exit 0
fi

command -v python3 >/dev/null || die "python3 is needed (to download and verify the wheels)"
mkdir -p "$wheels"
fetch() { # $1 = requirement, $2 = glob of the wheel file
  if ! compgen -G "$wheels/$2" >/dev/null; then
    say "downloading $1 from PyPI"
    python3 -m pip download --quiet --no-deps --disable-pip-version-check -d "$wheels" "$1" ||
      die "pip could not download $1"
  fi
  compgen -G "$wheels/$2" | head -n 1
}
torch_whl=$(fetch "torch==$TORCH_VERSION" "torch-$TORCH_VERSION-*manylinux*x86_64.whl")
cudart_whl=$(fetch "nvidia-cuda-runtime==13.0.*" "nvidia_cuda_runtime-13.0.*.whl")
cupti_whl=$(fetch "nvidia-cuda-cupti==13.0.*" "nvidia_cuda_cupti-13.0.*.whl")

tmp="$dest.partial"
rm -rf "$tmp" && mkdir -p "$tmp"
say "unpacking $torch_whl"
python3 - "$torch_whl" "$cudart_whl" "$cupti_whl" "$tmp" <<'PY'
import base64, csv, hashlib, io, os, sys, zipfile

torch_whl, cudart_whl, cupti_whl, out = sys.argv[1:]
# CUDA-only libraries are left out so torch-sys links the CPU build.
skip = ("libtorch_cuda", "libc10_cuda", "libtorch_nvshmem", "libcaffe2_nvrtc", "libtorch_python")

def record(zf):
    name = next(n for n in zf.namelist() if n.endswith(".dist-info/RECORD"))
    rows = csv.reader(io.TextIOWrapper(zf.open(name), "utf-8"))
    return {r[0]: r[1] for r in rows if len(r) >= 2 and r[1]}

def extract(zf, rec, member, target):
    data = zf.read(member)
    algo, _, want = rec[member].partition("=")
    got = base64.urlsafe_b64encode(hashlib.new(algo, data).digest()).rstrip(b"=").decode()
    if got != want:
        sys.exit(f"checksum mismatch for {member} in {zf.filename}")
    os.makedirs(os.path.dirname(target), exist_ok=True)
    with open(target, "wb") as f:
        f.write(data)

count = 0
with zipfile.ZipFile(torch_whl) as zf:
    rec = record(zf)
    for m in zf.namelist():
        if m.endswith("/"):
            continue
        if m.startswith("torch/lib/"):
            base = os.path.basename(m)
            if base.startswith(skip):
                continue
        elif not m.startswith("torch/include/"):
            continue
        extract(zf, rec, m, os.path.join(out, m[len("torch/"):]))
        count += 1
for whl, lib in ((cudart_whl, "libcudart.so.13"), (cupti_whl, "libcupti.so.13")):
    with zipfile.ZipFile(whl) as zf:
        rec = record(zf)
        member = next(n for n in zf.namelist() if n.endswith("/lib/" + lib))
        extract(zf, rec, member, os.path.join(out, "lib", lib))
        count += 1
print(f"verified {count} files against the wheels' RECORD checksums", file=sys.stderr)
PY
echo "$TORCH_VERSION" > "$tmp/build-version"
check_libtorch "$tmp" || die "unpacked libtorch in $tmp is incomplete"
for f in "$tmp"/lib/*.so*; do
  case "$(basename "$f")" in libtorch_cuda*|libc10_cuda*|*nvshmem*|*nvrtc*|*torch_python*) die "CUDA library $(basename "$f") must not be in a CPU libtorch";; esac
done
date -u +%FT%TZ > "$tmp/.verified"
rm -rf "$dest" && mv "$tmp" "$dest"
point_link_at "$dest"
say "libtorch $TORCH_VERSION (CPU) ready at $dest"
