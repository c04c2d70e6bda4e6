// The accumulation buffer (Haeberli & Akeley 1990, as the paper used it):
// acc ← w·frame (first sample) or acc + w·frame, per pixel, w = 1/N.

@group(0) @binding(0) var frame: texture_2d<f32>;
@group(0) @binding(1) var<storage, read_write> acc: array<vec4<f32>>;
// weight, first (1: overwrite), width, height
@group(0) @binding(2) var<uniform> p: vec4<f32>;

@compute @workgroup_size(8, 8)
fn cs_accum(@builtin(global_invocation_id) g: vec3<u32>) {
    let w = u32(p.z);
    if g.x >= w || g.y >= u32(p.w) {
        return;
    }
    let i = g.y * w + g.x;
    let v = textureLoad(frame, vec2<i32>(g.xy), 0) * p.x;
    if p.y > 0.5 {
        acc[i] = v;
    } else {
        acc[i] = acc[i] + v;
    }
}
