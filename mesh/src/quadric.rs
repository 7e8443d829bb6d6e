//! Error quadrics for edge collapse (Garland & Heckbert, "Surface
//! Simplification Using Quadric Error Metrics", 1997), with boundary
//! constraint planes (ibid. §6.2) and the fallback placement of Hoppe's
//! "New Quadric Metric for Simplifying Meshes with Appearance Attributes"
//! (1999) when the optimal point is ill-determined.
//!
//! A quadric stores `Σ wᵢ (nᵢ·p + dᵢ)²` as the symmetric 4×4 matrix
//! `Σ wᵢ [n d]ᵀ[n d]` (10 coefficients, f64). Units: the error of a point is
//! a weighted squared distance in the units of the positions it was built
//! from; callers first map positions into the unit cube with
//! [`Normalizer`], so epsilons are scale-free and meshes offset by 1e7 or
//! scaled by 1e-6 behave like any other.
//!
//! Face planes are weighted by triangle area; a boundary edge adds a plane
//! through the edge, perpendicular to its face, weighted by
//! `BOUNDARY_WEIGHT × |edge|²`, so collapses keep boundaries in place.

use crate::vec3::{cross, dot, norm, sub};

/// Weight of boundary constraint planes relative to face planes: a plane
/// weighs `|edge|²`, about 2.3 equilateral triangles' area. At 100, the
/// weight before, boundaries kept so many vertices that the interior paid
/// (`jnd bench simplify --sizes 100000`, RMS % of the diagonal, 100 → 1:
/// wuson at 10 % 0.570 → 0.438 (meshopt 0.497), bunny10k_textured at 2 %
/// 0.929 → 0.663, two-cylinder-engine at 10 % 0.264 → 0.234; 10, 3 and 2
/// lay between, not monotonically; docs/simplification.md).
pub const BOUNDARY_WEIGHT: f64 = 1.0;

/// Maps positions into the unit cube: `q = (p − center) · scale`, in f64.
#[derive(Debug, Clone, Copy)]
pub struct Normalizer {
    pub center: [f64; 3],
    /// 1 / (largest bounding-box extent); 1 for a single point.
    pub scale: f64,
}

impl Normalizer {
    pub fn new(bbox: [[f32; 3]; 2]) -> Normalizer {
        let c = |k: usize| (bbox[0][k] as f64 + bbox[1][k] as f64) / 2.0;
        let extent = (0..3).map(|k| bbox[1][k] as f64 - bbox[0][k] as f64).fold(0.0, f64::max);
        Normalizer { center: [c(0), c(1), c(2)], scale: if extent > 0.0 { 1.0 / extent } else { 1.0 } }
    }
    pub fn to_unit(&self, p: [f32; 3]) -> [f64; 3] {
        [0, 1, 2].map(|k| (p[k] as f64 - self.center[k]) * self.scale)
    }
    pub fn from_unit(&self, q: [f64; 3]) -> [f32; 3] {
        [0, 1, 2].map(|k| (q[k] / self.scale + self.center[k]) as f32)
    }
}

#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct Quadric {
    // Upper triangle of the symmetric matrix, row by row.
    a: [f64; 10],
    /// Face area the quadric stands for (boundary constraint planes add
    /// none): `error / weight` is a mean squared distance to the faces.
    w: f64,
}

impl Quadric {
    /// `w (n·p + d)²` for a unit normal `n`.
    pub fn plane(n: [f64; 3], d: f64, w: f64) -> Quadric {
        let [x, y, z] = n;
        Quadric { a: [x * x, x * y, x * z, x * d, y * y, y * z, y * d, z * z, z * d, d * d].map(|v| v * w), w }
    }

    /// The area-weighted plane of triangle `p` (zero for a degenerate one).
    pub fn triangle(p: [[f64; 3]; 3]) -> Quadric {
        let c = cross(sub(p[1], p[0]), sub(p[2], p[0]));
        let len = norm(c);
        if len <= 0.0 || !len.is_finite() {
            return Quadric::default();
        }
        let n = c.map(|v| v / len);
        Quadric::plane(n, -dot(n, p[0]), len / 2.0)
    }

    /// The constraint plane of boundary edge `a → b` of a triangle with
    /// (unnormalized) normal `face_normal`, weighted `BOUNDARY_WEIGHT ×
    /// |edge|²`. In a vertex quadric it counts no weight (a constraint, not
    /// surface: the mean error stays a distance over the faces' area);
    /// summed on its own, `error / weight` is the mean squared distance to
    /// the constraint planes, the in-plane deviation of the boundary.
    pub fn boundary_line(a: [f64; 3], b: [f64; 3], face_normal: [f64; 3]) -> Quadric {
        let e = sub(b, a);
        let m = cross(e, face_normal);
        let len = norm(m);
        if len <= 0.0 || !len.is_finite() {
            return Quadric::default();
        }
        let m = m.map(|v| v / len);
        Quadric::plane(m, -dot(m, a), BOUNDARY_WEIGHT * dot(e, e))
    }

    /// The face area the quadric stands for.
    pub fn w(&self) -> f64 {
        self.w
    }

    /// Set the face area the quadric stands for.
    pub fn set_weight(&mut self, w: f64) {
        self.w = w;
    }

    pub fn add(&mut self, o: &Quadric) {
        for k in 0..10 {
            self.a[k] += o.a[k];
        }
        self.w += o.w;
    }

    /// `error(p) / weight`: the mean squared distance from `p` to the
    /// faces' planes, constraints included (0 for an empty quadric).
    pub fn mean_error(&self, p: [f64; 3]) -> f64 {
        if self.w > 0.0 { self.error(p) / self.w } else { 0.0 }
    }

    pub fn sum(&self, o: &Quadric) -> Quadric {
        let mut q = *self;
        q.add(o);
        q
    }

    /// `pᵀ Q p` with `p = [x y z 1]`; never negative (rounding clamped).
    pub fn error(&self, p: [f64; 3]) -> f64 {
        let a = &self.a;
        let [x, y, z] = p;
        let e = a[0] * x * x + 2.0 * a[1] * x * y + 2.0 * a[2] * x * z + 2.0 * a[3] * x
            + a[4] * y * y + 2.0 * a[5] * y * z + 2.0 * a[6] * y
            + a[7] * z * z + 2.0 * a[8] * z
            + a[9];
        e.max(0.0)
    }

    /// The point minimizing the error, if the 3×3 system is well
    /// conditioned: its determinant must exceed `1e-9 ×` the cube of the
    /// matrix's largest diagonal entry (the epsilon scales with the quadric).
    pub fn optimum(&self) -> Option<[f64; 3]> {
        let a = &self.a;
        let m = [[a[0], a[1], a[2]], [a[1], a[4], a[5]], [a[2], a[5], a[7]]];
        let rhs = [-a[3], -a[6], -a[8]];
        let det = m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
        let scale = a[0].max(a[4]).max(a[7]);
        if !(scale > 0.0) || det.abs() <= 1e-9 * scale * scale * scale || !det.is_finite() {
            return None;
        }
        // Cramer's rule on a well-conditioned 3×3.
        let col = |c: usize| {
            let mut mc = m;
            for r in 0..3 {
                mc[r][c] = rhs[r];
            }
            mc[0][0] * (mc[1][1] * mc[2][2] - mc[1][2] * mc[2][1]) - mc[0][1] * (mc[1][0] * mc[2][2] - mc[1][2] * mc[2][0])
                + mc[0][2] * (mc[1][0] * mc[2][1] - mc[1][1] * mc[2][0])
        };
        let x = [col(0) / det, col(1) / det, col(2) / det];
        x.iter().all(|v| v.is_finite()).then_some(x)
    }

    /// Where to put the vertex that replaces edge `a`–`b`: the optimum when
    /// it exists and lies within the edge's neighbourhood (no further than
    /// `|b − a|` from the midpoint), else the best of `a`, `b` and the
    /// midpoint. Returns the point and its error.
    pub fn placement(&self, a: [f64; 3], b: [f64; 3]) -> ([f64; 3], f64) {
        let mid = [0, 1, 2].map(|k| (a[k] + b[k]) / 2.0);
        if let Some(p) = self.optimum() {
            if norm(sub(p, mid)) <= norm(sub(b, a)) {
                return (p, self.error(p));
            }
        }
        [a, b, mid]
            .into_iter()
            .map(|p| (p, self.error(p)))
            .fold(None, |best: Option<([f64; 3], f64)>, c| match best {
                Some(b) if b.1 <= c.1 => Some(b),
                _ => Some(c),
            })
            .expect("three candidates")
    }
}

/// Per-vertex quadrics of a triangle mesh in unit-cube coordinates, added
/// into `q` (one per vertex): every face plane to its three corners, and
/// for each edge `is_boundary(a, b)` names (an edge used by exactly one
/// triangle) a constraint plane to both ends, which `on_line` also gets
/// with its weight ([`Quadric::boundary_line`]) for each end. Memory:
/// nothing beyond `q`.
pub fn vertex_quadrics(q: &mut [Quadric], positions: &[[f32; 3]], triangles: &[[u32; 3]], norm: &Normalizer, is_boundary: impl Fn(u32, u32) -> bool, mut on_line: impl FnMut(u32, &Quadric)) {
    let p = |v: u32| norm.to_unit(positions[v as usize]);
    for t in triangles {
        let tri = [p(t[0]), p(t[1]), p(t[2])];
        let f = Quadric::triangle(tri);
        for &v in t {
            q[v as usize].add(&f);
        }
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            if is_boundary(a, b) {
                let n = cross(sub(tri[1], tri[0]), sub(tri[2], tri[0]));
                let line = Quadric::boundary_line(tri[k], tri[(k + 1) % 3], n);
                let c = Quadric { w: 0.0, ..line }; // a constraint: no area
                q[a as usize].add(&c);
                q[b as usize].add(&c);
                on_line(a, &line);
                on_line(b, &line);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plane_error_is_weighted_squared_distance() {
        let q = Quadric::plane([0.0, 0.0, 1.0], -2.0, 3.0); // z = 2
        assert!(q.error([5.0, -7.0, 2.0]) < 1e-12);
        assert!((q.error([0.0, 0.0, 5.0]) - 27.0).abs() < 1e-9);
    }

    #[test]
    fn corner_of_three_planes_is_the_optimum() {
        let mut q = Quadric::plane([1.0, 0.0, 0.0], -1.0, 1.0);
        q.add(&Quadric::plane([0.0, 1.0, 0.0], -2.0, 1.0));
        q.add(&Quadric::plane([0.0, 0.0, 1.0], -3.0, 1.0));
        let p = q.optimum().unwrap();
        assert!(p.iter().zip([1.0, 2.0, 3.0]).all(|(a, b)| (a - b).abs() < 1e-9), "{p:?}");
        let (pl, e) = q.placement([0.5, 2.0, 3.0], [1.5, 2.0, 3.0]);
        assert!(e < 1e-12 && (pl[0] - 1.0).abs() < 1e-9);
    }

    #[test]
    fn flat_regions_fall_back_to_endpoints_or_midpoint() {
        // Two coplanar triangles: the system is singular, every point on the
        // plane has zero error; placement must not invent an off-edge point.
        let t1 = Quadric::triangle([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]);
        let t2 = Quadric::triangle([[1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]]);
        let q = t1.sum(&t2);
        assert!(q.optimum().is_none());
        let (p, e) = q.placement([1.0, 0.0, 0.0], [0.0, 1.0, 0.0]);
        assert!(e < 1e-12);
        assert!(p == [1.0, 0.0, 0.0] || p == [0.0, 1.0, 0.0] || p == [0.5, 0.5, 0.0]);
    }

    #[test]
    fn boundary_planes_hold_the_border_in_place() {
        // A square of two triangles: every edge but the diagonal is boundary.
        let pos = [[0.0f32, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]];
        let tris = [[0u32, 1, 2], [0, 2, 3]];
        let n = Normalizer::new([[0.0; 3], [1.0, 1.0, 0.0]]);
        let mut q = vec![Quadric::default(); 4];
        let mut lines = vec![Quadric::default(); 4];
        vertex_quadrics(&mut q, &pos, &tris, &n, |a, b| a.min(b) != 0 || a.max(b) != 2, |v, l| lines[v as usize].add(l));
        // Moving corner 0 along the boundary edge 0-1 costs (other boundary
        // edge 0-3 holds it); moving it in the plane but off both edges costs more.
        let c0 = n.to_unit(pos[0]);
        assert!(q[0].error(c0) < 1e-12);
        let along = q[0].error([c0[0] + 0.1, c0[1], c0[2]]);
        let inside = q[0].error([c0[0] + 0.1, c0[1] + 0.1, c0[2]]);
        assert!(along > 0.0 && inside > along);
        // The lines alone: in the plane, the whole error is theirs, and over
        // their weight it is the mean squared distance to the two boundary
        // lines (0.1 from x = 0, 0 from y = 0), whatever BOUNDARY_WEIGHT is.
        let p = [c0[0] + 0.1, c0[1], c0[2]];
        assert!((lines[0].error(p) - along).abs() < 1e-12);
        assert!((lines[0].error(p) / lines[0].w() - 0.01 / 2.0).abs() < 1e-12, "{}", lines[0].error(p) / lines[0].w());
        assert_eq!(lines[0].w(), 2.0 * BOUNDARY_WEIGHT);
        assert_eq!(q[0].w(), 1.0, "constraints add no area to the vertex quadric");
    }

    #[test]
    fn normalizer_round_trips_huge_offsets() {
        let bbox = [[1e7f32, 1e7, 1e7], [1e7 + 1.0, 1e7 + 2.0, 1e7 + 0.5]];
        let n = Normalizer::new(bbox);
        let p = [1e7f32 + 0.5, 1e7 + 1.0, 1e7 + 0.25];
        let u = n.to_unit(p);
        assert!(u.iter().all(|c| c.abs() <= 0.5 + 1e-9));
        assert_eq!(n.from_unit(u), p);
    }
}
