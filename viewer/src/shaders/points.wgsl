// Point clouds (e.g. from depth): one instance per point, expanded to a round view-facing
// sprite `size` metres across. Mirrors `PointInstance` in `gpu.rs`.

// `frame` comes from frame.wgsl.

struct InstanceIn {
    @location(0) position: vec3<f32>,
    @location(1) size: f32,
    @location(2) colour: vec4<f32>,
};

struct VertexOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) corner: vec2<f32>,
    @location(1) colour: vec4<f32>,
};

@vertex
fn vs_main(@builtin(vertex_index) index: u32, p: InstanceIn) -> VertexOut {
    // Two triangles: (-1,-1) (1,-1) (1,1) / (-1,-1) (1,1) (-1,1).
    var corners = array<vec2<f32>, 6>(
        vec2<f32>(-1.0, -1.0), vec2<f32>(1.0, -1.0), vec2<f32>(1.0, 1.0),
        vec2<f32>(-1.0, -1.0), vec2<f32>(1.0, 1.0), vec2<f32>(-1.0, 1.0),
    );
    let corner = corners[index % 6u];
    let centre = frame.view_from_world * vec4<f32>(p.position, 1.0);
    let offset = vec4<f32>(corner * (p.size * 0.5), 0.0, 0.0);
    var out: VertexOut;
    out.clip = frame.clip_from_view * (centre + offset);
    out.corner = corner;
    out.colour = p.colour;
    return out;
}

@fragment
fn fs_main(v: VertexOut) -> @location(0) vec4<f32> {
    if (dot(v.corner, v.corner) > 1.0) {
        discard;
    }
    return v.colour;
}
