// Shadow maps: the objects' depth seen along each light, orthographic (the
// lights of lights.json are distant). Depth-only.

@group(0) @binding(0) var<uniform> clip_from_object: mat4x4<f32>;

@vertex
fn vs_shadow(@location(0) p: vec3<f32>) -> @builtin(position) vec4<f32> {
    return clip_from_object * vec4<f32>(p, 1.0);
}
