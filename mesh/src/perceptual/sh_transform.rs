//! Spherical-harmonics transform of a signal sampled only on the upper
//! hemisphere (thesis ch. 10 §3): real SH up to degree `L`, fitted by the
//! regularized pseudo-inverse `P = (YᵀWY + λ·R)⁻¹·YᵀW`, computed once per
//! sampling grid. The hemisphere alone leaves the fit underdetermined; the
//! thesis asks for the solution with the least `Σ|c_i|²/f_i²` — read here
//! as the least high-frequency energy `Σ l(l+1)·|c_i|²` (a smoothness norm;
//! `/f²` as printed would favour high frequencies and is undefined at
//! `l = 0`), which stops the ringing that zero-filling the lower half
//! causes.
//!
//! Sampling: the surface normal in the view frame (z towards the viewer)
//! tilted by `α_t` about the tangent and `α_b` about the bitangent,
//! `n = (sin α_b, −sin α_t·cos α_b, cos α_t·cos α_b)`, both angles on a
//! regular grid of `res` cells over (−90°, 90°); `W` holds each sample's
//! solid angle `cos α_b·Δα²`. Coefficient `i = l(l+1) + m`.
//!
//! Angular frequencies (interpretation): coefficient (l, m) varies with
//! `ω_t = |m|` and `ω_b = √(l(l+1) − m²)` radians per radian of rotation,
//! so that `ω_t² + ω_b² = l(l+1)`, the SH's Laplacian eigenvalue.

use std::f64::consts::PI;

/// Weight of the smoothness norm against the fit (the fit's Gram matrix
/// has diagonal ≈ 0.5, the hemisphere's share of ∫Y²).
pub const LAMBDA: f64 = 1e-3;

pub fn coefficient_count(degree: usize) -> usize {
    (degree + 1) * (degree + 1)
}

/// `(l, m)` of coefficient `i`.
pub fn degree_order(i: usize) -> (usize, i64) {
    let l = (i as f64).sqrt().floor() as usize;
    (l, i as i64 - (l * (l + 1)) as i64)
}

/// The sample directions of a `res × res` grid (row-major over α_t, then
/// α_b) and their solid angles.
pub fn hemisphere_samples(res: usize) -> Vec<([f64; 3], f64)> {
    let step = PI / res as f64;
    let mut out = Vec::with_capacity(res * res);
    for i in 0..res {
        let at = -PI / 2.0 + (i as f64 + 0.5) * step;
        for j in 0..res {
            let ab = -PI / 2.0 + (j as f64 + 0.5) * step;
            out.push(([ab.sin(), -at.sin() * ab.cos(), at.cos() * ab.cos()], ab.cos() * step * step));
        }
    }
    out
}

/// Every real SH up to `degree` at unit direction `d` (orthonormal over the sphere).
pub fn real_sh(degree: usize, d: [f64; 3]) -> Vec<f64> {
    let z = d[2].clamp(-1.0, 1.0);
    let phi = d[1].atan2(d[0]);
    let s = (1.0 - z * z).max(0.0).sqrt();
    // Associated Legendre P_l^m(z) without the Condon–Shortley phase.
    let n = degree + 1;
    let mut p = vec![0.0f64; n * n];
    let at = |l: usize, m: usize| l * n + m;
    p[at(0, 0)] = 1.0;
    for m in 0..n {
        if m > 0 {
            p[at(m, m)] = p[at(m - 1, m - 1)] * (2 * m - 1) as f64 * s;
        }
        if m + 1 < n {
            p[at(m + 1, m)] = z * (2 * m + 1) as f64 * p[at(m, m)];
        }
        for l in m + 2..n {
            p[at(l, m)] = ((2 * l - 1) as f64 * z * p[at(l - 1, m)] - (l + m - 1) as f64 * p[at(l - 2, m)]) / (l - m) as f64;
        }
    }
    let mut out = vec![0.0; coefficient_count(degree)];
    for l in 0..n {
        for m in 0..=l {
            let ratio: f64 = ((l - m + 1)..=(l + m)).map(|k| k as f64).product::<f64>();
            let k = ((2 * l + 1) as f64 / (4.0 * PI) / ratio).sqrt();
            let base = l * (l + 1);
            if m == 0 {
                out[base] = k * p[at(l, 0)];
            } else {
                let v = 2f64.sqrt() * k * p[at(l, m)];
                out[base + m] = v * (m as f64 * phi).cos();
                out[base - m] = v * (m as f64 * phi).sin();
            }
        }
    }
    out
}

/// The pseudo-inverse: `coefficients = P · samples`, `P` row-major
/// `coefficient_count × res²`, f32.
#[derive(Debug, Clone)]
pub struct HemisphereTransform {
    pub degree: usize,
    pub res: usize,
    pub matrix: Vec<f32>,
}

impl HemisphereTransform {
    pub fn new(degree: usize, res: usize) -> HemisphereTransform {
        let samples = hemisphere_samples(res);
        let nc = coefficient_count(degree);
        let ns = samples.len();
        let y: Vec<Vec<f64>> = samples.iter().map(|(d, _)| real_sh(degree, *d)).collect();
        // A = YᵀWY + λR, B = YᵀW.
        let mut a = vec![0.0f64; nc * nc];
        for (s, (_, w)) in samples.iter().enumerate() {
            for i in 0..nc {
                let yi = y[s][i] * w;
                for j in 0..=i {
                    a[i * nc + j] += yi * y[s][j];
                }
            }
        }
        for i in 0..nc {
            for j in 0..i {
                a[j * nc + i] = a[i * nc + j];
            }
            let (l, _) = degree_order(i);
            a[i * nc + i] += LAMBDA * (l * (l + 1)) as f64 + 1e-12;
        }
        let chol = cholesky(&a, nc);
        let mut matrix = vec![0f32; nc * ns];
        let mut rhs = vec![0.0f64; nc];
        for (s, (_, w)) in samples.iter().enumerate() {
            for i in 0..nc {
                rhs[i] = y[s][i] * w;
            }
            let x = cholesky_solve(&chol, nc, &rhs);
            for i in 0..nc {
                matrix[i * ns + s] = x[i] as f32;
            }
        }
        HemisphereTransform { degree, res, matrix }
    }

    pub fn coefficients(&self) -> usize {
        coefficient_count(self.degree)
    }

    /// Coefficients of one signal (`res²` samples).
    pub fn apply(&self, samples: &[f32], out: &mut [f32]) {
        let ns = samples.len();
        for (i, o) in out.iter_mut().enumerate() {
            *o = self.matrix[i * ns..(i + 1) * ns].iter().zip(samples).map(|(p, s)| p * s).sum();
        }
    }
}

/// Lower-triangular `L` with `A = L·Lᵀ` (A symmetric positive definite).
fn cholesky(a: &[f64], n: usize) -> Vec<f64> {
    let mut l = vec![0.0f64; n * n];
    for i in 0..n {
        for j in 0..=i {
            let mut sum = a[i * n + j];
            for k in 0..j {
                sum -= l[i * n + k] * l[j * n + k];
            }
            l[i * n + j] = if i == j { sum.max(1e-300).sqrt() } else { sum / l[j * n + j] };
        }
    }
    l
}

fn cholesky_solve(l: &[f64], n: usize, b: &[f64]) -> Vec<f64> {
    let mut y = b.to_vec();
    for i in 0..n {
        for k in 0..i {
            y[i] -= l[i * n + k] * y[k];
        }
        y[i] /= l[i * n + i];
    }
    for i in (0..n).rev() {
        for k in i + 1..n {
            y[i] -= l[k * n + i] * y[k];
        }
        y[i] /= l[i * n + i];
    }
    y
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn real_sh_is_orthonormal_over_the_sphere() {
        // Midpoint quadrature over θ, φ.
        let (nt, np, degree) = (120, 240, 4);
        let nc = coefficient_count(degree);
        let mut gram = vec![0.0f64; nc * nc];
        for i in 0..nt {
            let th = (i as f64 + 0.5) * PI / nt as f64;
            for j in 0..np {
                let ph = (j as f64 + 0.5) * 2.0 * PI / np as f64;
                let y = real_sh(degree, [th.sin() * ph.cos(), th.sin() * ph.sin(), th.cos()]);
                let w = th.sin() * (PI / nt as f64) * (2.0 * PI / np as f64);
                for a in 0..nc {
                    for b in 0..nc {
                        gram[a * nc + b] += y[a] * y[b] * w;
                    }
                }
            }
        }
        for a in 0..nc {
            for b in 0..nc {
                let want = if a == b { 1.0 } else { 0.0 };
                assert!((gram[a * nc + b] - want).abs() < 2e-3, "{a} {b} {}", gram[a * nc + b]);
            }
        }
        // Y_0^0 = 1/√(4π); Y_1^0 = √(3/4π)·z.
        let y = real_sh(1, [0.0, 0.0, 1.0]);
        assert!((y[0] - 0.5 / PI.sqrt()).abs() < 1e-12 && (y[2] - (3.0 / (4.0 * PI)).sqrt()).abs() < 1e-12);
        assert_eq!(degree_order(7), (2, 1));
    }

    #[test]
    fn hemisphere_fit_recovers_smooth_signals_without_ringing() {
        let t = HemisphereTransform::new(7, 16);
        let samples = hemisphere_samples(16);
        // A constant: only c_00 (= √(4π)).
        let ones = vec![1f32; samples.len()];
        let mut c = vec![0f32; t.coefficients()];
        t.apply(&ones, &mut c);
        assert!((c[0] - (4.0 * PI).sqrt() as f32).abs() < 1e-2, "{}", c[0]);
        assert!(c[1..].iter().all(|v| v.abs() < 2e-2), "{c:?}");
        // A smooth signal on the hemisphere comes back at the samples, and
        // the fit does not overshoot its range (no ringing at the rim).
        let f: Vec<f32> = samples.iter().map(|(d, _)| (d[2] + 0.5 * d[0] * d[1]) as f32).collect();
        t.apply(&f, &mut c);
        let (lo, hi) = f.iter().fold((f32::MAX, f32::MIN), |(a, b), &v| (a.min(v), b.max(v)));
        let mut worst = 0f32;
        for ((d, _), &want) in samples.iter().zip(&f) {
            let y = real_sh(t.degree, *d);
            let got: f32 = y.iter().zip(&c).map(|(y, c)| *y as f32 * c).sum();
            worst = worst.max((got - want).abs());
            assert!(got > lo - 0.03 && got < hi + 0.03, "{got} outside {lo}..{hi}");
        }
        assert!(worst < 0.03, "{worst}");
    }
}
