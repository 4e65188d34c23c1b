//! k estimators on simulated back-and-forth runs (Robot::drive with noise, seeded): coverage of
//! the stated 95 % intervals over 200 repetitions, and the identifiability verdicts.

use odocal::estimate::nonsys::{
    equal_k, estimate_k, heading_only_ks, ml, moments, moments_with_ci, reverse_protocol,
    KEstimate, ALL,
};
use odocal::estimate::uncertainty::Interval;
use odocal::model::covariance::{sensitivity, Cov3};
use odocal::model::execute::{Motion, NoiseConstants, Robot};
use odocal::model::path::{back_and_forth, commanded_end, commanded_totals};
use odocal::model::{Geometry, Pose2, Protocol, WheelParams};
use rand::SeedableRng;

mod common;

const L: f64 = 5.0;
const N: usize = 30;
/// Repetitions per interval: 200, where the two-sided check fails an 85 % interval with
/// probability 0.985 (tests/common).
const REPS: u64 = 200;

fn motion() -> Motion {
    Motion {
        rate_hz: 10.0,
        ..Motion::default()
    }
}

fn runs(protocol: Protocol, k: NoiseConstants, seed: u64) -> (Vec<[f64; 3]>, Cov3, Cov3) {
    let g = Geometry::PAPER;
    let belief = WheelParams::nominal(&g);
    let robot = Robot {
        belief,
        truth: belief,
        noise: k,
        motion: motion(),
    };
    let path = back_and_forth(L, protocol);
    let cmd = commanded_end(&path);
    let (_, phi) = commanded_totals(&path);
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed);
    let e = (0..N)
        .map(|_| {
            let p = robot.drive(&path, Pose2::ORIGIN, &mut rng, |_| {});
            [p.x - cmd.x, p.y - cmd.y, p.theta - phi]
        })
        .collect();
    let (a_r, a_l) = sensitivity(&path, &belief, &motion());
    (e, a_r, a_l)
}

/// Coverage and width of one kind of interval over the repetitions.
#[derive(Default)]
struct Tally {
    hits: u64,
    widths: Vec<f64>,
    errors: Vec<f64>,
}

impl Tally {
    fn add(&mut self, i: &Interval, truth: f64) {
        self.hits += i.contains(truth) as u64;
        self.widths.push(i.hi - i.lo);
        self.errors.push(i.estimate - truth);
    }

    /// Two-sided binomial coverage check and width bound; the failure message, if any.
    fn check(&self, name: &str) -> Option<String> {
        let n = self.widths.len() as u64;
        let r = common::width_ratio(name, &self.widths, &self.errors, 0.95);
        std::panic::catch_unwind(|| {
            common::assert_coverage(name, self.hits, n, 0.95);
            common::assert_width(name, r, common::WIDTH_RANGE);
        })
        .err()
        .map(|e| {
            e.downcast_ref::<String>()
                .cloned()
                .unwrap_or_else(|| format!("{name}: failed"))
        })
    }
}

/// Runs every check, then fails with all the failures.
fn check_all(checks: &[(&Tally, &str)]) {
    let failed: Vec<String> = checks.iter().filter_map(|(t, n)| t.check(n)).collect();
    assert!(failed.is_empty(), "{}", failed.join("\n"));
}

#[test]
fn heading_only_and_equal_k_cover_the_truth() {
    let k = 1e-6;
    let (mut hs, mut he) = (Tally::default(), Tally::default());
    for rep in 0..REPS {
        let (e, a_r, a_l) = runs(Protocol::TurnAround, NoiseConstants::equal(k), 100 + rep);
        hs.add(&heading_only_ks(&e, &a_r, &a_l, 0.95).unwrap(), 2.0 * k);
        he.add(&equal_k(&e, &ALL, &a_r, &a_l, 0.95).unwrap().k, k);
    }
    check_all(&[(&hs, "heading-only k_s"), (&he, "equal-k")]);
}

#[test]
fn reverse_protocol_separates_k_r_and_k_l() {
    let k = NoiseConstants {
        k_r: 1.69e-6,
        k_l: 0.845e-6,
    };
    let [mut hr, mut hl, mut mr, mut ml_l, mut mom_r, mut mom_l] =
        std::array::from_fn(|_| Tally::default());
    let mut mean_kr = 0.0;
    for rep in 0..REPS {
        let (e, a_r, a_l) = runs(Protocol::Reverse, k, 500 + rep);
        let r = reverse_protocol(&e, &a_r, &a_l, 0.95, 400, rep).unwrap();
        hr.add(&r.k_r, k.k_r);
        hl.add(&r.k_l, k.k_l);
        mean_kr += r.k_r.estimate / REPS as f64;
        let m = ml(&e, &ALL, &a_r, &a_l, 0.95).unwrap();
        mr.add(&m.k_r, k.k_r);
        ml_l.add(&m.k_l, k.k_l);
        let (mmr, mml) = moments_with_ci(&e, &ALL, &a_r, &a_l, 0.95, 300, rep).unwrap();
        mom_r.add(&mmr, k.k_r);
        mom_l.add(&mml, k.k_l);
    }
    check_all(&[(&mr, "ML k_r (profile)"), (&ml_l, "ML k_l (profile)")]);
    // The bootstrap intervals are documented as APPROXIMATE, covering 88-93 %: test that.
    for (t, name) in [
        (&hr, "reverse k_r (bootstrap)"),
        (&hl, "reverse k_l (bootstrap)"),
        (&mom_r, "moments k_r (bootstrap)"),
        (&mom_l, "moments k_l (bootstrap)"),
    ] {
        common::assert_claimed_coverage(name, t.hits, t.widths.len() as u64, (0.88, 0.93));
    }
    assert!((mean_kr / k.k_r - 1.0).abs() < 0.15, "mean k_r {mean_kr}");
}

#[test]
fn turn_protocol_is_not_separately_identifiable() {
    let (e, a_r, a_l) = runs(Protocol::TurnAround, NoiseConstants::equal(1e-6), 7);
    match estimate_k(&e, &a_r, &a_l, Protocol::TurnAround, 0.95, 1).unwrap() {
        KEstimate::NotSeparatelyIdentifiable { k, reason, .. } => {
            assert!(k.estimate > 3e-7 && k.estimate < 3e-6);
            assert!(reason.contains("not separately identifiable"));
        }
        other => panic!("expected NotSeparatelyIdentifiable, got {other:?}"),
    }
    let (e, a_r, a_l) = runs(Protocol::Reverse, NoiseConstants::equal(1e-6), 8);
    assert!(matches!(
        estimate_k(&e, &a_r, &a_l, Protocol::Reverse, 0.95, 1).unwrap(),
        KEstimate::Separate { .. }
    ));
}

#[test]
fn moments_are_exact_for_the_model_covariance_and_errors_are_explained() {
    // Errors whose sample covariance is exactly P(k): ±√(d)·columns of a square root of P.
    let b = 0.385;
    let k = NoiseConstants {
        k_r: 1.69e-6,
        k_l: 0.845e-6,
    };
    let (a_r, a_l) = (
        odocal::model::covariance::closed_form_back_and_forth(10.0, Protocol::Reverse, 1.0, 0.0, b),
        odocal::model::covariance::closed_form_back_and_forth(10.0, Protocol::Reverse, 0.0, 1.0, b),
    );
    let p = a_r * k.k_r + a_l * k.k_l;
    let l = p.cholesky().unwrap().l();
    // 6 points ±c·l_j have mean 0 and scatter 2c²·LLᵀ; with N − 1 = 5: c² = 5/2.
    let c = (2.5f64).sqrt();
    let mut e = Vec::new();
    for j in 0..3 {
        for s in [1.0, -1.0] {
            let v = l.column(j) * (s * c);
            e.push([v[0], v[1], v[2]]);
        }
    }
    let (kr, kl) = moments(&e, &ALL, &a_r, &a_l).unwrap();
    assert!(
        (kr - k.k_r).abs() < 1e-12 && (kl - k.k_l).abs() < 1e-12,
        "{kr} {kl}"
    );
    let m = ml(&e, &ALL, &a_r, &a_l, 0.95).unwrap();
    assert!(
        (m.k_r.estimate / k.k_r - 1.0).abs() < 1e-6 && (m.k_l.estimate / k.k_l - 1.0).abs() < 1e-6,
        "{m:?}"
    );
    let eq = equal_k(&e, &[2], &a_r, &a_l, 0.95).unwrap();
    assert!((eq.k.estimate - (k.k_r + k.k_l) / 2.0).abs() < 1e-15);
    assert!(equal_k(&e[..1], &ALL, &a_r, &a_l, 0.95).is_err());
    assert!(ml(&e, &[], &a_r, &a_l, 0.95).is_err());
}

#[test]
fn binomial_range_matches_hand_values() {
    // n = 40, p = 0.95, α = 0.01: P(X ≤ 33) = 0.0034, P(X ≤ 34) = 0.0139 → lo = 34;
    // P(X > 39) = 0.95^40 = 0.1285 → hi = 40.
    assert_eq!(common::binomial_range(40, 0.95, 0.01), (34, 40));
    // n = 200, p = 0.5, α = 0.05: the classic 100 ± 14 (P(X ≤ 85) = 0.0200, P(X ≤ 86) = 0.0280,
    // so lo = 86; symmetric hi = 114).
    assert_eq!(common::binomial_range(200, 0.5, 0.05), (86, 114));
    // n = 200, p = 0.95, α = 0.01 (exact sums of the pmf): P(X ≤ 180) = 0.00266,
    // P(X ≥ 198) = 0.00234, P(X ≥ 197) = 0.00905 → 181..=197; the check passes intervals of
    // coverage 0.85 with probability 0.01488, 0.90 with 0.4655, 0.99 with 0.3233.
    let r = common::binomial_range(200, 0.95, 0.01);
    assert_eq!(r, (181, 197));
    for (p, want) in [(0.85, 0.014880), (0.90, 0.465538), (0.99, 0.323321)] {
        let got = common::pass_probability(200, r, p);
        assert!(
            (got - want).abs() < 1e-5,
            "P(pass | {p}) = {got}, want {want}"
        );
    }
}

/// The coverage checks must be able to fail: a count far below nominal from too few
/// intervals (7 of 10, 12 of 16: what an 80 % interval gives), and a count above the range
/// (every interval covering: too wide). Refusing too small an n is what makes the first fail.
#[test]
fn coverage_checks_have_power() {
    let fails = |hits: u64, n: u64| {
        std::panic::catch_unwind(|| common::assert_coverage("probe", hits, n, 0.95)).is_err()
    };
    assert!(fails(7, 10), "7/10 accepted as 95 % coverage");
    assert!(fails(12, 16), "12/16 accepted as 95 % coverage");
    assert!(fails(10, 10), "10/10 accepted from 10 intervals");
    assert!(
        fails(200, 200),
        "200/200 accepted: over-coverage never fails"
    );
    assert!(fails(180, 200), "180/200 accepted");
    assert!(!fails(190, 200), "190/200 rejected");
}
