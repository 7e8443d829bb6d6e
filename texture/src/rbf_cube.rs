//! Resampling per-direction weights onto a cube map with radial basis
//! functions (thesis ch. 4 §5), so a term's weight can be looked up for any
//! light direction, not only the captured ones.
//!
//! For one term with weights `u_j` at unit directions `p_j`:
//! `f(x) = ū + Σ_j a_j φ(‖p_j − x‖)`, `φ(d) = exp(−(d/σ)²)`, with the
//! coefficients solving `f(p_j) = u_j` (Cholesky of the Gaussian kernel
//! matrix plus `1e−9·I`; it is positive definite for distinct directions).
//! `ū` is the mean weight, so far from every sample `f` falls back to the
//! mean direction's look instead of to 0. σ is [`SIGMA_PER_SPACING`] times
//! the mean distance from a direction to its nearest neighbour (chord
//! length on the unit sphere).
//!
//! Cube faces are in the KTX2/Vulkan order +X, −X, +Y, −Y, +Z, −Z with the
//! usual major-axis mapping; texel (s, t) of a face is sampled at its centre.

use faer::linalg::solvers::Solve;
use faer::{Mat, Side};

pub const SIGMA_PER_SPACING: f64 = 1.25;

fn dist2(a: [f64; 3], b: [f64; 3]) -> f64 {
    (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)
}

pub fn normalize(d: [f32; 3]) -> [f64; 3] {
    let n = ((d[0] as f64).powi(2) + (d[1] as f64).powi(2) + (d[2] as f64).powi(2)).sqrt();
    [d[0] as f64 / n, d[1] as f64 / n, d[2] as f64 / n]
}

/// Interpolants of several terms over the same directions.
#[derive(Debug, Clone)]
pub struct Rbf {
    pub centers: Vec<[f64; 3]>,
    pub sigma: f64,
    /// Per term: mean and coefficients.
    pub means: Vec<f64>,
    pub coeffs: Vec<Vec<f64>>,
}

impl Rbf {
    /// Fit `values[term][j]` at `directions[j]` (unit or not; normalized here).
    pub fn fit(directions: &[[f32; 3]], values: &[Vec<f32>]) -> Rbf {
        let centers: Vec<[f64; 3]> = directions.iter().map(|&d| normalize(d)).collect();
        let n = centers.len();
        let spacing = if n < 2 {
            1.0
        } else {
            centers
                .iter()
                .enumerate()
                .map(|(i, &c)| (0..n).filter(|&j| j != i).map(|j| dist2(c, centers[j])).fold(f64::INFINITY, f64::min).sqrt())
                .sum::<f64>()
                / n as f64
        };
        let sigma = SIGMA_PER_SPACING * spacing.max(1e-6);
        let phi = Mat::<f64>::from_fn(n, n, |i, j| (-dist2(centers[i], centers[j]) / (sigma * sigma)).exp() + if i == j { 1e-9 } else { 0.0 });
        let means: Vec<f64> = values.iter().map(|v| v.iter().map(|&x| x as f64).sum::<f64>() / n.max(1) as f64).collect();
        let rhs = Mat::<f64>::from_fn(n, values.len(), |j, t| values[t][j] as f64 - means[t]);
        let coeffs = if n == 0 {
            vec![Vec::new(); values.len()]
        } else {
            let sol = match phi.llt(Side::Lower) {
                Ok(llt) => llt.solve(&rhs),
                // Not positive definite (near-duplicate directions): LU with pivoting.
                Err(_) => phi.full_piv_lu().solve(&rhs),
            };
            (0..values.len()).map(|t| (0..n).map(|j| sol[(j, t)]).collect()).collect()
        };
        Rbf { centers, sigma, means, coeffs }
    }

    /// Every term's value at direction `d`.
    pub fn eval(&self, d: [f64; 3]) -> Vec<f64> {
        let inv = 1.0 / (self.sigma * self.sigma);
        let phi: Vec<f64> = self.centers.iter().map(|&c| (-dist2(c, d) * inv).exp()).collect();
        self.means.iter().zip(&self.coeffs).map(|(m, a)| m + a.iter().zip(&phi).map(|(x, p)| x * p).sum::<f64>()).collect()
    }
}

/// The unit direction through the centre of texel (s, t) of a `size × size` face.
pub fn texel_direction(face: usize, s: usize, t: usize, size: usize) -> [f64; 3] {
    let sc = 2.0 * (s as f64 + 0.5) / size as f64 - 1.0;
    let tc = 2.0 * (t as f64 + 0.5) / size as f64 - 1.0;
    let d = match face {
        0 => [1.0, -tc, -sc],
        1 => [-1.0, -tc, sc],
        2 => [sc, 1.0, tc],
        3 => [sc, -1.0, -tc],
        4 => [sc, -tc, 1.0],
        _ => [-sc, -tc, -1.0],
    };
    let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
    [d[0] / n, d[1] / n, d[2] / n]
}

/// Face and continuous face coordinates in [0, 1] of a direction.
pub fn face_coords(d: [f64; 3]) -> (usize, f64, f64) {
    let [x, y, z] = d;
    let (ax, ay, az) = (x.abs(), y.abs(), z.abs());
    let (face, sc, tc, ma) = if ax >= ay && ax >= az {
        if x > 0.0 { (0, -z, -y, ax) } else { (1, z, -y, ax) }
    } else if ay >= az {
        if y > 0.0 { (2, x, z, ay) } else { (3, x, -z, ay) }
    } else if z > 0.0 {
        (4, x, -y, az)
    } else {
        (5, -x, -y, az)
    };
    (face, (sc / ma + 1.0) * 0.5, (tc / ma + 1.0) * 0.5)
}

/// Evaluate every term on every texel: `out[term][face · size² + t · size + s]`.
pub fn resample(rbf: &Rbf, size: usize) -> Vec<Vec<f32>> {
    let mut out = vec![vec![0f32; 6 * size * size]; rbf.means.len()];
    for face in 0..6 {
        for t in 0..size {
            for s in 0..size {
                let v = rbf.eval(texel_direction(face, s, t, size));
                for (term, x) in v.iter().enumerate() {
                    out[term][face * size * size + t * size + s] = *x as f32;
                }
            }
        }
    }
    out
}

/// Bilinear lookup of one term's cube map (`6 · size²` values) at a direction,
/// clamped at face edges.
pub fn sample(cube: &[f32], size: usize, d: [f64; 3]) -> f32 {
    let (face, u, v) = face_coords(d);
    let x = (u * size as f64 - 0.5).clamp(0.0, (size - 1) as f64);
    let y = (v * size as f64 - 0.5).clamp(0.0, (size - 1) as f64);
    let (x0, y0) = (x.floor() as usize, y.floor() as usize);
    let (x1, y1) = ((x0 + 1).min(size - 1), (y0 + 1).min(size - 1));
    let (fx, fy) = ((x - x0 as f64) as f32, (y - y0 as f64) as f32);
    let at = |s: usize, t: usize| cube[face * size * size + t * size + s];
    let top = at(x0, y0) * (1.0 - fx) + at(x1, y0) * fx;
    let bottom = at(x0, y1) * (1.0 - fx) + at(x1, y1) * fx;
    top * (1.0 - fy) + bottom * fy
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fibonacci_sphere(n: usize) -> Vec<[f32; 3]> {
        crate::reflectance_gen::fibonacci_spiral(n, 1.0, -1.0)
    }

    #[test]
    fn interpolates_at_samples_and_is_smooth_between() {
        let dirs = fibonacci_sphere(120);
        let f = |d: [f64; 3]| (0.3 + 0.5 * d[2] + 0.2 * d[0] * d[1]) as f32;
        let vals = vec![dirs.iter().map(|&d| f(normalize(d))).collect::<Vec<_>>()];
        let rbf = Rbf::fit(&dirs, &vals);
        for (j, &d) in dirs.iter().enumerate() {
            assert!((rbf.eval(normalize(d))[0] - vals[0][j] as f64).abs() < 1e-5);
        }
        let cube = resample(&rbf, 32);
        let mut worst = 0.0f32;
        for d in fibonacci_sphere(500) {
            let n = normalize(d);
            worst = worst.max((sample(&cube[0], 32, n) - f(n)).abs());
        }
        assert!(worst < 0.02, "cube lookup error {worst}");
    }

    #[test]
    fn faces_round_trip() {
        for face in 0..6 {
            for (s, t) in [(0, 0), (3, 7), (7, 7)] {
                let d = texel_direction(face, s, t, 8);
                let (f, u, v) = face_coords(d);
                assert_eq!(f, face);
                assert!(((u * 8.0 - 0.5) - s as f64).abs() < 1e-9 && ((v * 8.0 - 0.5) - t as f64).abs() < 1e-9);
            }
        }
    }
}
