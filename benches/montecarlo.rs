//! Monte Carlo benchmarks (divan): odometry increments per second of the inner loop (single
//! thread) and the wall time of the whole Table-1 experiment (variant B, all cores via rayon).

use divan::counter::ItemsCount;
use divan::Bencher;
use odocal::design::{compile, drive_fast, monte_carlo, McConfig};
use odocal::model::execute::{Motion, NoiseConstants};
use odocal::model::path::polygon;
use odocal::model::{Direction, ErrorFactors, Geometry, WheelParams};
use rand::SeedableRng;

fn main() {
    divan::main();
}

/// One noisy 4 m CW calibration square (4 632 increments at 50 Hz) through the fast kernel.
#[divan::bench]
fn inner_loop_4m_square(bencher: Bencher) {
    let g = Geometry::PAPER;
    let belief = WheelParams::nominal(&g);
    let truth = WheelParams::from_factors(
        &g,
        ErrorFactors {
            e_b: 0.975,
            e_d: 0.992,
        },
    );
    let mut segs = Vec::new();
    compile(
        &polygon(4, 4.0, Direction::Cw, true),
        &belief,
        &truth,
        NoiseConstants::equal(1e-6),
        &Motion::default(),
        &mut segs,
    );
    let n: usize = segs.iter().map(|s| s.steps).sum();
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(1);
    bencher.counter(ItemsCount::new(n)).bench_local(|| {
        let mut steps = 0;
        divan::black_box(drive_fast(
            &segs,
            truth.wheelbase,
            true,
            &mut rng,
            &mut steps,
        ))
    });
}

/// The whole Table-1 experiment: 6 sides × 20 repetitions × (5 + 5) calibration squares,
/// heading method, noise-free 4 m evaluation, t-tests (all cores).
#[divan::bench(sample_count = 10)]
fn table1_experiment() -> usize {
    let r = monte_carlo(&McConfig::default()).unwrap();
    r.steps as usize
}

/// Table-1 with 200 repetitions (10×), all cores.
#[divan::bench(sample_count = 3)]
fn table1_200_reps() -> usize {
    let r = monte_carlo(&McConfig {
        reps: 200,
        ..McConfig::default()
    })
    .unwrap();
    r.steps as usize
}
