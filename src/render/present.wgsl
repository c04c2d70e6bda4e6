// Shows an 8-bit frame (already encoded through the camera's response) in
// a window, stretched to it, nearest texel. If the window's format is sRGB
// the hardware encodes on write, so the codes are decoded first to come out
// unchanged.

@group(0) @binding(0) var frame: texture_2d<f32>;
// window width, height, sRGB target (1) or not (0), 0
@group(0) @binding(1) var<uniform> p: vec4<f32>;

@vertex
fn vs_full(@builtin(vertex_index) i: u32) -> @builtin(position) vec4<f32> {
    var q = array<vec2<f32>, 3>(vec2<f32>(-1.0, -1.0), vec2<f32>(3.0, -1.0), vec2<f32>(-1.0, 3.0));
    return vec4<f32>(q[i], 0.0, 1.0);
}

fn decode(c: f32) -> f32 {
    if c <= 0.04045 {
        return c / 12.92;
    }
    return pow((c + 0.055) / 1.055, 2.4);
}

@fragment
fn fs_present(@builtin(position) pos: vec4<f32>) -> @location(0) vec4<f32> {
    let dims = vec2<f32>(textureDimensions(frame));
    let q = vec2<i32>(min(floor(pos.xy / p.xy * dims), dims - 1.0));
    var c = textureLoad(frame, q, 0).rgb;
    if p.z > 0.5 {
        c = vec3<f32>(decode(c.r), decode(c.g), decode(c.b));
    }
    return vec4<f32>(c, 1.0);
}
