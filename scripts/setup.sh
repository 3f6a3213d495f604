#!/usr/bin/env bash
# Sets up everything the project needs on a fresh machine (idempotent):
# the Rust toolchain check, system packages for building, Mesa's software renderers and Xvfb
# (headless 3D rendering and the app's screenshot test on machines without a GPU), and a CPU
# libtorch for tch.
set -euo pipefail
. "$(dirname "${BASH_SOURCE[0]}")/env.sh"

command -v cargo >/dev/null || { echo "cargo is required (Rust 1.95)" >&2; exit 1; }
need=()
command -v cc >/dev/null || need+=(build-essential)
command -v pkg-config >/dev/null || need+=(pkg-config)
command -v python3 >/dev/null || need+=(python3 python3-pip)
command -v unzip >/dev/null || need+=(unzip)
# libudev for gilrs (gamepads in teleop); libclang for bindgen, which generates the v4l crate's
# V4L2 bindings (live cameras) from the kernel headers.
pkg-config --exists libudev 2>/dev/null || need+=(libudev-dev)
# (libclang-cpp, which some images ship alone, is not what bindgen loads.)
ls /usr/lib/llvm-*/lib/libclang.so* /usr/lib/llvm-*/lib/libclang-[0-9]*.so* >/dev/null 2>&1 || need+=(libclang-dev)
# Software Vulkan (lavapipe) for wgpu; GL (llvmpipe) and the X libraries winit/eframe load.
ls /usr/share/vulkan/icd.d/lvp_icd*.json >/dev/null 2>&1 || need+=(mesa-vulkan-drivers libvulkan1)
for lib in libEGL_mesa.so.0 libxkbcommon-x11.so.0 libXcursor.so.1 libXrandr.so.2 libXi.so.6 libX11-xcb.so.1 libwayland-client.so.0; do
  ldconfig -p 2>/dev/null | grep -q "$lib" || { need+=(libegl-mesa0 libgl1-mesa-dri libxkbcommon-x11-0 libxcursor1 libxrandr2 libxi6 libx11-xcb1 libwayland-client0); break; }
done
command -v xvfb-run >/dev/null || need+=(xvfb xauth)
# FFmpeg's command-line program decodes video inputs of `p2pt pipeline run` (MP4, MOV, ...).
command -v ffmpeg >/dev/null || need+=(ffmpeg)
if [ ${#need[@]} -gt 0 ]; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    echo "[setup] installing ${need[*]}" >&2
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${need[@]}" >/dev/null
  else
    echo "[setup] please install: ${need[*]}" >&2; exit 1
  fi
fi
"$repo/scripts/setup-libtorch.sh"
