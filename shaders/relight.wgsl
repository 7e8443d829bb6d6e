// Light-field reconstruction: one output pixel per invocation,
// `m = T⁻¹(Σ_i w_i · (min_i + q_i · step_i))` with `q_i` the pixel's texel of
// term i's BC1 image, decoded here (565 → 888 by bit replication; palette
// c0, c1, (2c0 + c1)/3, (c0 + 2c1)/3 when c0 > c1, else c0, c1, (c0 + c1)/2,
// black; integer arithmetic). `T⁻¹` is `max(e^v − δ, 0)` for the log
// transform, `max(v, 0)` for the linear one. Same operations and order as
// the CPU twin `jnd_texture::relight::reconstruct`.
//
// Dispatch: ceil(pixels / 64) workgroups, split over x and y when more than
// 65 535 are needed; `row_pitch` is the number of pixels one y step covers.

struct Params {
    width: u32,
    height: u32,
    terms: u32,
    // 8-byte blocks per term (ceil(width / 4) · ceil(height / 4)).
    blocks_per_term: u32,
    // 1: log transform, 0: linear.
    log_transform: u32,
    delta: f32,
    row_pitch: u32,
    _pad: u32,
};

// Per term: min.rgb and the weight, then step.rgb and padding.
struct Term {
    min_weight: vec4<f32>,
    step: vec4<f32>,
};

@group(0) @binding(0) var<uniform> params: Params;
// All terms' BC1 blocks, term after term, two words per block.
@group(0) @binding(1) var<storage, read> blocks: array<u32>;
@group(0) @binding(2) var<storage, read> terms: array<Term>;
// Linear RGB, three floats per pixel, row-major.
@group(0) @binding(3) var<storage, read_write> out: array<f32>;

fn expand565(c: u32) -> vec3<i32> {
    let r = i32((c >> 11u) & 31u);
    let g = i32((c >> 5u) & 63u);
    let b = i32(c & 31u);
    return vec3<i32>((r << 3u) | (r >> 2u), (g << 2u) | (g >> 4u), (b << 3u) | (b >> 2u));
}

@compute @workgroup_size(64)
fn relight(@builtin(global_invocation_id) id: vec3<u32>) {
    let p = id.y * params.row_pitch + id.x;
    if (p >= params.width * params.height) {
        return;
    }
    let x = p % params.width;
    let y = p / params.width;
    let bw = (params.width + 3u) / 4u;
    let block = (y / 4u) * bw + x / 4u;
    let texel = (y % 4u) * 4u + x % 4u;
    var acc = vec3<f32>(0.0, 0.0, 0.0);
    for (var i = 0u; i < params.terms; i = i + 1u) {
        let at = (i * params.blocks_per_term + block) * 2u;
        let w0 = blocks[at];
        let bits = blocks[at + 1u];
        let c0 = w0 & 0xffffu;
        let c1 = w0 >> 16u;
        let a = expand565(c0);
        let b = expand565(c1);
        let idx = (bits >> (2u * texel)) & 3u;
        var q: vec3<i32>;
        if (idx == 0u) {
            q = a;
        } else if (idx == 1u) {
            q = b;
        } else if (c0 > c1) {
            if (idx == 2u) { q = (2 * a + b) / 3; } else { q = (a + 2 * b) / 3; }
        } else {
            if (idx == 2u) { q = (a + b) / 2; } else { q = vec3<i32>(0, 0, 0); }
        }
        let t = terms[i];
        let w = t.min_weight.w;
        acc = acc + w * (t.min_weight.xyz + vec3<f32>(q) * t.step.xyz);
    }
    var m: vec3<f32>;
    if (params.log_transform == 1u) {
        m = max(exp(acc) - vec3<f32>(params.delta), vec3<f32>(0.0));
    } else {
        m = max(acc, vec3<f32>(0.0));
    }
    out[p * 3u] = m.x;
    out[p * 3u + 1u] = m.y;
    out[p * 3u + 2u] = m.z;
}
