//! # p2pt-viewer: wgpu rendering of P2P-T scenes
//!
//! The 3D scene renderer of the workstation (robot, tools, trajectories, cameras), drawing
//! inside egui and offscreen for headless use. It depends on wgpu and nalgebra only, never on
//! tch: compute stays in `p2pt-engine`.
//!
//! - [`scene`]: what a frame shows ([`scene::Scene`]: meshes, ghosts, ribbons, points, image
//!   planes) and from where ([`scene::View`]: orbit camera or a recorded pinhole camera).
//! - [`draw`]: CPU-built draw data (trajectories, fading horizons, axes, grid, frustums, meshes).
//! - [`render`]: one wgpu pipeline per primitive kind ([`render::SceneRenderer`]).
//! - [`offscreen`]: headless rendering with read-back (software Vulkan/GL on GPU-less machines).
//! - [`egui_view`]: the same renderer inside egui via an `egui_wgpu` paint callback.
//! - [`gpu`]: the `Pod` structs mirroring the WGSL shaders (validated by naga in the tests).
//! - [`camera`]: the orbit camera with picking.
//! - [`rrd`]: Rerun recordings (`.rrd`) read back as scenes at a chosen time, for headless renders.

pub mod camera;
pub mod draw;
pub mod egui_view;
pub mod gpu;
pub mod offscreen;
pub mod render;
pub mod rrd;
pub mod scene;

/// Re-exports so downstream code uses the same wgpu as the renderer.
pub mod external {
    pub use nalgebra;
    pub use wgpu;
}
