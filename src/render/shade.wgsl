// The environment-illumination pass, diffuse: a mesh posed in the camera
// frame, projected through the calibrated pinhole intrinsics (OpenCV pixel
// centres), shaded as albedo × E(n)/π read from the diffuse lat-long map by
// the world-frame normal; over the linear camera frame as background.
// Output: linear radiance, alpha = 1 where the object covers the pixel.

struct U {
    cam_from_obj: mat4x4<f32>,
    world_from_obj: mat4x4<f32>,
    // fx, fy, cx, cy (pixels)
    intr: vec4<f32>,
    // width, height, near, far
    size: vec4<f32>,
    albedo: vec4<f32>,
    // Sub-pixel offset of this accumulation sample (pixels), 0, 0.
    jitter: vec4<f32>,
    world_from_cam: mat4x4<f32>,
    // Phong specular weight k_s of the glossy map; its layout (0 lat-long,
    // 1 dual paraboloid), 0, 0.
    spec: vec4<f32>,
};

@group(0) @binding(0) var<uniform> u: U;
@group(0) @binding(1) var diffuse: texture_2d<f32>;
@group(0) @binding(2) var background: texture_2d<f32>;
@group(0) @binding(3) var glossy: texture_2d<f32>;
// The skin (albedo) texture, linear; 1×1 white when the object has none.
@group(0) @binding(4) var skin: texture_2d<f32>;

// Which of the paper's passes this object runs (pipeline constants).
override SKIN: bool = true;
override GLOSSY: bool = true;

// Shadows on the catcher plane (shadow.rs): light k's orthographic
// clip-from-camera matrix, its camera-frame direction, irradiance (Σ L·dω)
// and (tan α, metres per shadow texel, depth range m, bias m).
struct ShadowLight {
    clip_from_cam: mat4x4<f32>,
    dir: vec4<f32>,
    e: vec4<f32>,
    p: vec4<f32>,
};
struct Shadows {
    world_from_cam: mat4x4<f32>,
    // Camera-frame plane: unit normal n and n·P₀.
    plane: vec4<f32>,
    // Number of lights (0: no catcher); the masked pixel circle cx, cy, r.
    info: vec4<f32>,
    // The catcher disc's centre (camera frame) and radius.
    disc: vec4<f32>,
    lights: array<ShadowLight, 4>,
};
// A read-only storage buffer, not a uniform: lavapipe (Mesa 22) inlines
// the uniforms that bound a loop or decide a branch and, with no variant
// cache, compiles the shader anew at every draw that binds new uniforms
// (`update_inline_shader_state`), never freeing the old one: the lights'
// loop below made it recompile this pass every frame, 2.4 MiB of JIT code
// and ~60 ms a frame at 320×240. Storage loads are never inlined; WGSL lays
// the struct out the same in both address spaces.
@group(0) @binding(5) var<storage, read> sh: Shadows;
@group(0) @binding(6) var shadow_maps: texture_depth_2d_array;

struct VOut {
    // Invariant: the paper's passes redraw it with depth test EQUAL.
    @builtin(position) @invariant pos: vec4<f32>,
    @location(0) n: vec3<f32>,
    // World-frame direction from the camera to the surface.
    @location(1) v: vec3<f32>,
    @location(2) uv: vec2<f32>,
};

@vertex
fn vs_mesh(@location(0) p: vec3<f32>, @location(1) n: vec3<f32>, @location(2) uv: vec2<f32>) -> VOut {
    let c = u.cam_from_obj * vec4<f32>(p, 1.0);
    let z = c.z;
    // Pixel u = fx·x/z + cx has its centre at framebuffer x = u + 0.5, so
    // x_ndc = 2(u + 0.5)/W − 1; multiplied through by w = z.
    let px = u.intr.x * c.x + (u.intr.z + 0.5 + u.jitter.x) * z;
    let py = u.intr.y * c.y + (u.intr.w + 0.5 + u.jitter.y) * z;
    let x = 2.0 * px / u.size.x - z;
    let y = z - 2.0 * py / u.size.y;
    let near = u.size.z;
    let far = u.size.w;
    var o: VOut;
    o.pos = vec4<f32>(x, y, (z - near) * far / (far - near), z);
    o.n = (u.world_from_obj * vec4<f32>(n, 0.0)).xyz;
    o.v = (u.world_from_cam * vec4<f32>(c.xyz, 0.0)).xyz;
    o.uv = uv;
    return o;
}

// Bilinear read of the lat-long map (DESIGN.md: u = atan2(x, −z)/2π + ½,
// v = acos(y)/π), u wrapping, v clamped — as `LatLongMap::sample`.
fn latlong(t: texture_2d<f32>, d: vec3<f32>) -> vec3<f32> {
    let dims = vec2<f32>(textureDimensions(t));
    let uu = atan2(d.x, -d.z) / 6.2831853 + 0.5;
    let vv = acos(clamp(d.y, -1.0, 1.0)) / 3.1415927;
    let x = uu * dims.x - 0.5;
    let y = clamp(vv * dims.y - 0.5, 0.0, dims.y - 1.0);
    let x0 = floor(x);
    let y0 = floor(y);
    let fx = x - x0;
    let fy = y - y0;
    let w = i32(dims.x);
    let h = i32(dims.y);
    let xa = ((i32(x0) % w) + w) % w;
    let xb = (xa + 1) % w;
    let ya = i32(y0);
    let yb = min(ya + 1, h - 1);
    let a = textureLoad(t, vec2<i32>(xa, ya), 0).rgb;
    let b = textureLoad(t, vec2<i32>(xb, ya), 0).rgb;
    let c = textureLoad(t, vec2<i32>(xa, yb), 0).rgb;
    let e = textureLoad(t, vec2<i32>(xb, yb), 0).rgb;
    return mix(mix(a, b, fx), mix(c, e, fx), fy);
}

// Bilinear read of a dual-paraboloid image (front | back, each N², as
// `illum::formats_disc`: Heidrich & Seidel 1998 with +Y at the front's
// centre): front (y ≥ 0) (a, b) = (x, z)/(1 + y), back (x, −z)/(1 − y);
// u = (a + 1)/2, v = (b + 1)/2; clamped within the half.
fn paraboloid(t: texture_2d<f32>, d: vec3<f32>) -> vec3<f32> {
    let n = f32(textureDimensions(t).y);
    let front = d.y >= 0.0;
    var ab: vec2<f32>;
    var x0 = 0;
    if front {
        ab = vec2<f32>(d.x, d.z) / (1.0 + d.y);
    } else {
        ab = vec2<f32>(d.x, -d.z) / (1.0 - d.y);
        x0 = i32(n);
    }
    let q = clamp((ab + 1.0) * 0.5 * n - 0.5, vec2<f32>(0.0), vec2<f32>(n - 1.0));
    let q0 = floor(q);
    let f = q - q0;
    let last = i32(n) - 1;
    let a = vec2<i32>(q0);
    let b = min(a + vec2<i32>(1, 1), vec2<i32>(last, last));
    let t00 = textureLoad(t, vec2<i32>(a.x + x0, a.y), 0).rgb;
    let t10 = textureLoad(t, vec2<i32>(b.x + x0, a.y), 0).rgb;
    let t01 = textureLoad(t, vec2<i32>(a.x + x0, b.y), 0).rgb;
    let t11 = textureLoad(t, vec2<i32>(b.x + x0, b.y), 0).rgb;
    return mix(mix(t00, t10, f.x), mix(t01, t11, f.x), f.y);
}

// The glossy map by reflection direction, in its layout.
fn glossy_at(r: vec3<f32>) -> vec3<f32> {
    if u.spec.y > 0.5 {
        return paraboloid(glossy, r);
    }
    return latlong(glossy, r);
}

// Bilinear, repeating: texture coordinates (0, 0) at the top-left corner.
fn skin_at(uv: vec2<f32>) -> vec3<f32> {
    let dims = vec2<f32>(textureDimensions(skin));
    let q = uv * dims - 0.5;
    let q0 = floor(q);
    let f = q - q0;
    let w = vec2<i32>(dims);
    let a = (vec2<i32>(q0) % w + w) % w;
    let b = (a + vec2<i32>(1, 1)) % w;
    let t00 = textureLoad(skin, a, 0).rgb;
    let t10 = textureLoad(skin, vec2<i32>(b.x, a.y), 0).rgb;
    let t01 = textureLoad(skin, vec2<i32>(a.x, b.y), 0).rgb;
    let t11 = textureLoad(skin, b, 0).rgb;
    return mix(mix(t00, t10, f.x), mix(t01, t11, f.x), f.y);
}

@fragment
fn fs_mesh(v: VOut) -> @location(0) vec4<f32> {
    // Diffuse by the normal; glossy (view-independent, prefiltered with the
    // normalised Phong lobe) by the reflection of the view direction.
    let n = normalize(v.n);
    var albedo = u.albedo.rgb;
    if SKIN {
        albedo = albedo * skin_at(v.uv);
    }
    var c = albedo * latlong(diffuse, n);
    if GLOSSY {
        c = c + u.spec.x * glossy_at(reflect(normalize(v.v), n));
    }
    return vec4<f32>(c, 1.0);
}

// The paper's passes (Agusanto et al. 2003, §4), blended in the
// framebuffer: the skin texture (albedo), then the diffuse illumination
// with (DST_COLOR, ONE_MINUS_SRC_ALPHA) — with source alpha 1 that is
// dst·E —, then the glossy term added with (ONE, ONE).
@fragment
fn fs_paper_skin(v: VOut) -> @location(0) vec4<f32> {
    var albedo = u.albedo.rgb;
    if SKIN {
        albedo = albedo * skin_at(v.uv);
    }
    return vec4<f32>(albedo, 1.0);
}

@fragment
fn fs_paper_diffuse(v: VOut) -> @location(0) vec4<f32> {
    return vec4<f32>(latlong(diffuse, normalize(v.n)), 1.0);
}

@fragment
fn fs_paper_glossy(v: VOut) -> @location(0) vec4<f32> {
    let n = normalize(v.n);
    return vec4<f32>(u.spec.x * glossy_at(reflect(normalize(v.v), n)), 0.0);
}

@vertex
fn vs_bg(@builtin(vertex_index) i: u32) -> @builtin(position) vec4<f32> {
    var p = array<vec2<f32>, 3>(vec2<f32>(-1.0, -1.0), vec2<f32>(3.0, -1.0), vec2<f32>(-1.0, 3.0));
    return vec4<f32>(p[i], 1.0, 1.0);
}

// Shadow-map depth (metres from the map's near plane) at texel t; none
// outside the map.
fn shadow_depth(k: i32, t: vec2<f32>) -> f32 {
    let s = i32(textureDimensions(shadow_maps).x);
    let q = vec2<i32>(floor(t));
    if q.x < 0 || q.y < 0 || q.x >= s || q.y >= s {
        return 1e30;
    }
    return textureLoad(shadow_maps, q, k, 0) * sh.lights[k].p.z;
}

// Tap i of n on the unit disc, evenly spread (Vogel's golden-angle spiral:
// r = √((i + ½)/n), θ = 2.39996·i).
fn vogel(i: i32, n: i32) -> vec2<f32> {
    let r = sqrt((f32(i) + 0.5) / f32(n));
    let a = 2.3999632 * f32(i);
    return r * vec2<f32>(cos(a), sin(a));
}

// The visible fraction of light k from the camera-frame point x: PCSS
// (shadow.rs) — a 16-tap blocker search over the widest possible penumbra,
// then PCF over the disc of radius (d_r − d_b)·tan α, 64 taps.
fn visibility(k: i32, x: vec3<f32>) -> f32 {
    let l = sh.lights[k];
    let q = l.clip_from_cam * vec4<f32>(x, 1.0);
    let s = f32(textureDimensions(shadow_maps).x);
    let t = vec2<f32>((q.x * 0.5 + 0.5) * s, (0.5 - q.y * 0.5) * s);
    let zr = q.z * l.p.z - l.p.w;
    let search = clamp(zr * l.p.x / l.p.y, 1.0, 64.0);
    var sum = 0.0;
    var n = 0.0;
    for (var i = 0; i < 16; i++) {
        let z = shadow_depth(k, t + vogel(i, 16) * search);
        if z < zr {
            sum += z;
            n += 1.0;
        }
    }
    if n == 0.0 {
        return 1.0;
    }
    let r = clamp((zr - sum / n) * l.p.x / l.p.y, 0.5, 64.0);
    var lit = 0.0;
    for (var i = 0; i < 64; i++) {
        if shadow_depth(k, t + vogel(i, 64) * r) >= zr {
            lit += 1.0;
        }
    }
    return lit / 64.0;
}

// The factor by which the differential shadow darkens the video at the
// pixel whose centre is pos: the ratio of shadowed to unshadowed
// irradiance where the catcher disc is seen (Debevec 1998's differential
// rendering, with the lights' share of the catcher's irradiance), 1
// elsewhere.
fn shadow_ratio(pos: vec2<f32>) -> vec3<f32> {
    let one = vec3<f32>(1.0);
    let m = sh.info.yzw;
    if m.z > 0.0 && distance(pos - vec2<f32>(0.5), m.xy) <= m.z {
        return one;
    }
    let ray = vec3<f32>((pos.x - 0.5 - u.intr.z) / u.intr.x, (pos.y - 0.5 - u.intr.w) / u.intr.y, 1.0);
    let nd = dot(sh.plane.xyz, ray);
    if abs(nd) < 1e-9 {
        return one;
    }
    let t = sh.plane.w / nd;
    let x = ray * t;
    if t <= 0.0 || distance(x, sh.disc.xyz) > sh.disc.w {
        return one;
    }
    let total = 3.1415927 * latlong(diffuse, (sh.world_from_cam * vec4<f32>(sh.plane.xyz, 0.0)).xyz);
    var lost = vec3<f32>(0.0);
    for (var k = 0; k < i32(sh.info.x); k++) {
        let c = dot(sh.plane.xyz, sh.lights[k].dir.xyz);
        if c > 0.0 {
            lost += sh.lights[k].e.rgb * c * (1.0 - visibility(k, x));
        }
    }
    let r = clamp(one - lost / max(total, vec3<f32>(1e-30)), vec3<f32>(0.0), one);
    // Faded out over the disc's outer fifth: no hard edge where it ends.
    let fade = smoothstep(0.8 * sh.disc.w, sh.disc.w, distance(x, sh.disc.xyz));
    return mix(r, one, fade);
}

// The video (the background texture) darkened by the differential shadow;
// once per frame, then copied under every accumulation sample. The live
// loop's video takes `fs_video_shadowed` instead (video_shadowed.wgsl):
// the same product with the video made in the same pass.
@fragment
fn fs_shadowed(@builtin(position) p: vec4<f32>) -> @location(0) vec4<f32> {
    let video = textureLoad(background, vec2<i32>(p.xy), 0).rgb;
    return vec4<f32>(video * shadow_ratio(p.xy), 0.0);
}
