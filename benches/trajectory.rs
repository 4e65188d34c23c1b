//! Trajectory-method benchmark (issue 11): 10 000 intervals (about 1.5 h of free driving,
//! simulated and cut as from a recording) calibrated by the full method (closed form,
//! Gauss–Newton, outlier rounds, covariance). Target: < 50 ms. Baseline measured in the same
//! run: one nalgebra SVD of the 20 000 × 5 stacked constraint matrix of the same intervals
//! (the size of the paper's linear step). Exits non-zero on a miss.
//!
//! ```sh
//! cargo bench --no-default-features --bench trajectory
//! ```

use nalgebra::DMatrix;
use odocal::estimate::trajectory::{calibrate, constraint_rows, solve_j21_j22, Options};
use odocal::signals::intervals::IntervalOptions;
use odocal::sim::free_drive::{simulate_free_drive, FreeDriveSpec};
use std::time::Instant;

fn best_of<T>(reps: usize, mut f: impl FnMut() -> T) -> (f64, T) {
    let mut best = f64::INFINITY;
    let mut out = None;
    for _ in 0..reps {
        let t = Instant::now();
        let v = f();
        best = best.min(t.elapsed().as_secs_f64());
        out = Some(v);
    }
    (best, out.unwrap())
}

fn main() {
    let spec = FreeDriveSpec {
        duration_s: 6400.0,
        ..FreeDriveSpec::default()
    };
    let d = simulate_free_drive(&spec);
    let mut iv = d.intervals(&IntervalOptions::default()).intervals;
    assert!(iv.len() >= 10_000, "only {} intervals", iv.len());
    iv.truncate(10_000);
    let (t_fit, fit) = best_of(7, || calibrate(&iv, &Options::default()).unwrap());
    let (j21, j22, _) = solve_j21_j22(&iv).unwrap();
    let (t_svd, sv) = best_of(7, || {
        let mut m = DMatrix::<f64>::zeros(2 * iv.len(), 5);
        for (k, i) in iv.iter().enumerate() {
            for (r, row) in constraint_rows(i, j21, j22).iter().enumerate() {
                for c in 0..5 {
                    m[(2 * k + r, c)] = row[c];
                }
            }
        }
        m.svd(false, false).singular_values.min()
    });
    let target = 0.050;
    println!(
        "trajectory: {} intervals calibrated in {:.2} ms (target {:.0} ms; {} used, {} rejected, {} rounds)",
        iv.len(),
        t_fit * 1e3,
        target * 1e3,
        fit.intervals_used,
        fit.intervals_rejected,
        fit.rounds
    );
    println!(
        "baseline: SVD of the {}×5 constraint matrix {:.2} ms (σ_min {:.2e}); ratio calibrate/SVD = {:.2}",
        2 * iv.len(),
        t_svd * 1e3,
        sv,
        t_fit / t_svd
    );
    if t_fit > target {
        eprintln!("MISS: {:.2} ms > {:.0} ms", t_fit * 1e3, target * 1e3);
        std::process::exit(1);
    }
}
