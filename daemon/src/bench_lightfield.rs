//! `jnd bench lightfield`: the light-field pack's run time against error
//! (issue goals: whole pack ≤ 2× the time to decode its inputs, peak RSS
//! ≤ 1 GiB for 253 × 1 MP, BC1 ≥ 34.8 dB on eigenimages at ≥ 100 Mpix/s per
//! core), printed as tables:
//!
//! 1. decode only (best of two), then the whole pack build per stage, with
//!    peak RSS;
//! 2. tone-mapped RMS (adaptive exposure + gamma 2.2) against terms k for
//!    log and linear PCA (unquantized, thesis figure 4.2), and the decoded
//!    pack's error and compression ratio against 48-bpp input;
//! 3. the Gram-matrix PCA against Lanczos bidiagonalization (time, and how
//!    far apart their components are);
//! 4. BC1 encoders side by side on the same quantized eigenimages, one
//!    thread each: PSNR against the 8-bit image and Mpix/s.
//!
//! Input: `--input DIR`, or a generated set (`--lights`, `--size`).

use std::path::Path;
use std::time::Instant;

use anyhow::Result;
use rayon::prelude::*;
use serde_json::{json, Value};

use jnd_storage::hdr_image::read_rgb;
use jnd_storage::lightfield_input::{scan_folder, LightImage};
use jnd_texture::field_matrix::FieldMatrix;
use jnd_texture::gram_pca::Pca;
use jnd_texture::pack::{build, probe_all, spread, BuildOptions, TermCount};
use jnd_texture::quantize::{quantize_rgb_padded, rgb_ranges};
use jnd_texture::rms_curve::tonemapped_rms_curve;
use jnd_texture::{bc1, Transform};

use crate::bench::{machine, BenchArgs};
use crate::rss::{peak_rss_bytes, reset_peak_rss};

const KS: [usize; 6] = [1, 2, 4, 8, 16, 32];

fn mib(b: u64) -> f64 {
    b as f64 / (1u64 << 20) as f64
}

pub fn run(a: &BenchArgs, work: &Path, budget: Option<u64>) -> Result<Value> {
    let input = match &a.input {
        Some(d) => d.clone(),
        None => {
            let d = work.join("field");
            let t = Instant::now();
            crate::cmd_lightfield::gen_reflectance_field(&d, a.lights, a.size, 1)?;
            eprintln!("bench: generated {} lights of {}×{} in {:.1} s", a.lights, a.size.0, a.size.1, t.elapsed().as_secs_f64());
            d
        }
    };
    let lights: Vec<LightImage> = scan_folder(&input)?;
    let images = probe_all(&lights)?;
    let (w, h) = (images[0].1.width as usize, images[0].1.height as usize);
    let n = lights.len();
    println!(
        "jnd bench lightfield — {} — {n} images of {w}×{h} — memory budget {}",
        machine(),
        budget.map_or("none".into(), |b| format!("{:.0} MiB", mib(b)))
    );

    // 1. Decode only, then the whole build.
    // Decode only, best of two (the first run also warms the page cache for the build).
    let mut decode_only = f64::INFINITY;
    for _ in 0..2 {
        let t = Instant::now();
        images.par_iter().try_for_each(|(p, _)| read_rgb(p).map(drop))?;
        decode_only = decode_only.min(t.elapsed().as_secs_f64());
    }
    let terms = a.terms.unwrap_or(16).min(n);
    let opts = BuildOptions { terms: TermCount::Fixed(terms), memory_budget: budget, ..BuildOptions::default() };
    reset_peak_rss();
    let base = jnd_storage::scratch::resident_bytes();
    let t = Instant::now();
    let out = work.join("bench.lightfield");
    let meta = build(&lights, &out, &opts, &|_, _, _| {})?;
    let total = t.elapsed().as_secs_f64();
    let peak = peak_rss_bytes();
    println!("\nstage                     seconds");
    println!("{:<24} {:>8.3}", "decode only (reference)", decode_only);
    for (stage, s) in &meta.seconds {
        println!("{stage:<24} {s:>8.3}");
    }
    println!("{:<24} {:>8.3}   = {:.2}× decode only; peak RSS {:.0} MiB (process before: {:.0} MiB)", "whole pack", total, total / decode_only, mib(peak), mib(base));
    let bytes: u64 = std::fs::read_dir(&out)?.filter_map(|e| e.ok()?.metadata().ok()).map(|m| m.len()).sum();
    let input_bytes = (n * w * h * 6) as u64;
    println!(
        "pack {terms} terms: {bytes} bytes, 1:{:.1} against 48-bpp input; decoded: log RMS {:.4}, tone-mapped RMS {:.2} (worst light {:.2}) levels; BC1 PSNR {:.2}–{:.2} dB",
        input_bytes as f64 / bytes as f64,
        meta.error.decoded_rms,
        meta.error.tonemapped_rms,
        meta.error.tonemapped_rms_max,
        meta.error.bc1_psnr.iter().cloned().fold(f64::INFINITY, f64::min),
        meta.error.bc1_psnr.iter().cloned().fold(0.0, f64::max)
    );

    // 2. RMS against k, log and linear, on the same lights.
    let ks: Vec<usize> = KS.iter().copied().filter(|&k| k <= n).collect();
    let sampled = spread(n, 16);
    let mut curves = Vec::new();
    let mut eig_rgba: Vec<(Vec<u8>, usize, usize)> = Vec::new();
    let mut solvers = Vec::new();
    for t in [Transform::Log { delta: jnd_texture::transform::DEFAULT_DELTA }, Transform::Linear] {
        let scratch = tempfile::Builder::new().prefix("field-").tempdir_in(work)?;
        let (m, _) = FieldMatrix::from_images(scratch.path(), &images, t, budget, &|_, _| {})?;
        let t0 = Instant::now();
        let pca = Pca::of(&m, budget);
        let gram_s = t0.elapsed().as_secs_f64();
        if solvers.is_empty() {
            // The same components by Lanczos (4k steps from the white image).
            let t0 = Instant::now();
            let lz = jnd_texture::lanczos::lanczos_pca(&m, 4 * terms);
            let lanczos_s = t0.elapsed().as_secs_f64();
            let sigma_err = (0..terms).map(|i| (pca.eigenvalues[i].sqrt() - lz.eigenvalues[i].sqrt()).abs()).fold(0.0, f64::max) / pca.eigenvalues[0].sqrt();
            let min_cos = (0..terms).map(|i| pca.vectors[i].iter().zip(&lz.vectors[i]).map(|(a, b)| a * b).sum::<f64>().abs()).fold(1.0, f64::min);
            solvers.push(json!({"solver": "gram", "seconds": gram_s, "log_rms": pca.rms(terms)}));
            solvers.push(json!({"solver": "lanczos", "steps": 4 * terms, "seconds": lanczos_s, "max_sigma_error_rel": sigma_err, "min_abs_cos": min_cos}));
        }
        let kmax = *ks.last().unwrap_or(&1);
        let e = pca.eigenimages(&m, kmax, scratch.path(), budget)?;
        curves.push((t.name(), tonemapped_rms_curve(&m, &pca, &e, t, &ks, &sampled)));
        if eig_rgba.is_empty() {
            for i in 0..kmax.min(4) {
                let img = &e[i * m.rows..(i + 1) * m.rows];
                eig_rgba.push(quantize_rgb_padded(img, w, h, &rgb_ranges(img)));
            }
        }
    }
    println!("\ntone-mapped RMS (8-bit levels, adaptive exposure + gamma 2.2) of the unquantized PCA, {} lights", sampled.len());
    print!("{:<8}", "k");
    for k in &ks {
        print!("{k:>9}");
    }
    println!();
    for (name, c) in &curves {
        print!("{name:<8}");
        for v in c {
            print!("{v:>9.2}");
        }
        println!();
    }

    if let [g, l] = solvers.as_slice() {
        println!("\nPCA solvers for {terms} terms (log field): Gram matrix {:.3} s; Lanczos, {} steps from the white image, {:.3} s, \
                  σ within {:.1e} of σ₁, weights |cos| ≥ {:.6}",
            g["seconds"].as_f64().unwrap_or(0.0), l["steps"], l["seconds"].as_f64().unwrap_or(0.0),
            l["max_sigma_error_rel"].as_f64().unwrap_or(0.0), l["min_abs_cos"].as_f64().unwrap_or(0.0));
        // The pack's own solver against the exact truncation it approximates.
        let exact = g["log_rms"].as_f64().unwrap_or(0.0);
        println!(
            "the pack's solver: {} ({} sketch columns), log RMS {:.5} against the exact truncation's {exact:.5} ({:+.3} %)",
            meta.error.pca_solver,
            meta.error.sketch_columns,
            meta.error.pca_rms,
            100.0 * (meta.error.pca_rms / exact - 1.0)
        );
    }

    // 3. BC1 encoders, one thread each, on the first eigenimages.
    println!("\nBC1 on {} eigenimages of {w}×{h} (8-bit quantized), one thread each", eig_rgba.len());
    println!("{:<28} {:>10} {:>10}", "encoder", "PSNR dB", "Mpix/s");
    let mut encoders = Vec::new();
    type Encoder = fn(&[u8], usize, usize) -> Vec<u8>;
    let list: [(&str, Encoder); 4] = [
        ("intel_tex_2 (jnd)", |rgba, w4, h4| {
            let s = intel_tex_2::RgbaSurface { width: w4 as u32, height: h4 as u32, stride: (w4 * 4) as u32, data: rgba };
            intel_tex_2::bc1::compress_blocks(&s)
        }),
        ("block_compression", |rgba, w4, h4| {
            let mut out = vec![0u8; w4 * h4 / 2];
            block_compression::encode::compress_rgba8(block_compression::CompressionVariant::BC1, rgba, &mut out, w4 as u32, h4 as u32, (w4 * 4) as u32);
            out
        }),
        ("texpresso range fit", |rgba, w4, h4| {
            let mut out = vec![0u8; w4 * h4 / 2];
            let p = texpresso::Params { algorithm: texpresso::Algorithm::RangeFit, weights: texpresso::COLOUR_WEIGHTS_UNIFORM, weigh_colour_by_alpha: false };
            texpresso::Format::Bc1.compress(rgba, w4, h4, p, &mut out);
            out
        }),
        ("texpresso cluster fit", |rgba, w4, h4| {
            let mut out = vec![0u8; w4 * h4 / 2];
            let p = texpresso::Params { algorithm: texpresso::Algorithm::ClusterFit, weights: texpresso::COLOUR_WEIGHTS_UNIFORM, weigh_colour_by_alpha: false };
            texpresso::Format::Bc1.compress(rgba, w4, h4, p, &mut out);
            out
        }),
    ];
    for (name, enc) in list {
        // The slow cluster fit runs on the first eigenimage only.
        let imgs = if name.contains("cluster") { &eig_rgba[..1] } else { &eig_rgba[..] };
        let (mut secs, mut psnr_sum, mut pixels) = (0f64, 0f64, 0usize);
        for (rgba, w4, h4) in imgs {
            let t = Instant::now();
            let blocks = enc(rgba, *w4, *h4);
            secs += t.elapsed().as_secs_f64();
            psnr_sum += bc1::psnr(&bc1::rgb_of_rgba(rgba, *w4, *w4, *h4), &bc1::decode(&blocks, *w4, *h4));
            pixels += w4 * h4;
        }
        let (psnr, mpix) = (psnr_sum / imgs.len() as f64, pixels as f64 / 1e6 / secs);
        println!("{name:<28} {psnr:>10.2} {mpix:>10.1}");
        encoders.push(json!({"encoder": name, "psnr_db": psnr, "mpix_per_s": mpix, "images": imgs.len()}));
    }
    Ok(json!({
        "machine": machine(),
        "images": n, "width": w, "height": h,
        "decode_only_seconds": decode_only,
        "pack_seconds": total,
        "stage_seconds": meta.seconds,
        "peak_rss_bytes": peak,
        "pack_bytes": bytes,
        "compression_ratio_48bpp": input_bytes as f64 / bytes as f64,
        "error": meta.error,
        "rms_curve": curves.iter().map(|(name, c)| json!({"transform": name, "k": ks, "tonemapped_rms": c})).collect::<Vec<_>>(),
        "bc1_encoders": encoders,
        "pca_solvers": solvers,
    }))
}
