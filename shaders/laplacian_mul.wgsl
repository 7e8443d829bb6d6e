// Laplacian matrix-vector product `y = (D - W) x` over a graph in CSR form.
//
// One invocation per row (vertex). Row `v`'s neighbours are
// `adj[offsets[v] .. offsets[v + 1]]` with edge weights `weight[..]`; the
// diagonal `D[v]` is the sum of the row's weights, so the constant vector maps
// to zero. Accumulation runs in CSR order in f32, exactly as the CPU twin
// `jnd_gpu::laplacian::laplacian_mul_cpu`, so the two agree to rounding of
// fused multiply-adds.
//
// Dispatch: ceil(rows / 64) workgroups, split over x and y when more than
// 65 535 are needed; `row_pitch` is the number of rows one y step covers.

struct Params {
    // Number of rows (vertices).
    rows: u32,
    // Rows per workgroup row in the y dimension: workgroups_x * 64.
    row_pitch: u32,
};

// Dispatch parameters.
@group(0) @binding(0) var<uniform> params: Params;
// rows + 1 offsets into `adj` / `weight`.
@group(0) @binding(1) var<storage, read> offsets: array<u32>;
// Neighbour vertex of each directed edge.
@group(0) @binding(2) var<storage, read> adj: array<u32>;
// Weight of each directed edge.
@group(0) @binding(3) var<storage, read> weight: array<f32>;
// Input vector, one value per row.
@group(0) @binding(4) var<storage, read> x: array<f32>;
// Output vector, one value per row.
@group(0) @binding(5) var<storage, read_write> y: array<f32>;

@compute @workgroup_size(64)
fn laplacian_mul(@builtin(global_invocation_id) gid: vec3<u32>) {
    let row = gid.x + gid.y * params.row_pitch;
    if (row >= params.rows || row + 1u >= arrayLength(&offsets)) {
        return;
    }
    let first = offsets[row];
    let last = min(offsets[row + 1u], arrayLength(&adj));
    var sum = 0.0;
    var degree = 0.0;
    for (var k = first; k < last; k = k + 1u) {
        let w = weight[k];
        degree = degree + w;
        sum = sum + w * x[adj[k]];
    }
    y[row] = degree * x[row] - sum;
}
