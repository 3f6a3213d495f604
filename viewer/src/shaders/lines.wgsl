// Polylines and ribbons (trajectories, pose axes, frustums, the grid): pre-expanded on the CPU
// into triangles with a per-vertex colour whose alpha fades along a prediction horizon.
// Mirrors `LineVertex` in `gpu.rs`.

// `frame` and `clip_of` come from frame.wgsl.

struct VertexIn {
    @location(0) position: vec3<f32>,
    @location(1) colour: vec4<f32>,
};

struct VertexOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) colour: vec4<f32>,
};

@vertex
fn vs_main(v: VertexIn) -> VertexOut {
    var out: VertexOut;
    out.clip = clip_of(v.position);
    out.colour = v.colour;
    return out;
}

@fragment
fn fs_main(v: VertexOut) -> @location(0) vec4<f32> {
    return v.colour;
}
