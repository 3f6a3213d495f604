// Images on planes in the scene (a camera's picture on its frustum): textured quads.
// Mirrors `ImageVertex` in `gpu.rs`.

// `frame` and `clip_of` come from frame.wgsl.

struct VertexIn {
    @location(0) position: vec3<f32>,
    @location(1) uv: vec2<f32>,
    @location(2) opacity: f32,
};

struct VertexOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) uv: vec2<f32>,
    @location(1) opacity: f32,
};

@group(1) @binding(0) var image: texture_2d<f32>;
@group(1) @binding(1) var image_sampler: sampler;

@vertex
fn vs_main(v: VertexIn) -> VertexOut {
    var out: VertexOut;
    out.clip = clip_of(v.position);
    out.uv = v.uv;
    out.opacity = v.opacity;
    return out;
}

@fragment
fn fs_main(v: VertexOut) -> @location(0) vec4<f32> {
    let texel = textureSample(image, image_sampler, v.uv);
    return vec4<f32>(texel.rgb, texel.a * v.opacity);
}
