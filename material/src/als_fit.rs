//! Per-texel fitting of the d-BRDF by alternating least squares (thesis
//! ch. 6 §4.2): with the meso-structure fixed, a texel's samples (light and
//! view in its local frame, reflected radiance) determine c_d, the NDF and
//! r0, each in closed form when the others are held.
//!
//! The model of one sample is m = (k1·n)·L_i·(c_d/π + q(h)·F(k1·h)/D) with
//! D = k1·n + k2·n − (k1·n)(k2·n), q = c_s·p and F = r0 + (1 − r0)(1 −
//! k1·h)^5. The thesis alternates closed-form least-squares steps for c_d
//! (λ_d = (k1·n)/π), p (per half-vector bin, λ_p = c_s·F·(k1·n)/D), c_s and
//! r0. Measured on Bonn-sampled synthetic texels, that alternation needs
//! over 60 rounds to settle r0 and c_s (r0 and the NDF trade against each
//! other at every step). Here the same least-squares problem is solved in
//! an order that converges in a fixed number of steps: for a fixed r0 the
//! model is linear in c_d and q together, so both come from one set of
//! normal equations (q over the bilinear basis the model evaluates it
//! with, solved by a banded Cholesky factorization: the sums are
//! polynomials in r0, gathered in one pass over the samples); r0 is found
//! by golden-section search over [0, 1] of the error left. Then c_d is
//! clamped to [0, 1], q to ≥ 0, texels without data are filled by
//! push-pull, and q is split into c_s
//! (the largest channel's ∫q dω, at most 1 − max(c_d)) and p under the
//! NDF's energy constraints (thesis ch. 6 §4.2's three).
//!
//! Weights w = 1/L² (the squared derivative of ln L) make it minimize the
//! error of log radiance, as the thesis asks. Interpretation: the thesis
//! prints δ_p and δ_s without the (k1·n) factor on c_d/π; since L_r/L_i =
//! ρ·(k1·n), the factor belongs there and is kept.

use crate::banded_cholesky::ArrowBand;
use crate::conjugate_gradients::solve;
use crate::dbrdf::{denominator, half_vector, schlick, DBrdf};
use crate::parabolic_ndf::ParabolicNdf;

/// One observation of a texel, in its local frame (z = normal).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Toward the light.
    pub k1: [f64; 3],
    /// Toward the viewer.
    pub k2: [f64; 3],
    /// Reflected radiance, linear RGB.
    pub radiance: [f64; 3],
}

/// `samples` (in a texel's frame of ψ = 0) in its frame turned by `psi`
/// about the normal, as `render::tangent_frame` turns the tangent (t =
/// cos ψ·t0 + sin ψ·b0, b = n × t): (x, y, z) reads (x cos ψ + y sin ψ,
/// −x sin ψ + y cos ψ, z).
pub fn turned_samples(samples: &[Sample], psi: f64) -> Vec<Sample> {
    let (s, c) = psi.sin_cos();
    let turn = |v: [f64; 3]| [c * v[0] + s * v[1], -s * v[0] + c * v[1], v[2]];
    samples.iter().map(|x| Sample { k1: turn(x.k1), k2: turn(x.k2), radiance: x.radiance }).collect()
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FitSettings {
    /// L_i, the irradiance of the capture (thesis: 3).
    pub irradiance: f64,
    /// Parabolic-map texels per side of the NDF.
    pub ndf_size: usize,
    /// Steps of the golden-section search for r0 (each solves c_d and
    /// the NDF for the r0 it tries; 24 steps: r0 to 1e-5).
    pub rounds: usize,
    /// Apply the energy constraints to c_s and p. A texel's fit is only a
    /// step of decomposition: its NDF, extrapolated by push-pull into half
    /// vectors its samples miss, can integrate above the truth, so there
    /// they are applied once per basis material instead.
    pub enforce_energy: bool,
}

impl Default for FitSettings {
    fn default() -> Self {
        FitSettings { irradiance: 3.0, ndf_size: 16, rounds: 24, enforce_energy: true }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct TexelFit {
    pub brdf: DBrdf,
    pub ndf: ParabolicNdf,
    /// RMS of ln(model) − ln(sample) over the samples used.
    pub rms_log: f64,
}

/// What a sample contributes, precomputed: (k1·n, h, k1·h, 1/D, weight).
struct Prepared {
    cos1: f64,
    h: [f64; 3],
    k1h: f64,
    inv_d: f64,
    w: f64,
    l: [f64; 3],
}

fn prepare(samples: &[Sample], irradiance: f64) -> Vec<Prepared> {
    let mean = samples.iter().map(|s| s.radiance.iter().sum::<f64>() / 3.0).sum::<f64>() / samples.len().max(1) as f64;
    let floor = (1e-3 * mean).max(1e-12);
    samples
        .iter()
        .filter(|s| s.k1[2] > 1e-6 && s.k2[2] > 1e-6)
        .filter_map(|s| {
            let h = half_vector(s.k1, s.k2)?;
            let lum = s.radiance.iter().sum::<f64>() / 3.0;
            Some(Prepared {
                cos1: s.k1[2],
                k1h: (s.k1[0] * h[0] + s.k1[1] * h[1] + s.k1[2] * h[2]).clamp(0.0, 1.0),
                inv_d: 1.0 / denominator(s.k1, s.k2),
                h,
                w: 1.0 / (lum.max(0.0) + floor).powi(2),
                l: s.radiance.map(|v| v / irradiance),
            })
        })
        .collect()
}

/// The model's L/L_i for a prepared sample.
fn model(p: &Prepared, b: &DBrdf, ndf: &ParabolicNdf) -> [f64; 3] {
    let ph = ndf.lookup(p.h);
    let spec = b.c_s * schlick(b.r0, p.k1h) * p.inv_d;
    [0, 1, 2].map(|c| p.cos1 * (b.c_d[c] / std::f64::consts::PI + spec * ph[c]))
}

/// Fit one texel's c_d, NDF, c_s and r0 from its samples.
pub fn fit_texel(samples: &[Sample], settings: &FitSettings) -> TexelFit {
    let prepared = prepare(samples, settings.irradiance);
    // Golden-section search over r0 of the error left when c_d and q are
    // solved for it.
    let phi = (5f64.sqrt() - 1.0) / 2.0;
    let (mut lo, mut hi) = (0.0f64, 1.0f64);
    let mut x1 = hi - phi * (hi - lo);
    let mut x2 = lo + phi * (hi - lo);
    let system = TexelSystem::new(&prepared, settings.ndf_size);
    let eval = |r0: f64| system.solve(r0);
    let (mut f1, mut f2) = (eval(x1).0, eval(x2).0);
    for _ in 0..settings.rounds.max(1) {
        if f1 <= f2 {
            hi = x2;
            x2 = x1;
            f2 = f1;
            x1 = hi - phi * (hi - lo);
            f1 = eval(x1).0;
        } else {
            lo = x1;
            x1 = x2;
            f1 = f2;
            x2 = lo + phi * (hi - lo);
            f2 = eval(x2).0;
        }
    }
    let r0 = if f1 <= f2 { x1 } else { x2 };
    let (_, mut brdf, q) = eval(r0);
    let ndf = split_specular(&mut brdf, q, settings.enforce_energy);
    let rms_log = rms_log(&prepared, &brdf, &ndf);
    TexelFit { brdf, ndf, rms_log }
}

/// c_d and r0 of one texel whose specular lobe is given: `q(h)` = c_s·p(h)
/// per channel in the texel's local frame (a basis material's, turned by
/// the texel's orientation). c_d by weighted least squares for each r0 of
/// a golden-section search over [0, 1] (`settings.rounds` steps), clamped
/// to [0, 1].
pub fn fit_with_lobe(samples: &[Sample], settings: &FitSettings, q: &(dyn Fn([f64; 3]) -> [f64; 3] + Sync)) -> ([f64; 3], f64) {
    let ps = prepare(samples, settings.irradiance);
    let sums = LobeSums::new(ps.iter().map(|p| (p, q(p.h))));
    let solve = |r0: f64| sums.at(r0);
    let phi = (5f64.sqrt() - 1.0) / 2.0;
    let (mut lo, mut hi) = (0.0f64, 1.0f64);
    let (mut x1, mut x2) = (hi - phi * (hi - lo), lo + phi * (hi - lo));
    let (mut f1, mut f2) = (solve(x1).1, solve(x2).1);
    for _ in 0..settings.rounds.max(1) {
        if f1 <= f2 {
            (hi, x2, f2) = (x2, x1, f1);
            x1 = hi - phi * (hi - lo);
            f1 = solve(x1).1;
        } else {
            (lo, x1, f1) = (x1, x2, f2);
            x2 = lo + phi * (hi - lo);
            f2 = solve(x2).1;
        }
    }
    let r0 = if f1 <= f2 { x1 } else { x2 };
    (solve(r0).0, r0)
}

/// A texel's samples at a fixed r0, prepared once for the error under a
/// material's lobe turned by any ψ about the normal ([`TurnSums::error`]).
/// A turn changes only the half vector's x and y (k1·n, k1·h, D and the
/// weights stay), and so only its parabolic coordinates (s, t) = (h_x,
/// h_y) / (1 + h_z), which turn by the same angle: in the frame of ψ, h
/// reads (h_x cos ψ + h_y sin ψ, −h_x sin ψ + h_y cos ψ, h_z), as
/// `render::tangent_frame` turns the tangent. With the lobe L_c = c_s·p_c
/// and μ = (k1·n)·(f + r0·(1 − f))/D the lobe's factor at r0, the error
/// left with c_d in closed form ([`LobeSums`] at r0) needs per channel
/// only Σ w·λ_d·μ·L_c, Σ w·μ²·L_c² and Σ w·μ·l_c·L_c: three products per
/// sample and channel after the lookup. Those sums are linear in the
/// per-sample factors, so samples with the same half vector (a pair and
/// its reciprocal: k1 + k2 = k2 + k1 exactly) are held once with their
/// factors added: one lookup for both.
pub struct TurnSums {
    /// Per distinct half vector: (s, t) at ψ = 0, and the sums over its
    /// samples of w·λ_d·μ, w·μ², w·μ·l_c.
    st: Vec<[f64; 2]>,
    dm: Vec<f64>,
    mm: Vec<f64>,
    ml: Vec<[f64; 3]>,
    /// Σ w·λ_d², and per channel Σ w·λ_d·l_c and Σ w·l_c².
    dd: f64,
    dl: [f64; 3],
    ll: [f64; 3],
}

impl TurnSums {
    pub fn new(samples: &[Sample], settings: &FitSettings, r0: f64) -> TurnSums {
        let inv_pi = 1.0 / std::f64::consts::PI;
        let ps = prepare(samples, settings.irradiance);
        let mut t = TurnSums { st: Vec::with_capacity(ps.len()), dm: Vec::with_capacity(ps.len()), mm: Vec::with_capacity(ps.len()), ml: Vec::with_capacity(ps.len()), dd: 0.0, dl: [0.0; 3], ll: [0.0; 3] };
        for p in &ps {
            let ld = p.cos1 * inv_pi;
            let f = (1.0 - p.k1h.clamp(0.0, 1.0)).powi(5);
            let mu = p.cos1 * (f + r0 * (1.0 - f)) * p.inv_d;
            let (s, tt) = crate::parabolic_ndf::to_parabolic(p.h);
            t.st.push([s, tt]);
            t.dm.push(p.w * ld * mu);
            t.mm.push(p.w * mu * mu);
            t.ml.push(p.l.map(|l| p.w * mu * l));
            t.dd += p.w * ld * ld;
            for c in 0..3 {
                t.dl[c] += p.w * ld * p.l[c];
                t.ll[c] += p.w * p.l[c] * p.l[c];
            }
        }
        t.merge_shared_half_vectors();
        t
    }

    /// One entry per distinct (s, t) (bit-identical coordinates), its
    /// factors summed; entries in the order of their coordinates' bits.
    fn merge_shared_half_vectors(&mut self) {
        let key = |st: [f64; 2]| (st[0].to_bits(), st[1].to_bits());
        let mut order: Vec<usize> = (0..self.st.len()).collect();
        order.sort_by_key(|&i| (key(self.st[i]), i));
        let (mut st, mut dm, mut mm, mut ml) = (Vec::new(), Vec::new(), Vec::new(), Vec::<[f64; 3]>::new());
        for i in order {
            if st.last().map(|&l| key(l)) != Some(key(self.st[i])) {
                st.push(self.st[i]);
                dm.push(0.0);
                mm.push(0.0);
                ml.push([0.0; 3]);
            }
            let j = st.len() - 1;
            dm[j] += self.dm[i];
            mm[j] += self.mm[i];
            for c in 0..3 {
                ml[j][c] += self.ml[i][c];
            }
        }
        (self.st, self.dm, self.mm, self.ml) = (st, dm, mm, ml);
    }

    /// The weighted error left under the lobe c_s·`ndf` turned by `psi`,
    /// with c_d fitted in closed form and clamped to [0, 1].
    pub fn error(&self, ndf: &ParabolicNdf, cs: f64, psi: f64) -> f64 {
        let (sn, c) = psi.sin_cos();
        let (mut a, mut b, mut g) = ([0.0; 3], [0.0; 3], [0.0; 3]);
        for i in 0..self.st.len() {
            let [s, t] = self.st[i];
            let lobe = ndf.lookup_at(c * s + sn * t, -sn * s + c * t);
            for ch in 0..3 {
                let lo = cs * lobe[ch];
                a[ch] += self.dm[i] * lo;
                b[ch] += self.mm[i] * lo * lo;
                g[ch] += self.ml[i][ch] * lo;
            }
        }
        let mut err = 0.0;
        for ch in 0..3 {
            let x = if self.dd > 0.0 { ((self.dl[ch] - a[ch]) / self.dd).clamp(0.0, 1.0) } else { 0.0 };
            err += x * x * self.dd + b[ch] + self.ll[ch] + 2.0 * x * a[ch] - 2.0 * x * self.dl[ch] - 2.0 * g[ch];
        }
        err.max(0.0)
    }
}

/// The sums over a texel's samples that give c_d (weighted least squares,
/// clamped to [0, 1]) and the weighted squared error left under a fixed
/// lobe, for any r0, in closed form. With λ_d = (k1·n)/π and the lobe's
/// term λ_q·L_c = (a + r0·b)·L_c (Schlick is linear in r0: a =
/// (k1·n)·f/D, b = (k1·n)·(1 − f)/D, f = (1 − k1·h)^5), the error of
/// channel c is Σ w (λ_d·c_d + (a + r0·b)·L_c − l_c)², expanded into the
/// sums below: one pass over the samples, then O(1) per r0.
struct LobeSums {
    /// Σ w·λ_d².
    dd: f64,
    /// Per channel: Σ w·λ_d·l, Σ w·λ_d·a·L, Σ w·λ_d·b·L, Σ w·l², Σ w·a²·L²,
    /// Σ w·a·b·L², Σ w·b²·L², Σ w·a·L·l, Σ w·b·L·l.
    c: [[f64; 9]; 3],
}

impl LobeSums {
    fn new<'a>(samples: impl Iterator<Item = (&'a Prepared, [f64; 3])>) -> LobeSums {
        let inv_pi = 1.0 / std::f64::consts::PI;
        let mut t = LobeSums { dd: 0.0, c: [[0.0; 9]; 3] };
        for (p, lobe) in samples {
            let ld = p.cos1 * inv_pi;
            let f = (1.0 - p.k1h.clamp(0.0, 1.0)).powi(5);
            let (a, b) = (p.cos1 * f * p.inv_d, p.cos1 * (1.0 - f) * p.inv_d);
            t.dd += p.w * ld * ld;
            for c in 0..3 {
                let (l, lo) = (p.l[c], lobe[c]);
                let (wa, wb) = (p.w * a * lo, p.w * b * lo);
                let s = &mut t.c[c];
                s[0] += p.w * ld * l;
                s[1] += wa * ld;
                s[2] += wb * ld;
                s[3] += p.w * l * l;
                s[4] += wa * a * lo;
                s[5] += wa * b * lo;
                s[6] += wb * b * lo;
                s[7] += wa * l;
                s[8] += wb * l;
            }
        }
        t
    }

    /// c_d and the error left at `r0`.
    fn at(&self, r0: f64) -> ([f64; 3], f64) {
        let mut cd = [0.0; 3];
        let mut err = 0.0;
        for c in 0..3 {
            let s = &self.c[c];
            let spec_d = s[1] + r0 * s[2];
            cd[c] = if self.dd > 0.0 { ((s[0] - spec_d) / self.dd).clamp(0.0, 1.0) } else { 0.0 };
            let x = cd[c];
            err += x * x * self.dd + s[4] + r0 * (2.0 * s[5] + r0 * s[6]) + s[3] + 2.0 * x * spec_d - 2.0 * x * s[0] - 2.0 * (s[7] + r0 * s[8]);
        }
        (cd, err.max(0.0))
    }
}

/// The normal equations of q over the bilinear basis of a parabolic map:
/// a texel couples with its 8 neighbours, `band[k][(dj + 1)·3 + di + 1]`.
struct Band {
    size: usize,
    band: Vec<[f64; 9]>,
    seen: Vec<bool>,
}

impl Band {
    fn new(size: usize) -> Band {
        Band { size, band: vec![[0.0; 9]; size * size], seen: vec![false; size * size] }
    }

    /// Add coef·φφᵀ for a sample with bilinear texels `k` and weights `wt`.
    fn add(&mut self, k: &[usize; 4], wt: &[f64; 4], coef: f64) {
        let size = self.size;
        // Each texel's column and row once (integer divisions are slow).
        let at = k.map(|k| ((k % size) as i64, (k / size) as i64));
        for x in 0..4 {
            if wt[x] == 0.0 {
                continue;
            }
            self.seen[k[x]] = true;
            for y in 0..4 {
                if wt[y] != 0.0 {
                    let (di, dj) = (at[y].0 - at[x].0, at[y].1 - at[x].1);
                    self.band[k[x]][((dj + 1) * 3 + (di + 1)) as usize] += coef * wt[x] * wt[y];
                }
            }
        }
    }

    /// out += A·x. Each row sums its neighbours in the order dj, di =
    /// −1, 0, 1 (the same bits whichever branch below runs).
    fn mul_add(&self, x: &[f64], out: &mut [f64]) {
        let size = self.size;
        for j in 0..size {
            let interior_row = j >= 1 && j + 1 < size;
            for i in 0..size {
                let k = j * size + i;
                let b = &self.band[k];
                let mut v = 0.0;
                if interior_row && i >= 1 && i + 1 < size {
                    // All nine neighbours exist: no bounds to test.
                    for dj in 0..3 {
                        let row = &x[(j + dj - 1) * size + i - 1..][..3];
                        for di in 0..3 {
                            v += b[dj * 3 + di] * row[di];
                        }
                    }
                } else {
                    for dj in 0..3 {
                        if j + dj < 1 || j + dj > size {
                            continue;
                        }
                        for di in 0..3 {
                            if i + di >= 1 && i + di <= size {
                                v += b[dj * 3 + di] * x[(j + dj - 1) * size + i + di - 1];
                            }
                        }
                    }
                }
                out[k] += v;
            }
        }
    }

    /// A tiny ridge relative to the mean diagonal, so texels without data
    /// keep the system definite.
    fn ridge(&self) -> f64 {
        let used = self.seen.iter().filter(|&&s| s).count().max(1) as f64;
        1e-9 * (0..self.band.len()).filter(|&k| self.seen[k]).map(|k| self.band[k][4]).sum::<f64>() / used
    }

    /// Clamp q ≥ 0 where data was seen (0 elsewhere), fill holes by push-pull
    /// and zero beyond the half-vector angle `reach` (radians).
    fn finish(&self, q: &mut ParabolicNdf, reach: f64) {
        let size = self.size;
        for k in 0..size * size {
            q.values[k] = if self.seen[k] { q.values[k].map(|v| v.max(0.0)) } else { [0.0; 3] };
        }
        let weight: Vec<f64> = (0..size * size).map(|k| if self.seen[k] { self.band[k][4] } else { 0.0 }).collect();
        q.push_pull(&weight);
        for j in 0..size {
            for i in 0..size {
                if q.texel_direction(i, j).is_some_and(|h| h[2].acos() > reach) {
                    q.values[j * size + i] = [0.0; 3];
                }
            }
        }
    }
}

/// The half-vector angle beyond which samples say nothing: the largest
/// seen, plus two texels of the map.
fn reach_of<'a>(hs: impl Iterator<Item = &'a Prepared>, size: usize) -> f64 {
    hs.map(|p| p.h[2]).fold(1.0, f64::min).acos() + 4.0 / size as f64
}

/// One basis material's lobe q = c_s·p (per channel, in the material's
/// frame) from all its texels' samples, each texel's c_d and r0 held: the
/// weighted least squares over the bilinear basis, gathered texel by
/// texel ([`MaterialLobe::add`]; partial sums of disjoint texel sets are
/// added with [`MaterialLobe::merge`]), solved by conjugate gradients,
/// then clamped, filled and cut as a texel's.
pub struct MaterialLobe {
    band: Band,
    rhs: Vec<[f64; 3]>,
    lowest: f64,
    irradiance: f64,
}

impl MaterialLobe {
    pub fn new(settings: &FitSettings) -> MaterialLobe {
        let size = settings.ndf_size;
        MaterialLobe { band: Band::new(size), rhs: vec![[0.0; 3]; size * size], lowest: 1.0, irradiance: settings.irradiance }
    }

    /// A member texel's samples (in the material's frame) with its c_d and r0.
    pub fn add(&mut self, samples: &[Sample], cd: [f64; 3], r0: f64) {
        let grid = ParabolicNdf::zeros(self.band.size);
        let ps = prepare(samples, self.irradiance);
        for p in &ps {
            let (k, wt) = grid.bilinear(p.h);
            let lq = p.cos1 * schlick(r0, p.k1h) * p.inv_d;
            self.band.add(&k, &wt, p.w * lq * lq);
            for x in 0..4 {
                for c in 0..3 {
                    self.rhs[k[x]][c] += p.w * lq * wt[x] * (p.l[c] - p.cos1 * cd[c] / std::f64::consts::PI);
                }
            }
        }
        self.lowest = ps.iter().map(|p| p.h[2]).fold(self.lowest, f64::min);
    }

    /// Add the sums of other texels.
    pub fn merge(&mut self, o: &MaterialLobe) {
        for (a, b) in self.band.band.iter_mut().zip(&o.band.band) {
            for e in 0..9 {
                a[e] += b[e];
            }
        }
        for (a, b) in self.band.seen.iter_mut().zip(&o.band.seen) {
            *a |= *b;
        }
        for (a, b) in self.rhs.iter_mut().zip(&o.rhs) {
            for c in 0..3 {
                a[c] += b[c];
            }
        }
        self.lowest = self.lowest.min(o.lowest);
    }

    pub fn solve(&self) -> ParabolicNdf {
        let size = self.band.size;
        let n = size * size;
        let ridge = self.band.ridge();
        let mul = |x: &[f64], out: &mut [f64]| {
            for k in 0..n {
                out[k] = ridge * x[k];
            }
            self.band.mul_add(x, out);
        };
        let mut q = ParabolicNdf::zeros(size);
        for c in 0..3 {
            let r: Vec<f64> = self.rhs.iter().map(|v| v[c]).collect();
            let x = solve(&mul, &r, None, 400, 1e-14);
            for k in 0..n {
                q.values[k][c] = x[k];
            }
        }
        self.band.finish(&mut q, self.lowest.acos() + 4.0 / size as f64);
        q
    }
}

/// A texel's normal equations for every r0 at once. For a fixed r0 the
/// model is linear in c_d and q = c_s·p (per channel, the same matrix);
/// with F = r0 + (1 − r0)·f, f = (1 − k1·h)^5, q's basis value
/// λ_q = (k1·n)·F/D is a + r0·b, so every sum of the normal equations is a
/// polynomial of degree ≤ 2 in r0. One pass over the samples gathers the
/// coefficients; each r0 the search tries then costs a banded Cholesky
/// solve of the map's texels and c_d (`banded_cholesky`), and its error
/// the quadratic form of those sums, not passes over the samples.
struct TexelSystem {
    size: usize,
    /// Σ w·λ_d², Σ w·λ_d·l, Σ w·l² (λ_d = (k1·n)/π).
    dd: f64,
    rd: [f64; 3],
    ll: [f64; 3],
    /// Σ w·λ_q²·φφᵀ as a² + r0·2ab + r0²·b².
    band: [Band; 3],
    /// Σ w·λ_d·λ_q·φ and Σ w·λ_q·φ·l as a + r0·b.
    dq: [Vec<f64>; 2],
    rq: [Vec<[f64; 3]>; 2],
    reach: f64,
}

impl TexelSystem {
    fn new(ps: &[Prepared], size: usize) -> TexelSystem {
        let grid = ParabolicNdf::zeros(size);
        let n = size * size;
        let inv_pi = 1.0 / std::f64::consts::PI;
        let mut t = TexelSystem {
            size,
            dd: 0.0,
            rd: [0.0; 3],
            ll: [0.0; 3],
            band: [Band::new(size), Band::new(size), Band::new(size)],
            dq: [vec![0.0; n], vec![0.0; n]],
            rq: [vec![[0.0; 3]; n], vec![[0.0; 3]; n]],
            reach: reach_of(ps.iter(), size),
        };
        for p in ps {
            let (k, wt) = grid.bilinear(p.h);
            let ld = p.cos1 * inv_pi;
            let f = (1.0 - p.k1h.clamp(0.0, 1.0)).powi(5);
            let (a, b) = (p.cos1 * f * p.inv_d, p.cos1 * (1.0 - f) * p.inv_d);
            t.dd += p.w * ld * ld;
            for c in 0..3 {
                t.rd[c] += p.w * ld * p.l[c];
                t.ll[c] += p.w * p.l[c] * p.l[c];
            }
            t.band[0].add(&k, &wt, p.w * a * a);
            t.band[1].add(&k, &wt, 2.0 * p.w * a * b);
            t.band[2].add(&k, &wt, p.w * b * b);
            for x in 0..4 {
                t.dq[0][k[x]] += p.w * ld * a * wt[x];
                t.dq[1][k[x]] += p.w * ld * b * wt[x];
                for c in 0..3 {
                    t.rq[0][k[x]][c] += p.w * a * wt[x] * p.l[c];
                    t.rq[1][k[x]][c] += p.w * b * wt[x] * p.l[c];
                }
            }
        }
        t
    }

    /// c_d and q for `r0`, then c_d clamped to [0, 1] and q to ≥ 0, texels
    /// without data filled by push-pull and q cut beyond the half vectors
    /// seen (c_s = 1, q as the NDF); and the weighted squared error of that
    /// clamped model.
    fn solve(&self, r0: f64) -> (f64, DBrdf, ParabolicNdf) {
        let (size, n) = (self.size, self.size * self.size);
        let mut band = Band::new(size);
        band.seen.clone_from(&self.band[0].seen);
        for k in 0..n {
            for e in 0..9 {
                band.band[k][e] = self.band[0].band[k][e] + r0 * (self.band[1].band[k][e] + r0 * self.band[2].band[k][e]);
            }
        }
        let dq: Vec<f64> = (0..n).map(|k| self.dq[0][k] + r0 * self.dq[1][k]).collect();
        let rq: Vec<[f64; 3]> = (0..n).map(|k| [0, 1, 2].map(|c| self.rq[0][k][c] + r0 * self.rq[1][k][c])).collect();
        let mut ridge = band.ridge().max(1e-9 * self.dd).max(1e-300);
        // The ridge keeps it definite; should rounding still leave a pivot
        // at zero, a larger one does. Values that no ridge mends (not
        // finite) leave c_d and q at zero.
        let mut factor = None;
        for _ in 0..8 {
            let mut m = ArrowBand::zeros(n, size + 1);
            for k in 0..n {
                let (i, j) = (k % size, k / size);
                for (e, v) in band.band[k].iter().enumerate() {
                    let (di, dj) = (e % 3, e / 3);
                    if j + dj < 1 || j + dj > size || i + di < 1 || i + di > size {
                        continue;
                    }
                    let col = (j + dj - 1) * size + i + di - 1;
                    if col < k {
                        m.set(k, col, *v);
                    } else if col == k {
                        m.set(k, k, v + ridge);
                    }
                }
                m.set_last(k, dq[k]);
            }
            m.set_last(n, self.dd + ridge);
            factor = m.factor();
            if factor.is_some() {
                break;
            }
            ridge *= 1e3;
        }
        let mut b = DBrdf { c_d: [0.0; 3], c_s: 1.0, r0 };
        let mut q = ParabolicNdf::zeros(size);
        for c in 0..3 {
            let rhs: Vec<f64> = rq.iter().map(|r| r[c]).chain(std::iter::once(self.rd[c])).collect();
            let x = factor.as_ref().map_or_else(|| vec![0.0; n + 1], |f| f.solve(&rhs));
            b.c_d[c] = x[n].clamp(0.0, 1.0);
            for k in 0..n {
                q.values[k][c] = x[k];
            }
        }
        band.finish(&mut q, self.reach);
        // Σ w (λ_d·c_d + λ_q·q(h) − l)² = Σ w l² − 2 xᵀr + xᵀA x.
        let mut error = 0.0;
        let mut aq = vec![0.0; n];
        for c in 0..3 {
            let xq: Vec<f64> = q.values.iter().map(|v| v[c]).collect();
            aq.iter_mut().for_each(|v| *v = 0.0);
            band.mul_add(&xq, &mut aq);
            let cd = b.c_d[c];
            let quad = (0..n).map(|k| xq[k] * (aq[k] + 2.0 * cd * dq[k])).sum::<f64>() + self.dd * cd * cd;
            let lin = cd * self.rd[c] + (0..n).map(|k| xq[k] * rq[k][c]).sum::<f64>();
            error += self.ll[c] - 2.0 * lin + quad;
        }
        (error.max(0.0), b, q)
    }
}

/// Split q into c_s and p: c_s is the largest channel's ∫q dω and p =
/// q/c_s. Under the energy constraints c_s is at most 1 − max(c_d) and p
/// is clamped to ≤ 1/dω and ∫p dω ≤ 1; without them q is kept as fitted.
fn split_specular(b: &mut DBrdf, mut q: ParabolicNdf, energy: bool) -> ParabolicNdf {
    let cs = q.integral().into_iter().fold(0.0, f64::max);
    let max_cd = b.c_d.into_iter().fold(0.0, f64::max);
    b.c_s = if energy { cs.min(1.0 - max_cd).max(0.0) } else { cs.max(0.0) };
    if b.c_s <= 0.0 {
        b.c_s = 0.0;
        return ParabolicNdf::zeros(q.size);
    }
    for v in q.values.iter_mut() {
        *v = v.map(|x| x / b.c_s);
    }
    if energy {
        q.conserve_energy();
    }
    q
}

fn rms_log(ps: &[Prepared], b: &DBrdf, ndf: &ParabolicNdf) -> f64 {
    let mut sum = 0.0;
    let mut n = 0usize;
    for p in ps {
        let m = model(p, b, ndf);
        for c in 0..3 {
            if p.l[c] > 0.0 && m[c] > 0.0 {
                sum += (m[c].ln() - p.l[c].ln()).powi(2);
                n += 1;
            }
        }
    }
    if n == 0 { 0.0 } else { (sum / n as f64).sqrt() }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::directions::{bonn_angles, direction};

    /// `Band::mul_add` is the banded product, term for term in the order
    /// the band documents (so the same bits as a plain nine-point loop).
    #[test]
    fn band_product_is_the_nine_point_sum() {
        let size = 7;
        let mut band = Band::new(size);
        let mut seed = 0x1234_5678u32;
        let mut rnd = || {
            seed ^= seed << 13;
            seed ^= seed >> 17;
            seed ^= seed << 5;
            seed as f64 / u32::MAX as f64 - 0.5
        };
        for b in band.band.iter_mut() {
            b.iter_mut().for_each(|v| *v = rnd());
        }
        let x: Vec<f64> = (0..size * size).map(|_| rnd()).collect();
        let mut out = vec![0.25; size * size];
        band.mul_add(&x, &mut out);
        for k in 0..size * size {
            let (i, j) = ((k % size) as i64, (k / size) as i64);
            let mut v = 0.0;
            for dj in -1..=1i64 {
                for di in -1..=1i64 {
                    let (ii, jj) = (i + di, j + dj);
                    if (0..size as i64).contains(&ii) && (0..size as i64).contains(&jj) {
                        v += band.band[k][((dj + 1) * 3 + di + 1) as usize] * x[(jj * size as i64 + ii) as usize];
                    }
                }
            }
            assert_eq!(out[k].to_bits(), (0.25 + v).to_bits(), "row {k}");
        }
    }

    /// An anisotropic lobe: elliptical Gaussian in the parabolic plane,
    /// wider along x than y, tinted.
    fn lobe(h: [f64; 3]) -> [f64; 3] {
        let (s, t) = crate::parabolic_ndf::to_parabolic(h);
        let g = (-(s * s) / (2.0 * 0.18f64.powi(2)) - (t * t) / (2.0 * 0.09f64.powi(2))).exp();
        [g, 0.9 * g, 0.7 * g].map(|v| v * 12.0)
    }

    fn bonn_samples(truth: &DBrdf, ndf: &ParabolicNdf, irradiance: f64) -> Vec<Sample> {
        let dirs: Vec<[f64; 3]> = bonn_angles().into_iter().map(|(t, p)| direction(t, p)).collect();
        let mut out = Vec::new();
        for &k1 in &dirs {
            for &k2 in &dirs {
                let ph = half_vector(k1, k2).map_or([0.0; 3], |h| ndf.lookup(h));
                out.push(Sample { k1, k2, radiance: truth.radiance(k1, k2, ph, irradiance) });
            }
        }
        out
    }

    #[test]
    fn als_recovers_known_dbrdf_parameters_from_bonn_sampling() {
        let settings = FitSettings::default();
        let mut ndf = ParabolicNdf::from_fn(settings.ndf_size, lobe);
        ndf.conserve_energy();
        for truth in [DBrdf { c_d: [0.55, 0.30, 0.12], c_s: 0.35, r0: 0.08 }, DBrdf { c_d: [0.1, 0.12, 0.3], c_s: 0.6, r0: 0.3 }] {
            let samples = bonn_samples(&truth, &ndf, settings.irradiance);
            let fit = fit_texel(&samples, &settings);
            let b = fit.brdf;
            for c in 0..3 {
                assert!((b.c_d[c] - truth.c_d[c]).abs() < 1e-3, "c_d {:?} against {:?}", b.c_d, truth.c_d);
            }
            assert!((b.c_s - truth.c_s).abs() < 5e-3 * truth.c_s, "c_s {} against {}", b.c_s, truth.c_s);
            assert!((b.r0 - truth.r0).abs() < 1e-3, "r0 {} against {}", b.r0, truth.r0);
            // The lobe itself where it matters (c_s·p within 10 % of its peak).
            let peak = truth.c_s * lobe([0.0, 0.0, 1.0])[0];
            let (mut worst, mut n) = (0.0f64, 0);
            for j in 0..ndf.size {
                for i in 0..ndf.size {
                    let k = j * ndf.size + i;
                    if ndf.texel_direction(i, j).is_some() && truth.c_s * ndf.values[k][0] > 0.1 * peak {
                        worst = worst.max((b.c_s * fit.ndf.values[k][0] - truth.c_s * ndf.values[k][0]).abs() / peak);
                        n += 1;
                    }
                }
            }
            assert!(n > 4 && worst < 0.01, "{n} texels, worst {worst}");
            assert!(fit.rms_log < 1e-4, "log RMS {}", fit.rms_log);
            eprintln!("truth {truth:?}: fitted {b:?}, worst NDF texel {worst:.4} of the peak, log RMS {:.2e}", fit.rms_log);
        }
    }

    /// The turn error with reciprocal samples merged is the error summed
    /// over every sample turned into the frame of ψ, with c_d in closed
    /// form, and the merge holds each shared half vector once.
    #[test]
    fn turn_error_over_merged_half_vectors_is_the_error_over_all_samples() {
        let settings = FitSettings::default();
        let p = crate::synthetic::lobe(0.2, 0.08, [1.0, 0.9, 0.8]);
        let (cs, r0) = (0.4, 0.1);
        let mut samples = bonn_samples(&DBrdf { c_d: [0.3, 0.2, 0.1], c_s: cs, r0 }, &p, settings.irradiance);
        // Spoil the radiance a little (and unevenly between a pair and its
        // reciprocal) so the error is not zero.
        for (i, s) in samples.iter_mut().enumerate() {
            s.radiance = s.radiance.map(|v| v * (1.0 + 0.05 * ((i * 37 % 11) as f64 / 11.0 - 0.5)));
        }
        let sums = TurnSums::new(&samples, &settings, r0);
        assert!(sums.st.len() * 10 < samples.len() * 6, "{} entries for {} samples", sums.st.len(), samples.len());
        for psi in [0.0, 0.7, 2.9] {
            let ps = prepare(&turned_samples(&samples, psi), settings.irradiance);
            let inv_pi = 1.0 / std::f64::consts::PI;
            let term = |q: &Prepared| {
                let f = (1.0 - q.k1h).powi(5);
                (q.cos1 * inv_pi, q.cos1 * (f + r0 * (1.0 - f)) * q.inv_d, p.lookup(q.h).map(|v| cs * v))
            };
            let mut direct = 0.0;
            for c in 0..3 {
                let (num, den) = ps.iter().fold((0.0, 0.0), |(n, d), q| {
                    let (ld, mu, lo) = term(q);
                    (n + q.w * ld * (q.l[c] - mu * lo[c]), d + q.w * ld * ld)
                });
                let x = (num / den).clamp(0.0, 1.0);
                direct += ps.iter().map(|q| {
                    let (ld, mu, lo) = term(q);
                    q.w * (ld * x + mu * lo[c] - q.l[c]).powi(2)
                }).sum::<f64>();
            }
            let merged = sums.error(&p, cs, psi);
            assert!((merged - direct).abs() <= 1e-6 * direct, "ψ {psi}: {merged} against {direct}");
        }
    }

    #[test]
    fn a_sample_that_is_not_a_number_ends_the_fit_instead_of_hanging_it() {
        // Loaders reject NaN; should one reach the fit, no ridge makes its
        // normal equations definite, and the fit still returns.
        let settings = FitSettings::default();
        let mut ndf = ParabolicNdf::from_fn(settings.ndf_size, lobe);
        ndf.conserve_energy();
        let mut samples = bonn_samples(&DBrdf { c_d: [0.5; 3], c_s: 0.3, r0: 0.1 }, &ndf, settings.irradiance);
        samples[7].radiance[1] = f64::NAN;
        let fit = fit_texel(&samples, &settings);
        assert!((0.0..=1.0).contains(&fit.brdf.r0));
    }
}
