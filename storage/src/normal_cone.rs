//! Cones of normals (Hoppe 1997 §4): an axis and a half-angle that bound
//! the unit normals of a set of triangles, so a viewer can tell that all of
//! them face away. In a `.jpm` a split's cone bounds the normals of the
//! triangles it changes (before and after it), a page's cone bounds its
//! splits' cones.
//!
//! Stored in 8 bytes: the axis in octahedral coordinates as two i16 snorm,
//! then the half-angle as f32 radians. Cones are made storable when they
//! are made ([`NormalCone::bounding`], [`NormalCone::union`]): the axis
//! snapped to that grid, the angle widened by the largest axis error of
//! the snapping ([`OCT_ERROR_RAD`]), so the cone still holds every normal
//! it was made from and reads back from its bytes exactly. A half-angle of
//! π or more holds every direction ([`NormalCone::ALL`]): never
//! back-facing.

/// A cone of directions: every unit normal `n` it bounds has
/// `angle(n, axis) ≤ half_angle`. Radians; `axis` is unit length.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NormalCone {
    pub axis: [f32; 3],
    pub half_angle: f32,
}

impl Default for NormalCone {
    fn default() -> Self {
        NormalCone::ALL
    }
}

/// Largest angle (radians) between a unit vector and its 16-bit octahedral
/// encoding decoded again (rounding to a 1/32767 grid in each octahedral
/// coordinate; the test checks it over a dense sample of the sphere).
pub const OCT_ERROR_RAD: f32 = 1e-3;

impl NormalCone {
    /// Every direction: a region that may face any way.
    pub const ALL: NormalCone = NormalCone { axis: [0.0, 0.0, 1.0], half_angle: std::f32::consts::PI };

    /// Whether the cone holds every direction.
    pub fn is_all(&self) -> bool {
        self.half_angle >= std::f32::consts::PI
    }

    /// The cone around the mean of `normals` (unit vectors, f64) that holds
    /// them all; [`NormalCone::ALL`] when there are none or they cancel.
    pub fn bounding(normals: &[[f64; 3]]) -> NormalCone {
        let mut s = [0f64; 3];
        for n in normals {
            for k in 0..3 {
                s[k] += n[k];
            }
        }
        let len = (s[0] * s[0] + s[1] * s[1] + s[2] * s[2]).sqrt();
        if normals.is_empty() || len < 1e-9 * normals.len() as f64 {
            return NormalCone::ALL;
        }
        let a = s.map(|c| c / len);
        // acos falls monotonically: the widest angle is that of the least cosine.
        let least = normals.iter().map(|n| (a[0] * n[0] + a[1] * n[1] + a[2] * n[2]).clamp(-1.0, 1.0)).fold(1.0f64, f64::min);
        NormalCone::snapped(a, least.acos())
    }

    /// The storable cone around `axis` (unit) of half-angle `angle`: the axis
    /// on the octahedral grid, the angle widened to cover the move and f32
    /// rounding.
    fn snapped(axis: [f64; 3], angle: f64) -> NormalCone {
        let (u, v) = oct_encode(axis.map(|c| c as f32));
        let half_angle = (angle as f32 + OCT_ERROR_RAD + 1e-5).min(std::f32::consts::PI);
        NormalCone { axis: oct_decode(u, v), half_angle }
    }

    /// The cone around the mean axis of `cones` that holds all of them.
    pub fn union(cones: impl IntoIterator<Item = NormalCone> + Clone) -> NormalCone {
        let mut s = [0f64; 3];
        let mut n = 0usize;
        for c in cones.clone() {
            if c.is_all() {
                return NormalCone::ALL;
            }
            for k in 0..3 {
                s[k] += c.axis[k] as f64;
            }
            n += 1;
        }
        let len = (s[0] * s[0] + s[1] * s[1] + s[2] * s[2]).sqrt();
        if n == 0 || len < 1e-9 * n as f64 {
            return NormalCone::ALL;
        }
        let a = s.map(|c| c / len);
        let mut widest = 0f64;
        for c in cones {
            let d = (0..3).map(|k| a[k] * c.axis[k] as f64).sum::<f64>().clamp(-1.0, 1.0);
            widest = widest.max(d.acos() + c.half_angle as f64);
        }
        NormalCone::snapped(a, widest)
    }

    /// The 8 stored bytes; a cone made by this module reads back exactly.
    pub fn to_bytes(&self) -> [u8; 8] {
        let (u, v) = oct_encode(self.axis);
        let angle = self.half_angle.min(std::f32::consts::PI);
        let mut b = [0u8; 8];
        b[0..2].copy_from_slice(&u.to_le_bytes());
        b[2..4].copy_from_slice(&v.to_le_bytes());
        b[4..8].copy_from_slice(&angle.to_le_bytes());
        b
    }

    /// Decoded from [`NormalCone::to_bytes`]; `None` for a NaN or negative
    /// angle (a corrupt record).
    pub fn from_bytes(b: &[u8]) -> Option<NormalCone> {
        let u = i16::from_le_bytes([b[0], b[1]]);
        let v = i16::from_le_bytes([b[2], b[3]]);
        let half_angle = f32::from_le_bytes([b[4], b[5], b[6], b[7]]);
        if !(half_angle >= 0.0) {
            return None;
        }
        Some(NormalCone { axis: oct_decode(u, v), half_angle: half_angle.min(std::f32::consts::PI) })
    }
}

fn snorm(x: f32) -> i16 {
    (x.clamp(-1.0, 1.0) * 32767.0).round() as i16
}

/// Octahedral map of a unit vector to two snorm16 coordinates.
fn oct_encode(n: [f32; 3]) -> (i16, i16) {
    let l1 = n[0].abs() + n[1].abs() + n[2].abs();
    if !(l1 > 0.0) {
        return (0, snorm(1.0).max(0));
    }
    let (mut x, mut y) = (n[0] / l1, n[1] / l1);
    if n[2] < 0.0 {
        let (ox, oy) = (x, y);
        x = (1.0 - oy.abs()) * if ox >= 0.0 { 1.0 } else { -1.0 };
        y = (1.0 - ox.abs()) * if oy >= 0.0 { 1.0 } else { -1.0 };
    }
    (snorm(x), snorm(y))
}

fn oct_decode(u: i16, v: i16) -> [f32; 3] {
    let (x, y) = ((u as f32 / 32767.0).clamp(-1.0, 1.0), (v as f32 / 32767.0).clamp(-1.0, 1.0));
    let z = 1.0 - x.abs() - y.abs();
    let (x, y) = if z < 0.0 { ((1.0 - y.abs()) * if x >= 0.0 { 1.0 } else { -1.0 }, (1.0 - x.abs()) * if y >= 0.0 { 1.0 } else { -1.0 }) } else { (x, y) };
    let l = (x * x + y * y + z * z).sqrt();
    [x / l, y / l, z / l]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn angle(a: [f32; 3], b: [f32; 3]) -> f32 {
        (a[0] * b[0] + a[1] * b[1] + a[2] * b[2]).clamp(-1.0, 1.0).acos()
    }

    #[test]
    fn octahedral_axis_error_stays_under_the_stated_bound() {
        let mut worst = 0f32;
        let n = 200;
        for i in 0..n {
            for j in 0..2 * n {
                let th = std::f32::consts::PI * (i as f32 + 0.5) / n as f32;
                let ph = std::f32::consts::PI * j as f32 / n as f32;
                let d = [th.sin() * ph.cos(), th.sin() * ph.sin(), th.cos()];
                let (u, v) = oct_encode(d);
                worst = worst.max(angle(d, oct_decode(u, v)));
            }
        }
        assert!(worst < OCT_ERROR_RAD, "worst {worst}");
        // Snapped axes encode to themselves, so stored cones read back exactly.
        for u in (-32767i16..=32767).step_by(97) {
            for v in (-32767i16..=32767).step_by(89) {
                let a = oct_decode(u, v);
                assert_eq!(oct_decode(oct_encode(a).0, oct_encode(a).1), a, "({u}, {v})");
            }
        }
    }

    #[test]
    fn stored_cones_still_hold_their_normals() {
        let normals: Vec<[f64; 3]> = (0..9).map(|i| {
            let a = 0.1 * i as f64;
            let v = [a.sin() * 0.3, 0.2 - 0.05 * i as f64, -1.0];
            let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            v.map(|c| c / l)
        }).collect();
        let c = NormalCone::bounding(&normals);
        let d = NormalCone::from_bytes(&c.to_bytes()).unwrap();
        assert_eq!(c, d, "reads back exactly");
        for n in &normals {
            let n = n.map(|x| x as f32);
            assert!(angle(n, c.axis) <= c.half_angle && angle(n, d.axis) <= d.half_angle);
        }
        assert!(d.half_angle < 0.6, "{d:?}");
        let u = NormalCone::union([c, NormalCone { axis: [1.0, 0.0, 0.0], half_angle: 0.1 }]);
        for n in &normals {
            assert!(angle(n.map(|x| x as f32), u.axis) <= u.half_angle);
        }
        assert!(angle([1.0, 0.0, 0.0], u.axis) <= u.half_angle);
        assert!(NormalCone::bounding(&[[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]]).is_all());
        assert!(NormalCone::from_bytes(&NormalCone::ALL.to_bytes()).unwrap().is_all());
        let mut bad = c.to_bytes();
        bad[4..8].copy_from_slice(&f32::NAN.to_le_bytes());
        assert!(NormalCone::from_bytes(&bad).is_none());
    }
}
