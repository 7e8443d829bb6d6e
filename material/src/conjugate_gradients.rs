//! Conjugate gradients for the symmetric positive definite systems of the
//! fits (the NDF's normal equations, the depth/normal fusion): solve
//! `mul(x) = rhs` from `start` (0 when none), stopping after `iterations`
//! or once the squared residual falls below `tolerance` × its start, or at
//! a direction of no curvature.

pub fn solve(mul: &dyn Fn(&[f64], &mut [f64]), rhs: &[f64], start: Option<&[f64]>, iterations: usize, tolerance: f64) -> Vec<f64> {
    let m = rhs.len();
    let mut x = start.map_or_else(|| vec![0.0; m], |s| s.to_vec());
    let mut ax = vec![0.0; m];
    mul(&x, &mut ax);
    let mut r: Vec<f64> = (0..m).map(|i| rhs[i] - ax[i]).collect();
    let mut d = r.clone();
    let mut rr: f64 = r.iter().map(|v| v * v).sum();
    let stop = tolerance * rr;
    let mut ad = vec![0.0; m];
    for _ in 0..iterations {
        if rr <= stop || rr == 0.0 {
            break;
        }
        mul(&d, &mut ad);
        let dad: f64 = d.iter().zip(&ad).map(|(a, b)| a * b).sum();
        if dad <= 0.0 {
            break;
        }
        let alpha = rr / dad;
        for i in 0..m {
            x[i] += alpha * d[i];
            r[i] -= alpha * ad[i];
        }
        let next: f64 = r.iter().map(|v| v * v).sum();
        let beta = next / rr;
        rr = next;
        for i in 0..m {
            d[i] = r[i] + beta * d[i];
        }
    }
    x
}
