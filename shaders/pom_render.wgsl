// g-BRDF rendering by parallax occlusion mapping with a shadow ray and the
// d-BRDF (thesis ch. 6 §3, figure 6.5): one output pixel per invocation.
// The same steps, in the same order, as the CPU twin
// `jnd_material::render::Scene::pixel` (f64 there, f32 here):
//
// 1. trace: from (c + ½, r + ½, top) along −k2 in steps of ¼ texel across
//    (straight down: one step to the bottom), until the ray is at or below
//    the bilinear, wrapping height field or the bottom; then 12 bisections
//    between the last point above and the first below;
// 2. shadow: from the hit 1e-3 above the surface toward k1 in ¼-texel steps
//    across; under the height field before the top plane → unlit (0);
// 3. shade: the texel under the hit; its frame (Sobel normal, tangent the
//    x axis projected and turned by ψ); ρ·(n·k1)·L_i with
//    ρ = c_d/π + Σ_j w_j·c_s,j·p_j(h)·F(k1·h)/(k1·n + k2·n − (k1·n)(k2·n)),
//    p_j bilinear on the parabolic map, texels outside the disk left out.
//
// Units: heights and positions in texels; radiance in the bundle's units.
// Dispatch: ceil(pixels / 64) workgroups, split over x and y when more than
// 65 535 are needed; `row_pitch` is the number of pixels one y step covers.

struct Params {
    width: u32,
    height: u32,
    ndf_size: u32,
    materials: u32,
    // Highest and lowest height of the field, texels.
    top: f32,
    bottom: f32,
    irradiance: f32,
    row_pitch: u32,
    // Unit light and view directions (w unused).
    k1: vec4<f32>,
    k2: vec4<f32>,
};

@group(0) @binding(0) var<uniform> params: Params;
// Height of each texel, texels, row-major from the top row.
@group(0) @binding(1) var<storage, read> heights: array<f32>;
// Two per texel: (normal.xyz, ψ) and (c_d.rgb, r0).
@group(0) @binding(2) var<storage, read> texels: array<vec4<f32>>;
// texels × materials weights, each texel's summing to 1.
@group(0) @binding(3) var<storage, read> weights: array<f32>;
// c_s per material.
@group(0) @binding(4) var<storage, read> specular: array<f32>;
// Per material, ndf_size² RGB values (row-major, t then s; w unused).
@group(0) @binding(5) var<storage, read> ndfs: array<vec4<f32>>;
// RGB, three floats per pixel, row-major from the top row.
@group(0) @binding(6) var<storage, read_write> out: array<f32>;

fn wrap(i: i32, n: i32) -> i32 {
    return ((i % n) + n) % n;
}

fn texel_at(c: i32, r: i32) -> u32 {
    let w = i32(params.width);
    let h = i32(params.height);
    return u32(wrap(r, h) * w + wrap(c, w));
}

// Bilinear, wrapping height at the surface point (x, y); texel centres at +½.
fn height_at(x: f32, y: f32) -> f32 {
    let fx = x - 0.5;
    let fy = y - 0.5;
    let x0 = floor(fx);
    let y0 = floor(fy);
    let c = i32(x0);
    let r = i32(y0);
    let ax = fx - x0;
    let ay = fy - y0;
    let p = heights[texel_at(c, r)];
    let q = heights[texel_at(c + 1, r)];
    let s = heights[texel_at(c, r + 1)];
    let t = heights[texel_at(c + 1, r + 1)];
    return (1.0 - ay) * ((1.0 - ax) * p + ax * q) + ay * ((1.0 - ax) * s + ax * t);
}

// The surface point seen from the top plane at (x0, y0) along −k2.
fn trace(x0: f32, y0: f32, k2: vec3<f32>) -> vec2<f32> {
    let top = params.top;
    let bottom = params.bottom;
    let sx = -k2.x / k2.z;
    let sy = -k2.y / k2.z;
    let across = sqrt(sx * sx + sy * sy);
    var step = top - bottom + 1e-6;
    if (across > 1e-6) {
        step = min(0.25 / across, step);
    }
    var z_prev = top;
    var z = top;
    loop {
        let x = x0 + sx * (top - z);
        let y = y0 + sy * (top - z);
        if (z <= height_at(x, y) || z <= bottom) {
            break;
        }
        z_prev = z;
        z = max(z - step, bottom);
    }
    var hi = z_prev;
    var lo = z;
    for (var i = 0; i < 12; i = i + 1) {
        let mid = 0.5 * (hi + lo);
        if (mid <= height_at(x0 + sx * (top - mid), y0 + sy * (top - mid))) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let zh = 0.5 * (hi + lo);
    return vec2<f32>(x0 + sx * (top - zh), y0 + sy * (top - zh));
}

// Whether the surface point (x, y) sees the direction k1.
fn lit(x: f32, y: f32, k1: vec3<f32>) -> bool {
    if (k1.z <= 0.0) {
        return false;
    }
    let z0 = height_at(x, y) + 1e-3;
    let sx = k1.x / k1.z;
    let sy = k1.y / k1.z;
    let across = sqrt(sx * sx + sy * sy);
    if (across < 1e-6) {
        return true;
    }
    let step = 0.25 / across;
    var z = z0 + step;
    loop {
        if (z >= params.top) {
            break;
        }
        if (z < height_at(x + sx * (z - z0), y + sy * (z - z0))) {
            return false;
        }
        z = z + step;
    }
    return true;
}

fn schlick(r0: f32, c: f32) -> f32 {
    let m = 1.0 - clamp(c, 0.0, 1.0);
    let m2 = m * m;
    return r0 + (1.0 - r0) * (m2 * m2 * m);
}

// Whether NDF texel (i, j)'s centre lies in the unit disk.
fn in_disk(i: u32, j: u32) -> bool {
    let step = 2.0 / f32(params.ndf_size);
    let s = (f32(i) + 0.5) * step - 1.0;
    let t = (f32(j) + 0.5) * step - 1.0;
    return s * s + t * t <= 1.0;
}

// p_j(h) of material j: bilinear between texel centres of the parabolic
// map, leaving out texels outside the disk; the nearest texel when all four
// lie outside.
fn ndf_lookup(j: u32, h: vec3<f32>) -> vec3<f32> {
    let size = params.ndf_size;
    let n = f32(size);
    let d = 1.0 + max(h.z, 0.0);
    let s = h.x / d;
    let t = h.y / d;
    let x = clamp((s + 1.0) / 2.0 * n - 0.5, 0.0, n - 1.0);
    let y = clamp((t + 1.0) / 2.0 * n - 0.5, 0.0, n - 1.0);
    let i0 = u32(floor(x));
    let j0 = u32(floor(y));
    let i1 = min(i0 + 1u, size - 1u);
    let j1 = min(j0 + 1u, size - 1u);
    let fx = x - f32(i0);
    let fy = y - f32(j0);
    let base = j * size * size;
    var sum = 0.0;
    var acc = vec3<f32>(0.0);
    let ii = array<u32, 4>(i0, i1, i0, i1);
    let jj = array<u32, 4>(j0, j0, j1, j1);
    let ww = array<f32, 4>((1.0 - fx) * (1.0 - fy), fx * (1.0 - fy), (1.0 - fx) * fy, fx * fy);
    for (var m = 0; m < 4; m = m + 1) {
        if (in_disk(ii[m], jj[m])) {
            acc = acc + ww[m] * ndfs[base + jj[m] * size + ii[m]].xyz;
            sum = sum + ww[m];
        }
    }
    if (sum > 0.0) {
        return acc / sum;
    }
    let ni = min(u32(max(floor((s + 1.0) / 2.0 * n), 0.0)), size - 1u);
    let nj = min(u32(max(floor((t + 1.0) / 2.0 * n), 0.0)), size - 1u);
    return ndfs[base + nj * size + ni].xyz;
}

// ρ(k1, k2)·(n·k1) at texel k, in its local frame.
fn reflectance(k: u32, k1: vec3<f32>, k2: vec3<f32>) -> vec3<f32> {
    let a = texels[2u * k];
    let b = texels[2u * k + 1u];
    let n = a.xyz;
    let x = vec3<f32>(1.0, 0.0, 0.0);
    let t0 = normalize(x - n * n.x);
    let b0 = cross(n, t0);
    let cs = cos(a.w);
    let sn = sin(a.w);
    let t = cs * t0 + sn * b0;
    let bt = cross(n, t);
    let l1 = vec3<f32>(dot(k1, t), dot(k1, bt), dot(k1, n));
    let l2 = vec3<f32>(dot(k2, t), dot(k2, bt), dot(k2, n));
    if (l1.z <= 0.0 || l2.z <= 0.0) {
        return vec3<f32>(0.0);
    }
    var spec = vec3<f32>(0.0);
    let hv = l1 + l2;
    let hl = length(hv);
    if (hl > 1e-6) {
        let h = hv / hl;
        let fr = schlick(b.w, dot(l1, h)) / (l1.z + l2.z - l1.z * l2.z);
        let m = params.materials;
        for (var j = 0u; j < m; j = j + 1u) {
            let w = weights[k * m + j];
            if (w > 0.0) {
                spec = spec + (w * specular[j] * fr) * ndf_lookup(j, h);
            }
        }
    }
    return (b.xyz / 3.14159265358979 + spec) * l1.z;
}

@compute @workgroup_size(64)
fn pom_render(@builtin(global_invocation_id) id: vec3<u32>) {
    let p = id.y * params.row_pitch + id.x;
    let w = params.width;
    if (p >= w * params.height) {
        return;
    }
    let c = p % w;
    let r = p / w;
    let k1 = params.k1.xyz;
    let k2 = params.k2.xyz;
    let hit = trace(f32(c) + 0.5, f32(r) + 0.5, k2);
    var v = vec3<f32>(0.0);
    if (lit(hit.x, hit.y, k1)) {
        let k = texel_at(i32(floor(hit.x)), i32(floor(hit.y)));
        v = reflectance(k, k1, k2) * params.irradiance;
    }
    out[3u * p] = v.x;
    out[3u * p + 1u] = v.y;
    out[3u * p + 2u] = v.z;
}
