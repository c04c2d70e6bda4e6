// The camera video on the GPU (video_gpu.rs): one eye's RGB codes are
// linearised through the response's lookup table and resampled through
// the undistortion remap into the renderer's pinhole geometry, in one
// full-screen pass. It is `render::video::undistort(linearise(..))`, term
// by term:
//
//   x_c(z) = lut[c·n + z] / Δt              lut = z_mid·exp(g_c(z)), Δt the exposure
//   out(q) = lerp(lerp(x(x0, y0), x(x0+1, y0), fx),
//                 lerp(x(x0, y0+1), x(x0+1, y0+1), fx), fy)
//
// with (x0, y0, fx, fy) = remap[q]: the integer source pixel and the
// fraction of s = camera.project((q − c)/f, 1), made on the CPU once. A
// neighbour outside the frame is black, and (−2, −2) marks an output pixel
// with no neighbour inside (or behind the camera): black.
//
// Its bindings are group 1, so that the renderer's one-pass video and
// differential shadow (`video_shadowed.wgsl`, this file appended to
// `shade.wgsl`, whose bindings are group 0) can use `video_at` as it is;
// the standalone pass binds an empty group 0. Its names are prefixed `vid_`
// for the same reason.

struct VidParams {
    // The frame's exposure, seconds.
    exposure: f32,
    width: u32,
    height: u32,
    // Codes per channel in the lookup table (2^bits).
    codes: u32,
}

@group(1) @binding(0) var<uniform> vid_p: VidParams;
// The frame's codes, 3 per pixel, pixel-major, two u16 to a word (little-endian).
@group(1) @binding(1) var<storage, read> vid_codes: array<u32>;
// z_mid·exp(g_c(z)), channel-major: lut[c·n + z].
@group(1) @binding(2) var<storage, read> vid_lut: array<f32>;
// Per output pixel: (x0, y0, fx, fy).
@group(1) @binding(3) var vid_remap: texture_2d<f32>;

@vertex
fn vs_video(@builtin(vertex_index) i: u32) -> @builtin(position) vec4<f32> {
    var v = array<vec2<f32>, 3>(vec2<f32>(-1.0, -1.0), vec2<f32>(3.0, -1.0), vec2<f32>(-1.0, 3.0));
    return vec4<f32>(v[i], 0.0, 1.0);
}

// Code k of the frame (k = 3·pixel + channel).
fn vid_code(k: u32) -> u32 {
    return (vid_codes[k >> 1u] >> ((k & 1u) * 16u)) & 0xffffu;
}

// Linear radiance of source pixel (x, y); black outside the frame.
fn vid_radiance(x: i32, y: i32) -> vec3<f32> {
    if x < 0 || y < 0 || x >= i32(vid_p.width) || y >= i32(vid_p.height) {
        return vec3<f32>(0.0);
    }
    let k = 3u * (u32(y) * vid_p.width + u32(x));
    var out = vec3<f32>(0.0);
    for (var c = 0u; c < 3u; c++) {
        // Codes are checked against the table on upload; min() keeps a
        // read in bounds whatever comes.
        let z = min(vid_code(k + c), vid_p.codes - 1u);
        out[c] = vid_lut[c * vid_p.codes + z] / vid_p.exposure;
    }
    return out;
}

// The linear, undistorted video at the output pixel whose centre is pos.
fn video_at(pos: vec2<f32>) -> vec3<f32> {
    // pos is the pixel's centre, (x + ½, y + ½): the pixel is its floor.
    let m = textureLoad(vid_remap, vec2<i32>(pos), 0);
    let x = i32(m.x);
    let y = i32(m.y);
    let a = vid_radiance(x, y);
    let b = vid_radiance(x + 1, y);
    let c = vid_radiance(x, y + 1);
    let d = vid_radiance(x + 1, y + 1);
    let top = a + (b - a) * m.z;
    let bottom = c + (d - c) * m.z;
    return top + (bottom - top) * m.w;
}

@fragment
fn fs_video(@builtin(position) pos: vec4<f32>) -> @location(0) vec4<f32> {
    // Alpha 0: the video is what no object covers (as set_background).
    return vec4<f32>(video_at(pos.xy), 0.0);
}
