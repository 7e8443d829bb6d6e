//! Bilinear sampling of a tiling texel grid: the four texels around a
//! point (x, y) in texel units (texel centres at +½), wrapping at the
//! edges, and the point's fractions between them. Callers blend their own
//! values as (1 − a_y)·((1 − a_x)·p + a_x·q) + a_y·((1 − a_x)·s + a_x·t).

/// Row-major indices of (p, q, s, t) = the texels at (c, r), (c + 1, r),
/// (c, r + 1), (c + 1, r + 1), and (a_x, a_y).
pub fn corners(width: usize, height: usize, x: f64, y: f64) -> ([usize; 4], f64, f64) {
    let (w, h) = (width as i64, height as i64);
    let (fx, fy) = (x - 0.5, y - 0.5);
    // The floor by truncation, one less below zero (no libm call).
    let floor = |v: f64| {
        let t = v as i64;
        if (t as f64) > v { t - 1 } else { t }
    };
    let (c, r) = (floor(fx), floor(fy));
    let (x0, y0) = (c as f64, r as f64);
    if c >= 0 && r >= 0 && c + 1 < w && r + 1 < h {
        // Inside: no wrapping (and no integer divisions).
        let i = (r * w + c) as usize;
        return ([i, i + 1, i + width, i + width + 1], fx - x0, fy - y0);
    }
    let at = |c: i64, r: i64| (r.rem_euclid(h) * w + c.rem_euclid(w)) as usize;
    ([at(c, r), at(c + 1, r), at(c, r + 1), at(c + 1, r + 1)], fx - x0, fy - y0)
}
