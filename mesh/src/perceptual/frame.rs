//! The local frame of a vertex and what the perceptual test reads from it
//! (thesis ch. 10 §2.2–§2.3): normal, tangent, principal curvature
//! magnitudes and torsion, and the rotation between two frames as the
//! angles (α_t, α_b, α_n) about tangent, bitangent and normal.
//!
//! Curvature (interpretation): the normal curvature towards each ring
//! neighbour `q`, `κ_q = 2·n·(q − p)/|q − p|²` (the circle through p and q
//! tangent to the plane of n); the principal curvatures are the smallest
//! and largest of these, and the torsion rate — the thesis' κ_n, "the mean
//! absolute derivative of the torsion" — is taken as the largest geodesic
//! torsion `(κ_max − κ_min)/2`: the rate (radians per unit length) at which
//! the frame turns about the normal, which keeps `f_n = κ_n·ω_n` in cycles
//! per unit length as the other two frequencies (a derivative of torsion
//! would be per length²).
//!
//! Tangents (interpretation): without a material orientation map the
//! tangent is the projection of the global axis least aligned with the
//! normal, and a compared frame's tangent is the first's carried over
//! (projected onto its plane), so two frames differ by the smallest
//! rotation that takes one normal to the other (α_n = 0 unless a material
//! orientation turns it).
//!
//! Units: positions and curvatures in object units (κ per unit length),
//! angles in radians.

use crate::vec3::{cross, dot, norm, sub};

/// What the perceptual test needs of one vertex: 64 bytes, one cache line
/// (the tangent frame is derived from the normal, `reference_tangent`).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct Look {
    pub normal: [f64; 3],
    /// Smaller and larger principal curvature magnitudes, 1/unit.
    pub kappa_lo: f64,
    pub kappa_hi: f64,
    /// Torsion rate about the normal, radians per unit.
    pub torsion: f64,
    /// Linear RGB 0…1 (vertex colour times the material's base colour).
    pub colour: [f32; 3],
    /// The store's material index.
    pub material: u32,
}

impl Look {
    /// The look at a point of a triangle with barycentric weights `w` of
    /// its corners' looks: normal, curvatures and colour interpolated, the
    /// material of the heaviest corner.
    pub fn blend(corners: [&Look; 3], w: [f64; 3]) -> Look {
        let mix = |f: &dyn Fn(&Look) -> f64| w[0] * f(corners[0]) + w[1] * f(corners[1]) + w[2] * f(corners[2]);
        let heaviest = (0..3).max_by(|&a, &b| w[a].total_cmp(&w[b])).unwrap_or(0);
        Look {
            normal: normalize([0, 1, 2].map(|k| mix(&|l: &Look| l.normal[k]))),
            kappa_lo: mix(&|l| l.kappa_lo),
            kappa_hi: mix(&|l| l.kappa_hi),
            torsion: mix(&|l| l.torsion),
            colour: [0, 1, 2].map(|k| mix(&|l: &Look| l.colour[k] as f64) as f32),
            material: corners[heaviest].material,
        }
    }
}

pub fn normalize(a: [f64; 3]) -> [f64; 3] {
    let l = norm(a);
    if l > 0.0 {
        a.map(|x| x / l)
    } else {
        [0.0, 0.0, 1.0]
    }
}

/// The projection of the global axis least aligned with `n` onto its plane.
pub fn reference_tangent(n: [f64; 3]) -> [f64; 3] {
    let k = (0..3).min_by(|&a, &b| n[a].abs().total_cmp(&n[b].abs())).unwrap_or(0);
    let mut e = [0.0; 3];
    e[k] = 1.0;
    carry_tangent(e, n)
}

/// `t` projected onto the plane of `n`, unit length.
pub fn carry_tangent(t: [f64; 3], n: [f64; 3]) -> [f64; 3] {
    let d = dot(t, n);
    let p = [t[0] - d * n[0], t[1] - d * n[1], t[2] - d * n[2]];
    if norm(p) < 1e-9 {
        return reference_tangent_fallback(n);
    }
    normalize(p)
}

fn reference_tangent_fallback(n: [f64; 3]) -> [f64; 3] {
    normalize(cross(n, if n[0].abs() < 0.9 { [1.0, 0.0, 0.0] } else { [0.0, 1.0, 0.0] }))
}

/// Principal curvature magnitudes (lo, hi) and the torsion rate at `p`
/// with unit normal `n` from its ring neighbours (see the module header).
pub fn curvatures(p: [f64; 3], n: [f64; 3], ring: &[[f64; 3]]) -> (f64, f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for &q in ring {
        let e = sub(q, p);
        let l2 = dot(e, e);
        if l2 > 0.0 {
            let k = 2.0 * dot(n, e) / l2;
            lo = lo.min(k);
            hi = hi.max(k);
        }
    }
    if lo > hi {
        return (0.0, 0.0, 0.0);
    }
    let (a, b) = (lo.abs(), hi.abs());
    (a.min(b), a.max(b), (hi - lo) / 2.0)
}

/// Unit quaternion (w, x, y, z) of rotation matrix `r` (rows), Shepperd's method.
pub fn quaternion(r: [[f64; 3]; 3]) -> [f64; 4] {
    let tr = r[0][0] + r[1][1] + r[2][2];
    let q = if tr > 0.0 {
        let s = (tr + 1.0).sqrt() * 2.0;
        [0.25 * s, (r[2][1] - r[1][2]) / s, (r[0][2] - r[2][0]) / s, (r[1][0] - r[0][1]) / s]
    } else if r[0][0] > r[1][1] && r[0][0] > r[2][2] {
        let s = (1.0 + r[0][0] - r[1][1] - r[2][2]).sqrt() * 2.0;
        [(r[2][1] - r[1][2]) / s, 0.25 * s, (r[0][1] + r[1][0]) / s, (r[0][2] + r[2][0]) / s]
    } else if r[1][1] > r[2][2] {
        let s = (1.0 + r[1][1] - r[0][0] - r[2][2]).sqrt() * 2.0;
        [(r[0][2] - r[2][0]) / s, (r[0][1] + r[1][0]) / s, 0.25 * s, (r[1][2] + r[2][1]) / s]
    } else {
        let s = (1.0 + r[2][2] - r[0][0] - r[1][1]).sqrt() * 2.0;
        [(r[1][0] - r[0][1]) / s, (r[0][2] + r[2][0]) / s, (r[1][2] + r[2][1]) / s, 0.25 * s]
    };
    let l = q.iter().map(|x| x * x).sum::<f64>().sqrt();
    let q = q.map(|x| x / l);
    if q[0] < 0.0 { q.map(|x| -x) } else { q }
}

/// The thesis' rotation angles from a quaternion:
/// `α_{t/b/n} = q_{x/y/z}/|q_xyz| · 2·arcsin|q_xyz|`.
pub fn angles_of(q: [f64; 4]) -> [f64; 3] {
    let v = [q[1], q[2], q[3]];
    let s = norm(v);
    if s < 1e-15 {
        return [0.0; 3];
    }
    let angle = 2.0 * s.min(1.0).asin();
    v.map(|x| x / s * angle)
}

/// (α_t, α_b, α_n) of the rotation from frame `a` to frame `b`, in `a`'s
/// local coordinates (tangent, bitangent, normal).
pub fn rotation_angles(a_normal: [f64; 3], a_tangent: [f64; 3], b_normal: [f64; 3], b_tangent: [f64; 3]) -> [f64; 3] {
    let fa = [a_tangent, cross(a_normal, a_tangent), a_normal];
    let fb = [b_tangent, cross(b_normal, b_tangent), b_normal];
    // R_local = F_aᵀ·F_b with frames as columns: entry (i, j) = fa_i · fb_j.
    let r = [0, 1, 2].map(|i| [0, 1, 2].map(|j| dot(fa[i], fb[j])));
    angles_of(quaternion(r))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn curvature_of_a_sphere_is_one_over_its_radius() {
        let r = 2.0;
        let p = [0.0, 0.0, r];
        let ring: Vec<[f64; 3]> = (0..6)
            .map(|i| {
                let a = i as f64 * std::f64::consts::PI / 3.0;
                let t: f64 = 0.1;
                [r * t.sin() * a.cos(), r * t.sin() * a.sin(), r * t.cos()]
            })
            .collect();
        let (lo, hi, tors) = curvatures(p, [0.0, 0.0, 1.0], &ring);
        assert!((lo - 0.5).abs() < 1e-9 && (hi - 0.5).abs() < 1e-9 && tors.abs() < 1e-9, "{lo} {hi} {tors}");
        // A cylinder of radius 1 along x: 0 along its axis, 1 across.
        let ring = [[0.1, 0.0, 0.0], [-0.1, 0.0, 0.0], [0.0, 0.2f64.sin(), 0.2f64.cos() - 1.0], [0.0, -(0.2f64.sin()), 0.2f64.cos() - 1.0]];
        let (lo, hi, tors) = curvatures([0.0; 3], [0.0, 0.0, -1.0], &ring);
        assert!(lo.abs() < 1e-9 && (hi - 1.0).abs() < 1e-9 && (tors - 0.5).abs() < 1e-9, "{lo} {hi} {tors}");
    }

    #[test]
    fn rotation_angles_by_hand() {
        // A turn of 0.3 rad about the tangent: α = (0.3, 0, 0).
        let (c, s) = (0.3f64.cos(), 0.3f64.sin());
        let n2 = [0.0, -s, c];
        let a = rotation_angles([0.0, 0.0, 1.0], [1.0, 0.0, 0.0], n2, [1.0, 0.0, 0.0]);
        assert!((a[0] - 0.3).abs() < 1e-12 && a[1].abs() < 1e-12 && a[2].abs() < 1e-12, "{a:?}");
        // About the normal by 0.5 rad: α_n = 0.5.
        let a = rotation_angles([0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.5f64.cos(), 0.5f64.sin(), 0.0]);
        assert!((a[2] - 0.5).abs() < 1e-12 && a[0].abs() < 1e-12, "{a:?}");
        // The angles' length is the rotation angle; the order only flips signs.
        let n2 = normalize([0.2, 0.1, 1.0]);
        let t2 = carry_tangent([1.0, 0.0, 0.0], n2);
        let ab = rotation_angles([0.0, 0.0, 1.0], [1.0, 0.0, 0.0], n2, t2);
        let ba = rotation_angles(n2, t2, [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]);
        let angle = dot(n2, [0.0, 0.0, 1.0]).acos();
        assert!((norm(ab) - angle).abs() < 1e-3 && (norm(ab) - norm(ba)).abs() < 1e-12);
        assert!(ab[2].abs() < 0.02, "a carried tangent barely turns about the normal: {ab:?}");
    }
}
