// The perceptual collapse test: one workgroup per comparison of two vertex
// looks, its 64 threads over the spectrum's terms, the largest distance at
// which any term and channel shows a visible difference (object units).
// Same f32 operations and order as the CPU twin
// `jnd_mesh::perceptual::visual_distance`, whose header gives every formula;
// the kernel evaluates every term (the twin skips those that cannot win).
//
// Dispatch: one workgroup per comparison, split over x and y past 65 535.

struct Csf {
    weights: vec4<f32>,
    sigmas: vec4<f32>,
    // peak frequency, peak value, bound weight, bound sigma
    peak: vec4<f32>,
};

struct Params {
    achromatic: Csf,
    chromatic: Csf,
    band_edges: vec4<f32>,
    terms: u32,
    lights: u32,
    class_stride: u32,
    comparisons: u32,
    k1: f32,
    newton_steps: u32,
    _pad0: u32,
    _pad1: u32,
};

struct Comparison {
    alpha: vec3<f32>,
    f_pos: f32,
    kappa: vec3<f32>,
    class_a: u32,
    dc_diff: vec3<f32>,
    class_b: u32,
    global_mask: vec4<f32>,
};

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> spectra: array<f32>;
@group(0) @binding(2) var<storage, read> omegas: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> comparisons: array<Comparison>;
@group(0) @binding(4) var<storage, read_write> out: array<f32>;

const PI: f32 = 3.14159265358979;
const TAU: f32 = 6.28318530717959;

var<workgroup> partial: array<f32, 64>;

// C(f) and dC/df sharing their exponentials.
fn csf_value_and_derivative(c: Csf, f: f32) -> vec2<f32> {
    var v = 0.0;
    var d = 0.0;
    for (var i = 0u; i < 3u; i++) {
        let s2 = c.sigmas[i] * c.sigmas[i];
        let e = c.weights[i] * exp(-(f * f) / s2);
        v += e;
        d += e * (-2.0 * f / s2);
    }
    return vec2<f32>(v, d);
}

fn frequency_bound(c: Csf, s: f32) -> f32 {
    return c.peak.w * sqrt(max(log(c.peak.z / s), 0.0));
}

// Largest frequency with C(f) = s on the falling side (s < peak): safeguarded Newton.
fn largest_frequency_at(c: Csf, s: f32) -> f32 {
    var lo = c.peak.x;
    var hi = max(frequency_bound(c, s), c.peak.x);
    let goal = log(s);
    var f = hi;
    for (var i = 0u; i < p.newton_steps; i++) {
        let vd = csf_value_and_derivative(c, f);
        let v = vd.x;
        let g = log(max(v, 1e-30)) - goal;
        if (g > 0.0) {
            lo = f;
        } else {
            hi = f;
        }
        var next = f - g * v / vd.y;
        if (!(next > lo && next < hi)) {
            next = 0.5 * (lo + hi);
        }
        let done = abs(next - f) <= 1e-6 * f;
        f = next;
        if (done) {
            break;
        }
    }
    return f;
}

@compute @workgroup_size(64)
fn visual_distance(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let idx = wid.y * nwg.x + wid.x;
    var best = 0.0;
    if (idx < p.comparisons) {
        let c = comparisons[idx];
        let base_a = c.class_a * p.class_stride;
        let base_b = c.class_b * p.class_stride;
        let max_at = p.lights * p.terms * 3u;
        let same = c.class_a == c.class_b;
        for (var k = lid; k < p.terms; k += 64u) {
            let om = omegas[k];
            let p0 = c.alpha.x * om.x;
            let p1 = c.alpha.y * om.y;
            let p2 = c.alpha.z * om.z;
            let phi = sqrt(p0 * p0 + p1 * p1 + p2 * p2);
            let phi_max = min(phi, PI);
            let shift = sqrt(max(2.0 - 2.0 * cos(phi_max), 0.0));
            let w_lo = min(om.x, om.y);
            let w_hi = max(om.x, om.y);
            let f_min = c.kappa.x * w_lo / TAU;
            let f_max = c.kappa.y * w_hi / TAU;
            let f_n = c.kappa.z * om.z / TAU;
            let f = max(sqrt(f_min * f_min + f_max * f_max + f_n * f_n), c.f_pos);
            if (!(f > 0.0)) {
                continue;
            }
            // The first band whose upper edge is at or above f; beyond the last, no global masking.
            var global = 0.0;
            for (var b = 0u; b < 4u; b++) {
                if (f <= p.band_edges[b]) {
                    global = c.global_mask[b];
                    break;
                }
            }
            for (var ch = 0u; ch < 3u; ch++) {
                let a1 = spectra[base_a + max_at + k * 3u + ch];
                let a2 = spectra[base_b + max_at + k * 3u + ch];
                var delta = a1 * shift;
                if (!same) {
                    var diff = 0.0;
                    for (var t = 0u; t < p.lights; t++) {
                        diff = max(diff, abs(spectra[base_a + (t * p.terms + k) * 3u + ch] - spectra[base_b + (t * p.terms + k) * 3u + ch]));
                    }
                    delta = diff + min(a1, a2) * shift;
                }
                var local = min(a1, a2);
                if (k == 0u) {
                    delta = max(delta, c.dc_diff[ch]);
                    local = 0.0;
                }
                var csf = p.chromatic;
                if (ch == 0u) {
                    csf = p.achromatic;
                }
                if (delta * csf.peak.y <= 1.0) {
                    continue;
                }
                let masker = max(global, local);
                let d4 = delta * delta * delta * delta;
                let m = p.k1 * masker;
                let rest = d4 - m * m * m * m;
                if (!(delta > 0.0 && rest > 0.0)) {
                    continue;
                }
                let needed = pow(rest, -0.25);
                if (!(needed < csf.peak.y) || needed <= 0.0) {
                    continue;
                }
                let u = largest_frequency_at(csf, needed);
                best = max(best, u * (180.0 / (PI * f)));
            }
        }
    }
    partial[lid] = best;
    workgroupBarrier();
    for (var s = 32u; s > 0u; s >>= 1u) {
        if (lid < s) {
            partial[lid] = max(partial[lid], partial[lid + s]);
        }
        workgroupBarrier();
    }
    if (lid == 0u && idx < p.comparisons) {
        out[idx] = partial[0];
    }
}
