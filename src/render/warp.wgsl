// The HMD's distortion mesh: each vertex carries its display position and
// where it samples the eye image (hmd.rs: the lens pre-distortion); the
// fragment reads the eye's accumulated frame bilinearly (pixel centres at
// integers, as OpenCV), black outside it.

@group(0) @binding(0) var<storage, read> img: array<vec4<f32>>;
// eye width, eye height, output width, 0
@group(0) @binding(1) var<uniform> p: vec4<f32>;

struct V {
    @builtin(position) pos: vec4<f32>,
    @location(0) src: vec2<f32>,
};

@vertex
fn vs_warp(@location(0) d: vec2<f32>, @location(1) s: vec2<f32>) -> V {
    var o: V;
    o.pos = vec4<f32>(2.0 * d.x / p.z - 1.0, 1.0 - 2.0 * d.y / p.y, 0.0, 1.0);
    o.src = s;
    return o;
}

fn texel(x: i32, y: i32) -> vec4<f32> {
    let w = i32(p.x);
    let h = i32(p.y);
    if x < 0 || y < 0 || x >= w || y >= h {
        return vec4<f32>(0.0);
    }
    return img[y * w + x];
}

@fragment
fn fs_warp(v: V) -> @location(0) vec4<f32> {
    let q0 = floor(v.src);
    let f = v.src - q0;
    let x = i32(q0.x);
    let y = i32(q0.y);
    let a = mix(texel(x, y), texel(x + 1, y), f.x);
    let b = mix(texel(x, y + 1), texel(x + 1, y + 1), f.x);
    return mix(a, b, f.y);
}
