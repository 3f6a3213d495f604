//! GPU-side structs shared with the WGSL shaders in `src/shaders/`: `#[repr(C)]`, `Pod`, with
//! their sizes checked next to the layouts they mirror.

use bytemuck::{Pod, Zeroable};

/// The mesh shader (`shaders/frame.wgsl` + `shaders/mesh.wgsl`).
pub const MESH_WGSL: &str = concat!(include_str!("shaders/frame.wgsl"), include_str!("shaders/mesh.wgsl"));
/// The line/ribbon shader (`shaders/frame.wgsl` + `shaders/lines.wgsl`).
pub const LINES_WGSL: &str = concat!(include_str!("shaders/frame.wgsl"), include_str!("shaders/lines.wgsl"));

/// The point-cloud shader (`shaders/frame.wgsl` + `shaders/points.wgsl`).
pub const POINTS_WGSL: &str = concat!(include_str!("shaders/frame.wgsl"), include_str!("shaders/points.wgsl"));
/// The image-plane shader (`shaders/frame.wgsl` + `shaders/images.wgsl`).
pub const IMAGES_WGSL: &str = concat!(include_str!("shaders/frame.wgsl"), include_str!("shaders/images.wgsl"));
/// The shader copying the 3D view into egui's pass (`shaders/blit.wgsl`, stand-alone).
pub const BLIT_WGSL: &str = include_str!("shaders/blit.wgsl");

/// Every shader with its file name, for validation.
pub const SHADERS: [(&str, &str); 5] = [
    ("mesh.wgsl", MESH_WGSL),
    ("lines.wgsl", LINES_WGSL),
    ("points.wgsl", POINTS_WGSL),
    ("images.wgsl", IMAGES_WGSL),
    ("blit.wgsl", BLIT_WGSL),
];

/// Per-frame uniforms (`FrameUniforms` in both shaders).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct FrameUniforms {
    /// Column-major `view_from_world`.
    pub view_from_world: [[f32; 4]; 4],
    /// Column-major `clip_from_view` (wgpu clip space: depth 0–1).
    pub clip_from_view: [[f32; 4]; 4],
    /// Direction towards the light (world) in xyz; ambient fraction in w.
    pub light_dir_world: [f32; 4],
}

/// A mesh vertex (`VertexIn` of `mesh.wgsl`).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct MeshVertex {
    /// Position (world, m).
    pub position: [f32; 3],
    /// Unit normal (world).
    pub normal: [f32; 3],
    /// Linear RGBA.
    pub colour: [f32; 4],
}

/// A line/ribbon vertex (`VertexIn` of `lines.wgsl`).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct LineVertex {
    /// Position (world, m).
    pub position: [f32; 3],
    /// Linear RGBA (alpha fades along prediction horizons).
    pub colour: [f32; 4],
}

/// One point of a point cloud (`InstanceIn` of `points.wgsl`), drawn as a round sprite.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct PointInstance {
    /// Position (world, m).
    pub position: [f32; 3],
    /// Diameter (m).
    pub size: f32,
    /// Linear RGBA.
    pub colour: [f32; 4],
}

/// An image-plane vertex (`VertexIn` of `images.wgsl`).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct ImageVertex {
    /// Position (world, m).
    pub position: [f32; 3],
    /// Texture coordinates (0,0 top left).
    pub uv: [f32; 2],
    /// Opacity multiplying the texel's alpha.
    pub opacity: f32,
}

/// The blit shader's uniforms (`BlitUniforms` of `blit.wgsl`).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct BlitUniforms {
    /// 1 when the target is not sRGB and the shader encodes its output.
    pub encode: u32,
    /// Padding to 16 bytes.
    pub pad: [u32; 3],
}

impl MeshVertex {
    /// The vertex buffer layout matching `mesh.wgsl` locations 0–2.
    pub const ATTRIBUTES: [wgpu::VertexAttribute; 3] =
        wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3, 2 => Float32x4];
}

impl LineVertex {
    /// The vertex buffer layout matching `lines.wgsl` locations 0–1.
    pub const ATTRIBUTES: [wgpu::VertexAttribute; 2] = wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x4];
}

impl PointInstance {
    /// The instance buffer layout matching `points.wgsl` locations 0–2.
    pub const ATTRIBUTES: [wgpu::VertexAttribute; 3] =
        wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32, 2 => Float32x4];
}

impl ImageVertex {
    /// The vertex buffer layout matching `images.wgsl` locations 0–2.
    pub const ATTRIBUTES: [wgpu::VertexAttribute; 3] =
        wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x2, 2 => Float32];
}

// Sizes the WGSL layouts expect (mat4x4<f32> = 64 bytes, vec4 = 16, vertex strides).
const _: () = assert!(std::mem::size_of::<FrameUniforms>() == 64 + 64 + 16);
const _: () = assert!(std::mem::size_of::<MeshVertex>() == 40);
const _: () = assert!(std::mem::size_of::<LineVertex>() == 28);
const _: () = assert!(std::mem::size_of::<PointInstance>() == 32);
const _: () = assert!(std::mem::size_of::<ImageVertex>() == 24);
const _: () = assert!(std::mem::size_of::<BlitUniforms>() == 16);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_shader_validates_with_naga() {
        for (name, source) in SHADERS {
            let module =
                naga::front::wgsl::parse_str(source).unwrap_or_else(|e| panic!("{name}: {}", e.emit_to_string(source)));
            naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::empty())
                .validate(&module)
                .unwrap_or_else(|e| panic!("{name}: {e:?}"));
            for entry in ["vs_main", "fs_main"] {
                assert!(
                    module.entry_points.iter().any(|e| e.name == entry),
                    "{name}: no {entry}"
                );
            }
        }
    }

    #[test]
    fn vertex_attributes_cover_the_struct() {
        let last = MeshVertex::ATTRIBUTES[2];
        assert_eq!(last.offset as usize + 16, std::mem::size_of::<MeshVertex>());
        let last = LineVertex::ATTRIBUTES[1];
        assert_eq!(last.offset as usize + 16, std::mem::size_of::<LineVertex>());
        let last = PointInstance::ATTRIBUTES[2];
        assert_eq!(last.offset as usize + 16, std::mem::size_of::<PointInstance>());
        let last = ImageVertex::ATTRIBUTES[2];
        assert_eq!(last.offset as usize + 4, std::mem::size_of::<ImageVertex>());
    }
}
