// Lit meshes (robot links, tools, props): one directional light plus ambient, per-vertex colour.
// Mirrors `MeshVertex` in `gpu.rs`.

// `frame` and `clip_of` come from frame.wgsl.

struct VertexIn {
    @location(0) position: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) colour: vec4<f32>,
};

struct VertexOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) normal_world: vec3<f32>,
    @location(1) colour: vec4<f32>,
};

@vertex
fn vs_main(v: VertexIn) -> VertexOut {
    var out: VertexOut;
    out.clip = clip_of(v.position);
    out.normal_world = v.normal;
    out.colour = v.colour;
    return out;
}

@fragment
fn fs_main(v: VertexOut) -> @location(0) vec4<f32> {
    let n = normalize(v.normal_world);
    let diffuse = max(dot(n, normalize(frame.light_dir_world.xyz)), 0.0);
    let shade = frame.light_dir_world.w + (1.0 - frame.light_dir_world.w) * diffuse;
    return vec4<f32>(v.colour.rgb * shade, v.colour.a);
}
