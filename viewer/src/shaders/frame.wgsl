// Shared by every shader (prepended by `gpu.rs`): the per-frame uniforms, mirroring
// `FrameUniforms` in `gpu.rs`.

struct FrameUniforms {
    view_from_world: mat4x4<f32>,
    clip_from_view: mat4x4<f32>,
    light_dir_world: vec4<f32>,   // xyz: direction towards the light; w: ambient
};

@group(0) @binding(0) var<uniform> frame: FrameUniforms;

fn clip_of(position: vec3<f32>) -> vec4<f32> {
    return frame.clip_from_view * frame.view_from_world * vec4<f32>(position, 1.0);
}
