// The live video and its differential shadow in one full-screen pass:
// appended to `shade.wgsl` (the shadow ratio, group 0) and
// `video_gpu.wgsl` (the linearised, undistorted video, group 1), so the
// video is made, darkened and written once — no intermediate video
// texture written and read back, as `fs_video` then `fs_shadowed` would.
// The product is the same as theirs term by term.

@fragment
fn fs_video_shadowed(@builtin(position) p: vec4<f32>) -> @location(0) vec4<f32> {
    return vec4<f32>(video_at(p.xy) * shadow_ratio(p.xy), 0.0);
}
