//! # p2pt-viewer: wgpu rendering of P2P-T scenes
//!
//! The 3D scene renderer of the workstation (robot, tools, trajectories, cameras), drawing
//! inside egui and offscreen for headless use. It depends on wgpu and nalgebra only, never on
//! tch: compute stays in `p2pt-engine`. The renderers themselves arrive with the workstation
//! issue; this crate already fixes the wgpu version the whole workspace shares.

/// Re-exports so downstream code uses the same wgpu as the renderer.
pub mod external {
    pub use nalgebra;
    pub use wgpu;
}
