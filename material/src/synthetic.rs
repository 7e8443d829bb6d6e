//! A g-BRDF with known parameters, from which `jnd gen btf` renders test
//! BTFs: rounded tiles of a glossy, anisotropic "lacquer" (tangent at
//! ±0.5 rad, alternating per tile) in a grid of grooves of a broad "felt",
//! 4 × 4 tiles over the sample; tile tops 2 texels above the grooves, so
//! the BTF has real parallax and self-shadowing. Diffuse colours carry a
//! wave and a per-texel grain (seeded), the rest is per material.

use jnd_storage::gbrdf_bundle::GBrdf;

use crate::parabolic_ndf::{to_parabolic, ParabolicNdf};

/// Tile height over the grooves, texels.
pub const RELIEF: f32 = 2.0;
/// NDF table size of the generated materials.
pub const NDF_SIZE: usize = 16;

/// An elliptical Gaussian lobe in the parabolic plane (σ_s, σ_t), tinted,
/// normalized to ∫p dω = 1 per channel's peak, on an `NDF_SIZE` table.
pub fn lobe(sigma_s: f64, sigma_t: f64, tint: [f64; 3]) -> ParabolicNdf {
    lobe_on(NDF_SIZE, sigma_s, sigma_t, tint)
}

/// [`lobe`] on a `size × size` table (a narrow lobe needs a fine one).
pub fn lobe_on(size: usize, sigma_s: f64, sigma_t: f64, tint: [f64; 3]) -> ParabolicNdf {
    let mut n = ParabolicNdf::from_fn(size, |h| {
        let (s, t) = to_parabolic(h);
        let g = (-(s * s) / (2.0 * sigma_s * sigma_s) - (t * t) / (2.0 * sigma_t * sigma_t)).exp();
        tint.map(|c| c * g)
    });
    let total = n.integral().into_iter().fold(0.0, f64::max);
    for v in n.values.iter_mut() {
        *v = v.map(|x| x / total);
    }
    n.conserve_energy();
    n
}

/// Which material texel (c, r) of a `w`×`h` sample holds (0 tile, 1
/// groove), its tile's parity, and its height 0…1.
fn layout(c: usize, r: usize, w: usize, h: usize) -> (usize, usize, f32) {
    let (pw, ph) = (w as f64 / 4.0, h as f64 / 4.0);
    let (x, y) = ((c as f64 + 0.5) / pw, (r as f64 + 0.5) / ph);
    let (fx, fy) = (x.fract(), y.fract());
    // Distance to the tile's border, in tile units; grooves are 0.25 wide.
    let edge = fx.min(1.0 - fx).min(fy.min(1.0 - fy));
    let parity = (x.floor() as usize + y.floor() as usize) % 2;
    if edge < 0.125 {
        (1, parity, 0.0)
    } else {
        // A rounded shoulder up to the flat top.
        let t = ((edge - 0.125) / 0.25).min(1.0);
        (0, parity, (t * t * (3.0 - 2.0 * t)) as f32)
    }
}

pub fn synthetic_gbrdf(width: u32, height: u32, seed: u64) -> GBrdf {
    let (w, h) = (width as usize, height as usize);
    let n = w * h;
    let phase = (seed % 1000) as f64 * 0.001 * std::f64::consts::TAU;
    let lacquer = lobe(0.2, 0.1, [1.0, 0.85, 0.7]);
    let felt = lobe(0.45, 0.38, [0.9, 0.95, 1.0]);
    let mut g = GBrdf {
        width,
        height,
        depth: vec![0.0; n],
        depth_range: [0.0, RELIEF],
        orientation: vec![0.0; n],
        diffuse: vec![[0.0; 3]; n],
        fresnel: vec![0.0; n],
        weights: vec![0.0; 2 * n],
        specular: vec![0.3, 0.08],
        names: vec!["lacquer".into(), "felt".into()],
        ndf_size: NDF_SIZE as u32,
        ndfs: [lacquer, felt].iter().map(|p| p.values.iter().map(|v| v.map(|x| x as f32)).collect()).collect(),
        // Known everywhere: it is the ground truth.
        ndf_measured_deg: 90.0,
        irradiance: 3.0,
        report: serde_json::json!({"generated": {"seed": seed}}),
    };
    for r in 0..h {
        for c in 0..w {
            let k = r * w + c;
            let (m, parity, d) = layout(c, r, w, h);
            // Texture: a smooth wave and per-texel grain (hashed, seeded).
            let wave = ((c as f64 / w as f64) * std::f64::consts::TAU + phase).sin() as f32;
            let mut x = (k as u64 ^ seed.wrapping_mul(0x9E37_79B9_7F4A_7C15)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            x ^= x >> 31;
            let grain = ((x >> 40) as f32 / (1u64 << 24) as f32) - 0.5;
            let s = 0.5 * wave + grain;
            g.depth[k] = d;
            g.weights[2 * k + m] = 1.0;
            if m == 0 {
                g.diffuse[k] = [0.45 + 0.1 * s, 0.12, 0.08];
                g.fresnel[k] = 0.06;
                g.orientation[k] = if parity == 0 { 0.5 } else { -0.5 };
            } else {
                g.diffuse[k] = [0.2, 0.25 + 0.05 * s, 0.5];
                g.fresnel[k] = 0.03;
                g.orientation[k] = 0.0;
            }
        }
    }
    g
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::directions::direction;
    use crate::render::Scene;

    #[test]
    fn the_synthetic_bundle_is_valid_and_has_both_materials() {
        let g = synthetic_gbrdf(32, 32, 7);
        g.validate().unwrap();
        let tiles = (0..g.texels()).filter(|&k| g.weights[2 * k] == 1.0).count();
        assert!(tiles > 400 && tiles < 1000, "{tiles} tile texels");
        assert!(g.depth.iter().any(|&d| d == 1.0) && g.depth.iter().any(|&d| d == 0.0));
    }

    #[test]
    fn a_flat_diffuse_sample_renders_lambert_and_relief_shadows_and_shifts() {
        // Flat, one diffuse material: L = c_d/π·cos θ_l·L_i everywhere.
        let mut g = synthetic_gbrdf(16, 16, 0);
        g.depth.iter_mut().for_each(|d| *d = 0.0);
        g.specular = vec![0.0, 0.0];
        let scene = Scene::new(&g);
        let k1 = direction(60.0, 30.0);
        let img = scene.render(k1, direction(30.0, 200.0));
        for k in 0..g.texels() {
            for c in 0..3 {
                let want = g.diffuse[k][c] as f64 / std::f64::consts::PI * 0.5 * 3.0;
                assert!((img[3 * k + c] as f64 - want).abs() < 1e-5, "texel {k}");
            }
        }
        // The relief: from straight above every texel shows itself...
        let g = synthetic_gbrdf(32, 32, 0);
        let scene = Scene::new(&g);
        let top = direction(0.0, 0.0);
        for (c, r) in [(3usize, 3usize), (4, 16), (20, 1)] {
            let (x, y) = scene.field.trace(c as f64 + 0.5, r as f64 + 0.5, top);
            assert!((x - c as f64 - 0.5).abs() < 1e-9 && (y - r as f64 - 0.5).abs() < 1e-9);
        }
        // ... a groove beside a tile is shadowed under a grazing light from
        // across the tile, lit from above ...
        let groove = (8usize, 12usize); // a vertical groove between tiles
        assert_eq!(g.weights[2 * (groove.1 * 32 + groove.0) + 1], 1.0, "a groove texel");
        let (gx, gy) = (groove.0 as f64 + 0.5, groove.1 as f64 + 0.5);
        assert!(scene.field.lit(gx, gy, top));
        assert!(!scene.field.lit(gx, gy, direction(75.0, 0.0)) && !scene.field.lit(gx, gy, direction(75.0, 180.0)), "the tiles on both sides shade the groove");
        assert!(scene.field.lit(gx, gy, direction(75.0, 90.0)), "along the groove the light gets in");
        // ... and a slanted view into the groove lands on the tile's wall:
        // parallax moves the seen point by up to the relief·tan θ.
        let (x, _) = scene.field.trace(gx, gy, direction(60.0, 0.0));
        assert!((x - gx).abs() > 0.05 && (x - gx).abs() <= RELIEF as f64 * 60f64.to_radians().tan() + 1e-6, "seen at {x}");
    }
}
