//! A normal distribution function tabulated on a parabolic map (Heidrich &
//! Seidel 1998; thesis ch. 6 §2): a unit half vector h with h_z ≥ 0 maps to
//! (s, t) = (h_x, h_y)/(1 + h_z) in the unit disk, and back by
//! h = (2s, 2t, 1 − s² − t²)/(1 + s² + t²). The table holds N × N texels
//! over [−1, 1]², texel (i, j) centred at s = (i + ½)·2/N − 1; texels whose
//! centre lies outside the disk hold nothing. A texel covers the solid
//! angle 4/(1 + s² + t²)² · (2/N)² steradians. Values are a probability
//! density over solid angle (1/sr), one per RGB channel.
//!
//! Energy conservation (thesis ch. 6 §4.2), per channel: no texel above
//! 1/(its solid angle), and Σ p·dω ≤ 1 over the hemisphere
//! ([`ParabolicNdf::conserve_energy`]). Empty texels are filled by
//! push-pull (Gortler et al. 1996, [`ParabolicNdf::push_pull`]).

#[derive(Debug, Clone, PartialEq)]
pub struct ParabolicNdf {
    pub size: usize,
    /// Row-major (j · size + i), RGB.
    pub values: Vec<[f64; 3]>,
}

/// (s, t) of a unit half vector in the upper hemisphere.
pub fn to_parabolic(h: [f64; 3]) -> (f64, f64) {
    let d = 1.0 + h[2].max(0.0);
    (h[0] / d, h[1] / d)
}

/// The unit vector at (s, t) (inside the unit disk).
pub fn from_parabolic(s: f64, t: f64) -> [f64; 3] {
    let r2 = s * s + t * t;
    [2.0 * s / (1.0 + r2), 2.0 * t / (1.0 + r2), (1.0 - r2) / (1.0 + r2)]
}

impl ParabolicNdf {
    pub fn zeros(size: usize) -> ParabolicNdf {
        ParabolicNdf { size, values: vec![[0.0; 3]; size * size] }
    }

    /// Tabulate `f(h)` at every texel centre inside the disk.
    pub fn from_fn(size: usize, f: impl Fn([f64; 3]) -> [f64; 3]) -> ParabolicNdf {
        let mut n = ParabolicNdf::zeros(size);
        for j in 0..size {
            for i in 0..size {
                if let Some(h) = n.texel_direction(i, j) {
                    n.values[j * size + i] = f(h);
                }
            }
        }
        n
    }

    /// Centre (s, t) of texel (i, j).
    pub fn texel_center(&self, i: usize, j: usize) -> (f64, f64) {
        let step = 2.0 / self.size as f64;
        ((i as f64 + 0.5) * step - 1.0, (j as f64 + 0.5) * step - 1.0)
    }

    /// The half vector at texel (i, j)'s centre; `None` outside the disk.
    pub fn texel_direction(&self, i: usize, j: usize) -> Option<[f64; 3]> {
        let (s, t) = self.texel_center(i, j);
        (s * s + t * t <= 1.0).then(|| from_parabolic(s, t))
    }

    /// Solid angle (sr) of texel (i, j); 0 outside the disk.
    pub fn texel_solid_angle(&self, i: usize, j: usize) -> f64 {
        let (s, t) = self.texel_center(i, j);
        let r2 = s * s + t * t;
        if r2 > 1.0 {
            return 0.0;
        }
        let step = 2.0 / self.size as f64;
        4.0 / (1.0 + r2).powi(2) * step * step
    }

    /// Whether texel (i, j)'s centre lies inside the disk (the texel holds
    /// a direction).
    /// In integers: the centre is ((2i + 1 − n)/n, (2j + 1 − n)/n), so
    /// inside is (2i + 1 − n)² + (2j + 1 − n)² ≤ n² (never equal: a sum of
    /// two odd squares is 2 mod 4, of two even ones 0 mod 4 against an odd
    /// n², so the test is exact).
    fn inside(&self, i: usize, j: usize) -> bool {
        let n = self.size as i64;
        let (a, b) = (2 * i as i64 + 1 - n, 2 * j as i64 + 1 - n);
        a * a + b * b <= n * n
    }

    /// The texel holding `h`.
    pub fn texel_of(&self, h: [f64; 3]) -> (usize, usize) {
        let (s, t) = to_parabolic(h);
        self.texel_at(s, t)
    }

    /// The texel holding parabolic coordinates (s, t).
    fn texel_at(&self, s: f64, t: f64) -> (usize, usize) {
        let n = self.size as f64;
        let c = |x: f64| (((x + 1.0) / 2.0 * n).floor().max(0.0) as usize).min(self.size - 1);
        (c(s), c(t))
    }

    /// The texels and weights (summing to 1) that [`ParabolicNdf::lookup`]
    /// blends for `h`: bilinear between texel centres, leaving out texels
    /// outside the disk (so the rim does not darken); the nearest texel
    /// when all four lie outside.
    pub fn bilinear(&self, h: [f64; 3]) -> ([usize; 4], [f64; 4]) {
        let (s, t) = to_parabolic(h);
        self.bilinear_at(s, t)
    }

    /// [`ParabolicNdf::bilinear`] at parabolic coordinates (s, t).
    fn bilinear_at(&self, s: f64, t: f64) -> ([usize; 4], [f64; 4]) {
        let n = self.size as f64;
        let (x, y) = (((s + 1.0) / 2.0 * n - 0.5).clamp(0.0, n - 1.0), ((t + 1.0) / 2.0 * n - 0.5).clamp(0.0, n - 1.0));
        // x, y ≥ 0: truncation is the floor (and no libm call).
        let (i0, j0) = (x as usize, y as usize);
        let (i1, j1) = ((i0 + 1).min(self.size - 1), (j0 + 1).min(self.size - 1));
        let (fx, fy) = (x - i0 as f64, y - j0 as f64);
        let corners = [(i0, j0, (1.0 - fx) * (1.0 - fy)), (i1, j0, fx * (1.0 - fy)), (i0, j1, (1.0 - fx) * fy), (i1, j1, fx * fy)];
        if corners.iter().all(|&(i, j, _)| self.inside(i, j)) {
            // The usual case: plain bilinear weights (their sum is 1).
            return (corners.map(|(i, j, _)| j * self.size + i), corners.map(|c| c.2));
        }
        let mut k = [0usize; 4];
        let mut w = [0.0; 4];
        let mut sum = 0.0;
        for (m, &(i, j, wt)) in corners.iter().enumerate() {
            k[m] = j * self.size + i;
            if self.inside(i, j) {
                w[m] = wt;
                sum += wt;
            }
        }
        if sum > 0.0 {
            (k, w.map(|x| x / sum))
        } else {
            let (i, j) = self.texel_at(s, t);
            ([j * self.size + i; 4], [1.0, 0.0, 0.0, 0.0])
        }
    }

    /// p at parabolic coordinates (s, t) (of a half vector h: (h_x, h_y) /
    /// (1 + h_z)), blended as [`ParabolicNdf::lookup`] blends.
    pub fn lookup_at(&self, s: f64, t: f64) -> [f64; 3] {
        let (k, w) = self.bilinear_at(s, t);
        let mut out = [0.0; 3];
        for m in 0..4 {
            for c in 0..3 {
                out[c] += w[m] * self.values[k[m]][c];
            }
        }
        out
    }

    /// p(h), blended as [`ParabolicNdf::bilinear`] says.
    pub fn lookup(&self, h: [f64; 3]) -> [f64; 3] {
        let (s, t) = to_parabolic(h);
        self.lookup_at(s, t)
    }

    /// Σ p·dω per channel.
    pub fn integral(&self) -> [f64; 3] {
        let mut sum = [0.0; 3];
        for j in 0..self.size {
            for i in 0..self.size {
                let w = self.texel_solid_angle(i, j);
                for c in 0..3 {
                    sum[c] += self.values[j * self.size + i][c] * w;
                }
            }
        }
        sum
    }

    /// The thesis' three constraints on the NDF's side: values in
    /// [0, 1/dω], and the integral at most 1 per channel (scaled down).
    pub fn conserve_energy(&mut self) {
        for j in 0..self.size {
            for i in 0..self.size {
                let w = self.texel_solid_angle(i, j);
                let v = &mut self.values[j * self.size + i];
                for c in v.iter_mut() {
                    *c = if w > 0.0 { c.clamp(0.0, 1.0 / w) } else { 0.0 };
                }
            }
        }
        let total = self.integral();
        for c in 0..3 {
            if total[c] > 1.0 {
                for v in self.values.iter_mut() {
                    v[c] /= total[c];
                }
            }
        }
    }

    /// Fill texels of weight 0 from coarser averages (push-pull): each
    /// level halves the grid, averaging by weight; going back down, an
    /// empty texel takes its parent's value. `weight[k]` is how much data
    /// texel k holds (0: none). Texels outside the disk stay 0.
    pub fn push_pull(&mut self, weight: &[f64]) {
        assert_eq!(weight.len(), self.values.len());
        // Texels outside the disk hold no data, whatever they are given.
        let weight: Vec<f64> = (0..weight.len()).map(|k| if self.texel_direction(k % self.size, k / self.size).is_some() { weight[k] } else { 0.0 }).collect();
        let mut levels: Vec<(usize, Vec<[f64; 3]>, Vec<f64>)> = vec![(self.size, self.values.clone(), weight)];
        while levels.last().unwrap().0 > 1 {
            let (n, v, w) = levels.last().unwrap();
            let m = n.div_ceil(2);
            let (mut cv, mut cw) = (vec![[0.0; 3]; m * m], vec![0.0; m * m]);
            for j in 0..*n {
                for i in 0..*n {
                    let k = j * n + i;
                    let p = (j / 2) * m + i / 2;
                    for c in 0..3 {
                        cv[p][c] += v[k][c] * w[k];
                    }
                    cw[p] += w[k];
                }
            }
            for p in 0..m * m {
                if cw[p] > 0.0 {
                    cv[p] = cv[p].map(|x| x / cw[p]);
                }
            }
            levels.push((m, cv, cw));
        }
        for l in (0..levels.len() - 1).rev() {
            let (upper, lower) = levels.split_at_mut(l + 1);
            let (n, v, w) = &mut upper[l];
            let (m, cv, cw) = &lower[0];
            let m = *m;
            for j in 0..*n {
                for i in 0..*n {
                    let k = j * *n + i;
                    if w[k] > 0.0 {
                        continue;
                    }
                    // Bilinear in the coarser level (filled already) at this
                    // texel's centre, over its texels that hold something.
                    let (x, y) = (((i as f64 + 0.5) / 2.0 - 0.5).clamp(0.0, (m - 1) as f64), ((j as f64 + 0.5) / 2.0 - 0.5).clamp(0.0, (m - 1) as f64));
                    // x, y ≥ 0: truncation is the floor (and no libm call).
                    let (i0, j0) = (x as usize, y as usize);
                    let (i1, j1) = ((i0 + 1).min(m - 1), (j0 + 1).min(m - 1));
                    let (fx, fy) = (x - i0 as f64, y - j0 as f64);
                    let (mut acc, mut sum) = ([0.0; 3], 0.0);
                    for (ci, cj, wt) in [(i0, j0, (1.0 - fx) * (1.0 - fy)), (i1, j0, fx * (1.0 - fy)), (i0, j1, (1.0 - fx) * fy), (i1, j1, fx * fy)] {
                        let c = cj * m + ci;
                        if cw[c] > 0.0 && wt > 0.0 {
                            for ch in 0..3 {
                                acc[ch] += wt * cv[c][ch];
                            }
                            sum += wt;
                        }
                    }
                    v[k] = if sum > 0.0 { acc.map(|a| a / sum) } else { cv[(j / 2) * m + i / 2] };
                    w[k] = 1e-300;
                }
            }
        }
        self.values = levels.swap_remove(0).1;
        for j in 0..self.size {
            for i in 0..self.size {
                if self.texel_direction(i, j).is_none() {
                    self.values[j * self.size + i] = [0.0; 3];
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_map_is_inverse_and_covers_the_hemisphere() {
        for &h in &[[0.0, 0.0, 1.0], [0.6, 0.0, 0.8], [0.0, -0.6, 0.8], [0.8, 0.6, 0.0]] {
            let (s, t) = to_parabolic(h);
            let back = from_parabolic(s, t);
            assert!((0..3).all(|k| (back[k] - h[k]).abs() < 1e-12), "{h:?} → {back:?}");
        }
        // The texels' solid angles add up to the hemisphere's 2π (within
        // the disk's pixelated rim).
        let n = ParabolicNdf::zeros(256);
        let total: f64 = (0..256).flat_map(|j| (0..256).map(move |i| (i, j))).map(|(i, j)| n.texel_solid_angle(i, j)).sum();
        assert!((total / (2.0 * std::f64::consts::PI) - 1.0).abs() < 0.01, "{total}");
    }

    #[test]
    fn a_uniform_density_integrates_to_one_and_lookups_interpolate() {
        let p = 1.0 / (2.0 * std::f64::consts::PI);
        let n = ParabolicNdf::from_fn(64, |_| [p; 3]);
        let i = n.integral();
        assert!((i[0] - 1.0).abs() < 0.02, "{i:?}");
        let v = n.lookup([0.3, 0.2, (1.0f64 - 0.13).sqrt()]);
        assert!((v[1] - p).abs() < 1e-12);
        // Energy: a density of twice that is scaled back to 1.
        let mut m = ParabolicNdf::from_fn(64, |_| [2.0 * p; 3]);
        m.conserve_energy();
        assert!((m.integral()[2] - 1.0).abs() < 1e-9);
    }

    #[test]
    fn push_pull_fills_holes_from_their_neighbourhood() {
        let f = |h: [f64; 3]| [h[2], 2.0 * h[2], 1.0];
        let full = ParabolicNdf::from_fn(16, f);
        let mut holes = full.clone();
        let mut w = vec![1.0; 256];
        for k in [5 * 16 + 5, 5 * 16 + 6, 8 * 16 + 8, 10 * 16 + 3] {
            holes.values[k] = [0.0; 3];
            w[k] = 0.0;
        }
        holes.push_pull(&w);
        for k in 0..256 {
            if w[k] == 0.0 {
                assert!((holes.values[k][1] - full.values[k][1]).abs() < 0.3, "texel {k}: {:?} against {:?}", holes.values[k], full.values[k]);
                assert!((holes.values[k][2] - 1.0).abs() < 1e-12);
            } else {
                assert_eq!(holes.values[k], full.values[k]);
            }
        }
    }
}
