// The simulated HMD's eye on the GPU: the scene of `camera::sim::scene`
// (`Scene::trace`) traced for every stratified subsample of a pixel, the
// subsamples averaged, then the sensor of `camera::sim::sensor::fast` with
// one normal per sample. The maths and its sources are in `mod.rs`; every
// branch here mirrors one of `Scene::trace`'s, in the same order.

struct Frame {
    // world ← eye rotation (environment lookups only).
    world_from_eye: mat3x3<f32>,
    // marker ← eye rotation and translation; marker_t.w = 1 with a marker.
    marker_rot: mat3x3<f32>,
    marker_t: vec4<f32>,
    // The ball's centre in the eye frame, and its radius.
    ball: vec4<f32>,
    // The ball's reflectance ρ, and the camera body's radius.
    rho: vec4<f32>,
    // The camera body's radiance.
    body: vec4<f32>,
    // The marker's light E/π (radiance of reflectance 1).
    light: vec4<f32>,
    // The texture map: px_per_metre (x, y), offset_px (x, y).
    tex_map: vec4<f32>,
    // k_c: mean electrons per unit radiance (exposure × sensitivity × aperture).
    k: vec4<f32>,
    // s = g·A/(0.98 W) (ADC codes per electron), W, σ_r, A.
    sensor: vec4<f32>,
    // width, height, aa, noise (0/1).
    dims: vec4<u32>,
    // texture width, texture height, eye, offset of this eye's codes.
    tex_dims: vec4<u32>,
    // seed (lo, hi), frame seq (lo, hi).
    key: vec4<u32>,
}

// Read-only storage, not a uniform: lavapipe (Mesa 22) recompiles, at
// every dispatch with new uniforms, a shader whose loop bound (the
// antialiasing samples below) is a uniform, and never frees the old one
// (see shade.wgsl). WGSL lays the struct out the same in both.
@group(0) @binding(0) var<storage, read> f: Frame;
// Per pixel, aa² camera-frame unit rays (row-major subsamples); w: the
// pixel's vignetting factor.
@group(0) @binding(1) var<storage, read> rays: array<vec4<f32>>;
@group(0) @binding(2) var env: texture_2d<f32>;
// The marker's reflectance per texel (ImageTarget::reflectance of it).
@group(0) @binding(3) var<storage, read> marker: array<f32>;
// Output code per ADC code.
@group(0) @binding(4) var<storage, read> table: array<u32>;
@group(0) @binding(5) var<storage, read_write> codes: array<u32>;

const PI: f32 = 3.14159265358979;
const TAU: f32 = 6.28318530717959;

// WGSL lets atan2 be 4096 ULP off and sin/cos 2⁻¹¹ (absolute). lavapipe's
// atan2/acos moved lat-long lookups by about a hundredth of a texel: two
// codes at a window's edge, on 0.1% of the pixels, where the shader's own
// give none. So the shader carries its own, from Cephes (S. L. Moshier,
// *Methods and Programs for Mathematical Functions*, 1989; its single-
// precision atanf, sinf and cosf), good to about 1 ULP, so that neither the
// lookups nor the normals depend on the driver's approximations (lavapipe's
// sin/cos gave the same noisy frame to the code).

// atan(x) for x ≥ 0: reduced to |t| ≤ tan(π/8), then Cephes's polynomial.
fn atan_pos(x: f32) -> f32 {
    var base = 0.0;
    var t = x;
    if x > 2.414213562373095 {
        base = PI / 2.0;
        t = -1.0 / x;
    } else if x > 0.4142135623730950 {
        base = PI / 4.0;
        t = (x - 1.0) / (x + 1.0);
    }
    let z = t * t;
    return base + ((((8.05374449538e-2 * z - 1.38776856032e-1) * z + 1.99777106478e-1) * z - 3.33329491539e-1) * z * t + t);
}

// atan2(y, x) ∈ [−π, π], as f64::atan2.
fn atan2_precise(y: f32, x: f32) -> f32 {
    let ax = abs(x);
    let ay = abs(y);
    if ax == 0.0 && ay == 0.0 {
        return 0.0;
    }
    var a: f32;
    if ay <= ax {
        a = atan_pos(ay / ax);
    } else {
        a = PI / 2.0 - atan_pos(ax / ay);
    }
    if x < 0.0 {
        a = PI - a;
    }
    if y < 0.0 {
        a = -a;
    }
    return a;
}

// (sin, cos) of 2π·m/2²⁴ for a 24-bit integer m, reduced exactly on the
// integer: quadrant q and a remainder in [−π/4, π/4), then Cephes's sinf
// and cosf polynomials, turned by q·π/2.
fn sincos_turns24(m: u32) -> vec2<f32> {
    var q = m >> 22u;
    var r = i32(m & 0x3fffffu);
    if r >= 0x200000 {
        r -= 0x400000;
        q += 1u;
    }
    let x = (PI / 2.0) * f32(r) / 4194304.0;
    let z = x * x;
    let s = ((-1.9515295891e-4 * z + 8.3321608736e-3) * z - 1.6666654611e-1) * z * x + x;
    let c = ((2.443315711809948e-5 * z - 1.388731625493765e-3) * z + 4.166664568298827e-2) * z * z - 0.5 * z + 1.0;
    switch q & 3u {
        case 0u: {
            return vec2<f32>(s, c);
        }
        case 1u: {
            return vec2<f32>(c, -s);
        }
        case 2u: {
            return vec2<f32>(-s, -c);
        }
        default: {
            return vec2<f32>(-c, s);
        }
    }
}

// LatLongMap::sample: u = atan2(x, −z)/(2π) + ½, v = acos(y)/π; bilinear
// at (u·W − ½, v·H − ½), u wrapping, v clamped to the texel centres.
fn env_radiance(d_eye: vec3<f32>) -> vec3<f32> {
    let d = f.world_from_eye * d_eye;
    let u = atan2_precise(d.x, -d.z) / TAU + 0.5;
    // acos(y) of the unit d, as the angle of (√(x² + z²), y): no loss near
    // the poles.
    let v = atan2_precise(sqrt(d.x * d.x + d.z * d.z), d.y) / PI;
    let dims = vec2<i32>(textureDimensions(env));
    let w = f32(dims.x);
    let h = f32(dims.y);
    let x = u * w - 0.5;
    let y = clamp(v * h - 0.5, 0.0, h - 1.0);
    let x0 = floor(x);
    let y0 = floor(y);
    let fx = x - x0;
    let fy = y - y0;
    // rem_euclid on integers (x0 ≥ −1).
    let xa = ((i32(x0) % dims.x) + dims.x) % dims.x;
    let xb = (xa + 1) % dims.x;
    let ya = i32(y0);
    let yb = min(ya + 1, dims.y - 1);
    let a = textureLoad(env, vec2<i32>(xa, ya), 0).xyz;
    let b = textureLoad(env, vec2<i32>(xb, ya), 0).xyz;
    let c = textureLoad(env, vec2<i32>(xa, yb), 0).xyz;
    let e = textureLoad(env, vec2<i32>(xb, yb), 0).xyz;
    let top = a * (1.0 - fx) + b * fx;
    let bot = c * (1.0 - fx) + e * fx;
    return top * (1.0 - fy) + bot * fy;
}

// card::plane_hit with ImageTarget::reflectance: (t, ρ), t < 0 for none.
fn card_hit(o_eye: vec3<f32>, d_eye: vec3<f32>) -> vec2<f32> {
    let none = vec2<f32>(-1.0, 0.0);
    if f.marker_t.w < 0.5 {
        return none;
    }
    let o = f.marker_rot * o_eye + f.marker_t.xyz;
    let d = f.marker_rot * d_eye;
    if abs(d.z) < 1e-12 {
        return none;
    }
    let t = -o.z / d.z;
    if !(t > 1e-9) {
        return none;
    }
    let p = o + d * t;
    let i = floor(f.tex_map.x * p.x + f.tex_map.z);
    let j = floor(f.tex_map.y * p.y + f.tex_map.w);
    // Written so that NaN fails it.
    if !(i >= 0.0 && j >= 0.0 && i < f32(f.tex_dims.x) && j < f32(f.tex_dims.y)) {
        return none;
    }
    return vec2<f32>(t, marker[u32(j) * f.tex_dims.x + u32(i)]);
}

// Scene::trace for the camera-frame unit ray d.
fn trace(d: vec3<f32>) -> vec3<f32> {
    let card = card_hit(vec3<f32>(0.0), d);
    let c = f.ball.xyz;
    let r = f.ball.w;
    // |t d − c|² = r²: t = d·c ± √((d·c)² − (|c|² − r²)); the nearer, if ahead.
    let b = dot(d, c);
    let disc = b * b - (dot(c, c) - r * r);
    var ball_t = -1.0;
    if disc >= 0.0 {
        let t = b - sqrt(disc);
        if t > 0.0 {
            ball_t = t;
        }
    }
    let has_ball = ball_t > 0.0;
    if card.x > 0.0 && !(has_ball && card.x > ball_t) {
        return f.light.xyz * card.y;
    }
    if !has_ball {
        return env_radiance(d);
    }
    let p = d * ball_t;
    let n = (p - c) / r;
    let refl = d - 2.0 * dot(d, n) * n;
    // p + s·refl against the camera body (radius rho.w at the origin).
    let body = f.rho.w;
    let bb = dot(refl, p);
    let body_disc = bb * bb - (dot(p, p) - body * body);
    var sb = -1.0;
    if body > 0.0 && body_disc >= 0.0 {
        let s = -bb - sqrt(body_disc);
        if s > 0.0 {
            sb = s;
        }
    }
    let card2 = card_hit(p, refl);
    var l: vec3<f32>;
    if sb > 0.0 && card2.x > 0.0 && card2.x < sb {
        l = f.light.xyz * card2.y;
    } else if sb > 0.0 {
        l = f.body.xyz;
    } else if card2.x > 0.0 {
        l = f.light.xyz * card2.y;
    } else {
        l = env_radiance(refl);
    }
    return l * f.rho.xyz;
}

// PCG4D (Jarzynski & Olano, "Hash Functions for GPU Rendering", JCGT 9(3),
// 2020): four 32-bit words in, four well-mixed words out.
fn pcg4d(v0: vec4<u32>) -> vec4<u32> {
    var v = v0 * 1664525u + 1013904223u;
    v.x += v.y * v.w;
    v.y += v.z * v.x;
    v.z += v.x * v.y;
    v.w += v.y * v.z;
    v ^= v >> vec4<u32>(16u);
    v.x += v.y * v.w;
    v.y += v.z * v.x;
    v.z += v.x * v.y;
    v.w += v.y * v.z;
    return v;
}

// Three standard normals for pixel `pix` of this eye and frame: the hash of
// (pixel, eye, seq), re-hashed with the seed, through Box–Muller.
fn normals(pix: u32) -> vec3<f32> {
    var h = pcg4d(vec4<u32>(pix, f.tex_dims.z, f.key.z, f.key.w));
    h = pcg4d(h + vec4<u32>(f.key.x, f.key.y, ~f.key.x, ~f.key.y));
    let scale = 1.0 / 16777216.0;
    // u₁ ∈ (0, 1] (never 0: ln), u₂ ∈ [0, 1), 24 bits each.
    let r0 = sqrt(-2.0 * log((f32(h.x >> 8u) + 1.0) * scale));
    let r1 = sqrt(-2.0 * log((f32(h.z >> 8u) + 1.0) * scale));
    let a0 = sincos_turns24(h.y >> 8u);
    let a1 = sincos_turns24(h.w >> 8u);
    return vec3<f32>(r0 * a0.y, r0 * a0.x, r1 * a1.y);
}

@compute @workgroup_size(8, 8)
fn cs_eye(@builtin(global_invocation_id) g: vec3<u32>) {
    let w = f.dims.x;
    if g.x >= w || g.y >= f.dims.y {
        return;
    }
    let pix = g.y * w + g.x;
    let n = f.dims.z * f.dims.z;
    let nf = f32(n);
    var acc = vec3<f32>(0.0);
    var vignette = 1.0;
    for (var s = 0u; s < n; s++) {
        let ray = rays[pix * n + s];
        vignette = ray.w;
        acc += trace(ray.xyz) / nf;
    }
    // The sensor: λ = L·k·v; e = min(λ + √(λ + σ_r²)·z, W); a = ⌊clamp(e·s, 0, A) + ½⌋.
    let lambda = acc * f.k.xyz * vignette;
    var z = vec3<f32>(0.0);
    if f.dims.w != 0u {
        z = normals(pix);
    }
    let sigma2 = f.sensor.z * f.sensor.z;
    let e = min(lambda + sqrt(lambda + sigma2) * z, vec3<f32>(f.sensor.y));
    // max/min, not clamp: a NaN reads ADC code 0, as on the CPU.
    let a = floor(min(max(e * f.sensor.x, vec3<f32>(0.0)), vec3<f32>(f.sensor.w)) + 0.5);
    let last = arrayLength(&table) - 1u;
    let out = f.tex_dims.w + 3u * pix;
    codes[out] = table[min(u32(a.x), last)];
    codes[out + 1u] = table[min(u32(a.y), last)];
    codes[out + 2u] = table[min(u32(a.z), last)];
}
