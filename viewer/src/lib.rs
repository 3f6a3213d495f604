//! # p2pt-viewer: wgpu rendering of P2P-T scenes
//!
//! The 3D scene renderer of the workstation (robot, tools, trajectories, cameras), drawing
//! inside egui and offscreen for headless use. It depends on wgpu and nalgebra only, never on
//! tch: compute stays in `p2pt-engine`.
//!
//! So far: the GPU structs and WGSL shaders of the mesh and line renderers ([`gpu`], validated
//! by naga in the tests, no GPU needed), the orbit camera with picking ([`camera`]), and the
//! CPU-built draw data for trajectories, predicted horizons and pose axes ([`draw`]). The wgpu
//! pipelines, the egui paint callback and offscreen rendering come next.

pub mod camera;
pub mod draw;
pub mod gpu;

/// Re-exports so downstream code uses the same wgpu as the renderer.
pub mod external {
    pub use nalgebra;
    pub use wgpu;
}
