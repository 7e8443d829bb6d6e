// Flat-shaded triangles under a headlight (gpu/src/render.rs; its CPU twin
// is `render_cpu` there). Each vertex carries its position and its face's
// normal; the colour is base × (0.2 + 0.8 |n · forward|), two-sided.

struct Frame {
    view_proj: mat4x4<f32>,
    forward: vec4<f32>,
};

@group(0) @binding(0) var<uniform> frame: Frame;

struct Out {
    @builtin(position) clip: vec4<f32>,
    @location(0) shade: f32,
};

@vertex
fn vs(@location(0) position: vec3<f32>, @location(1) normal: vec3<f32>) -> Out {
    var o: Out;
    o.clip = frame.view_proj * vec4<f32>(position, 1.0);
    o.shade = 0.2 + 0.8 * abs(dot(normal, frame.forward.xyz));
    return o;
}

@fragment
fn fs(@location(0) shade: f32) -> @location(0) vec4<f32> {
    return vec4<f32>(vec3<f32>(0.85, 0.80, 0.72) * shade, 1.0);
}
