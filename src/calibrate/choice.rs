//! Which method's estimate becomes the parameters (`parameters` in the JSON, the text
//! report's last section, the `--ros2-control` file, the fleet row's `parameters_method`).
//!
//! The rule (README "Which method writes the parameters"): a method is **usable** when it
//! estimated E_b and E_d, both with finite 95 % intervals, and no error-severity diagnosis
//! is against it ([`against`]). The parameters come from the first usable method in the
//! **evidence order** heading > UMBmark > trajectory > gyro, unless `--method` (the Python
//! `method=`) forces one. The order ranks what each method's interval contains, not its
//! width: the heading method and UMBmark measure the pose at stops against ground truth (the
//! heading method with the efficient estimator and the coverage docs/coverage.md measures),
//! the trajectory method needs a moving reference's synchronisation and gives absolute radii,
//! and the gyro method sees E_b/E_s with the gyro's scale-factor error entering E_b one to one
//! and outside its interval unless ground truth measured it. A narrowest-interval rule would
//! prefer the method whose interval leaves the most out.

use super::pipeline::{Calibration, Method};
use crate::diagnosis::{Code, Diagnosis, Severity};
use serde::Serialize;

/// The evidence order of the automatic choice, best first.
pub const EVIDENCE_ORDER: [Method; 4] = [
    Method::Heading,
    Method::Umbmark,
    Method::Trajectory,
    Method::Gyro,
];

/// How the method was chosen.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Selection {
    /// By the rule: the first usable method in [`EVIDENCE_ORDER`].
    Automatic,
    /// By `--method` (Python `method=`): that method's estimate whenever it has one.
    Forced,
}

/// One method as the rule saw it.
#[derive(Clone, Debug, Serialize)]
pub struct Candidate {
    pub method: Method,
    pub usable: bool,
    /// Why it is usable or not, in words (the diagnoses' messages with their codes).
    pub reason: String,
    /// The codes of the diagnoses behind `reason`.
    pub codes: Vec<Code>,
}

impl Candidate {
    /// `reason` without the messages: the verdict and the codes.
    fn short(&self) -> String {
        let verdict = self.reason.split(':').next().unwrap_or_default();
        if self.codes.is_empty() {
            return verdict.to_string();
        }
        let codes: Vec<&str> = self.codes.iter().map(|c| c.as_str()).collect();
        format!("{verdict} [{}]", codes.join(", "))
    }
}

/// The method the parameters come from, and why.
#[derive(Clone, Debug, Serialize)]
pub struct Choice {
    pub selection: Selection,
    /// None: no method can give parameters (the reasons are in `methods` and `why`).
    pub method: Option<Method>,
    /// One sentence: which method and why, or why none.
    pub why: String,
    /// Every method in evidence order.
    pub methods: Vec<Candidate>,
}

/// The methods an error-severity diagnosis with `code` makes untrustworthy. Codes not named
/// here count against every method (an error means the results cannot be trusted).
pub fn against(code: Code) -> &'static [Method] {
    const GYRO_USERS: &[Method] = &[Method::Heading, Method::Gyro];
    match code {
        // The gyro is not used at all: the heading method falls back to ground truth.
        Code::GyroAxisUnclear => &[Method::Gyro],
        // The gyro's heading is wrong or unrelated: the methods that read it.
        Code::GyroFrameMismatch | Code::GyroUnmatched | Code::GyroOpposite => GYRO_USERS,
        // The gyro found at fault against the ground truth is left out of the heading method
        // (which then uses the ground truth's headings); a configured rate against tf is
        // checked by those when ground truth is there.
        Code::GyroScaleImplausible
        | Code::GyroContradictsGroundTruth
        | Code::GyroRateContradictsTf => &[Method::Gyro],
        // The pose sensor's lever arm moves the stop poses (the trajectory method estimates
        // the sensor's pose itself).
        Code::LeverArmMismatch => &[Method::Heading, Method::Umbmark],
        Code::NoRuns => &[Method::Heading, Method::Umbmark],
        // No E_s from the GPS; E_b and E_d are not touched.
        Code::GpsNoFix | Code::GpsStatic | Code::GpsMismatch => &[],
        _ => &EVIDENCE_ORDER,
    }
}

/// Whether diagnosis `d` says why method `m` was not estimated (or is not trusted): its code
/// is one of the method's, and a code several methods use names `m` in its message.
fn about(d: &Diagnosis, m: Method) -> bool {
    let names = |p: &str| d.message.starts_with(p);
    match (m, d.code) {
        (Method::Heading, Code::HeadingFailed) => true,
        (Method::Heading, Code::OneDirectionOnly | Code::IntervalUnavailable) => names("heading"),
        (Method::Umbmark, Code::UmbmarkFailed | Code::NoGroundTruth) => true,
        (Method::Umbmark, Code::OneDirectionOnly | Code::IntervalUnavailable) => names("UMBmark"),
        (Method::Trajectory, Code::TrajectoryUnestimated) => true,
        (
            Method::Gyro,
            Code::NoGyro
            | Code::GyroMethodUnestimated
            | Code::GyroBiasUnestimated
            | Code::GyroUnmatched
            | Code::GyroOpposite
            | Code::GyroAxisUnclear,
        ) => true,
        _ => d.severity == Severity::Error && against(d.code).contains(&m),
    }
}

/// (E_b's, E_d's) 95 % interval of method `m`, None when it estimated nothing.
fn intervals(c: &Calibration, m: Method) -> Option<([f64; 2], [f64; 2])> {
    match m {
        Method::Heading => c.heading.as_ref().map(|e| (e.e_b_ci95, e.e_d_ci95)),
        Method::Umbmark => c.umbmark.as_ref().map(|e| (e.e_b_ci95, e.e_d_ci95)),
        Method::Trajectory => c.trajectory.as_ref().map(|e| (e.e_b_ci95, e.e_d_ci95)),
        Method::Gyro => c.gyro.as_ref().map(|e| (e.e_b_ci95, e.e_d_ci95)),
    }
}

/// The first message of each code, with how many more of it there are.
fn grouped(ds: &[&Diagnosis], codes: &[Code]) -> Vec<String> {
    codes
        .iter()
        .map(|&c| {
            let mut of = ds.iter().filter(|d| d.code == c);
            let first = of.next().expect("a code of ds");
            match of.count() {
                0 => first.to_string(),
                n => format!("{first} (and {n} more like it)"),
            }
        })
        .collect()
}

/// Method `m` under the rule, with the diagnoses `diags` (the recording's and the analysis's).
pub fn candidate(c: &Calibration, diags: &[&Diagnosis], m: Method) -> Candidate {
    let unusable = |what: &str, ds: Vec<&Diagnosis>| {
        let mut codes: Vec<Code> = Vec::new();
        for d in &ds {
            if !codes.contains(&d.code) {
                codes.push(d.code);
            }
        }
        let messages = grouped(&ds, &codes);
        Candidate {
            method: m,
            usable: false,
            reason: if messages.is_empty() {
                what.to_string()
            } else {
                format!("{what}: {}", messages.join("; "))
            },
            codes,
        }
    };
    let Some((b, d)) = intervals(c, m) else {
        let why: Vec<&Diagnosis> = diags.iter().copied().filter(|d| about(d, m)).collect();
        return unusable("not estimated", why);
    };
    let finite = |v: [f64; 2]| v[0].is_finite() && v[1].is_finite() && v[0] <= v[1];
    if !(finite(b) && finite(d)) {
        let which = if finite(b) { "E_d" } else { "E_b" };
        let why: Vec<&Diagnosis> = diags
            .iter()
            .copied()
            .filter(|d| about(d, m) && d.code == Code::IntervalUnavailable)
            .collect();
        return unusable(&format!("no 95 % interval for {which}"), why);
    }
    let errors: Vec<&Diagnosis> = diags
        .iter()
        .copied()
        .filter(|d| d.severity == Severity::Error && against(d.code).contains(&m))
        .collect();
    if !errors.is_empty() {
        return unusable("an error diagnosis is against it", errors);
    }
    Candidate {
        method: m,
        usable: true,
        reason: "usable (E_b and E_d with 95 % intervals, no error diagnosis against it)".into(),
        codes: Vec::new(),
    }
}

/// The choice when `--method` forced `m`: its estimate whenever it has one.
fn forced_choice(c: &Calibration, m: Method, methods: Vec<Candidate>) -> Choice {
    let k = methods
        .iter()
        .find(|k| k.method == m)
        .expect("every method");
    let name = m.name();
    let (method, why) = match (intervals(c, m).is_some(), k.usable) {
        (true, true) => (
            Some(m),
            format!(
                "the {name} method, forced by --method; it is also usable by the automatic rule"
            ),
        ),
        (true, false) => (
            Some(m),
            format!(
                "the {name} method, forced by --method; the automatic rule would not use it: {}",
                k.reason
            ),
        ),
        (false, _) => (
            None,
            format!(
                "--method {name} forced a method that gave no estimate: {}",
                k.reason
            ),
        ),
    };
    Choice {
        selection: Selection::Forced,
        method,
        why,
        methods,
    }
}

/// The method the parameters come from: `forced` when given (whenever it has an estimate),
/// else the first usable one in [`EVIDENCE_ORDER`]. `extra` are the recording's diagnoses
/// (extraction, frames, pooling); the analysis's are in `c.warnings`.
pub fn choose(c: &Calibration, extra: &[Diagnosis], forced: Option<Method>) -> Choice {
    let diags: Vec<&Diagnosis> = extra.iter().chain(&c.warnings).collect();
    let methods: Vec<Candidate> = EVIDENCE_ORDER
        .iter()
        .map(|&m| candidate(c, &diags, m))
        .collect();
    if let Some(m) = forced {
        return forced_choice(c, m, methods);
    }
    let chosen = methods.iter().position(|k| k.usable);
    let passed = |full: bool| -> String {
        let before = &methods[..chosen.unwrap_or(methods.len())];
        let each = before.iter().map(|k| {
            let r = if full { k.reason.clone() } else { k.short() };
            format!("{}: {r}", k.method.name())
        });
        each.collect::<Vec<_>>().join("; ")
    };
    const ORDER: &str = "heading > umbmark > trajectory > gyro";
    let why = match chosen {
        Some(0) => format!(
            "the heading method: the first in the evidence order {ORDER}, and {}",
            methods[0].reason
        ),
        Some(i) => format!(
            "the {} method: the first usable in the evidence order {ORDER} ({})",
            methods[i].method.name(),
            passed(false)
        ),
        None => format!(
            "no method is usable (each needs E_b and E_d with 95 % intervals and no error diagnosis against it): {}",
            passed(true)
        ),
    };
    Choice {
        selection: Selection::Automatic,
        method: chosen.map(|i| methods[i].method),
        why,
        methods,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::calibrate::methods::{IntervalBasis, MethodEstimate};
    use crate::diagnosis::warn;
    use crate::model::{Geometry, WheelParams};

    fn estimate(half_width_d: f64) -> MethodEstimate {
        MethodEstimate {
            e_b: 1.01,
            e_d: 0.995,
            e_b_ci95: [1.0, 1.02],
            e_d_ci95: [0.995 - half_width_d, 0.995 + half_width_d],
            runs_used: 10,
            params: WheelParams::nominal(&Geometry::PAPER),
            uncertainty: String::new(),
            interval_basis: IntervalBasis::Residuals,
        }
    }

    fn both() -> Calibration {
        let mut c = Calibration::empty();
        c.heading = Some(estimate(1e-3));
        // UMBmark's interval narrower: the order, not the width, decides.
        c.umbmark = Some(estimate(1e-5));
        c
    }

    #[test]
    fn the_first_usable_method_in_the_evidence_order_is_chosen() {
        let c = both();
        let k = choose(&c, &[], None);
        assert_eq!(k.selection, Selection::Automatic);
        assert_eq!(k.method, Some(Method::Heading));
        assert_eq!(k.methods.len(), 4);
        assert!(k.methods[0].usable && k.methods[1].usable);
        assert!(!k.methods[2].usable && !k.methods[3].usable);
        assert!(k.why.starts_with("the heading method"), "{}", k.why);
    }

    #[test]
    fn a_method_without_an_interval_or_with_an_error_against_it_is_passed_over() {
        let mut c = both();
        c.heading.as_mut().unwrap().e_d_ci95 = [f64::NAN; 2];
        let k = choose(&c, &[], None);
        assert_eq!(k.method, Some(Method::Umbmark));
        assert!(
            k.why.contains("(heading: no 95 % interval for E_d)"),
            "{}",
            k.why
        );
        // A lever-arm mismatch is against both stop-pose methods.
        let mut c = both();
        let lever = warn(Code::LeverArmMismatch, "declared 0.2 m, data 0.05 m");
        let k = choose(&c, std::slice::from_ref(&lever), None);
        assert_eq!(k.method, None);
        assert!(k.why.starts_with("no method is usable"), "{}", k.why);
        for name in [
            "heading: an error diagnosis is against it: declared",
            "umbmark: an error diagnosis",
            "trajectory: not estimated",
            "gyro: not estimated",
        ] {
            assert!(k.why.contains(name), "{name}: {}", k.why);
        }
        assert!(k.why.contains("[lever-arm-mismatch]"), "{}", k.why);
        // A GPS error leaves E_b and E_d alone; an unclassified error is against every method.
        c.warnings.push(warn(Code::GpsMismatch, "gps"));
        assert_eq!(choose(&c, &[], None).method, Some(Method::Heading));
        c.warnings.push(warn(Code::WheelsSwapped, "swapped"));
        assert_eq!(choose(&c, &[], None).method, None);
        // The same error at warning severity is not against anything.
        c.warnings.pop();
        c.warnings
            .push(warn(Code::WheelsSwapped, "swapped").with_severity(Severity::Warning));
        assert_eq!(choose(&c, &[], None).method, Some(Method::Heading));
    }

    #[test]
    fn the_reasons_name_each_methods_own_diagnoses() {
        let mut c = Calibration::empty();
        c.warnings = vec![
            warn(
                Code::OneDirectionOnly,
                "heading method not estimated: one way",
            ),
            warn(
                Code::OneDirectionOnly,
                "UMBmark not estimated: squares one way",
            ),
            warn(Code::TrajectoryUnestimated, "no moving pose reference"),
            warn(Code::GyroOpposite, "gyro method not estimated: opposite"),
        ];
        let k = choose(&c, &[], None);
        assert_eq!(k.method, None);
        let r = |i: usize| k.methods[i].reason.as_str();
        assert!(
            r(0).contains("one way") && !r(0).contains("squares"),
            "{}",
            r(0)
        );
        assert!(
            r(1).contains("squares") && !r(1).contains("heading"),
            "{}",
            r(1)
        );
        assert!(r(2).contains("no moving pose reference"), "{}", r(2));
        assert!(r(3).contains("[gyro-opposite]"), "{}", r(3));
        assert_eq!(k.methods[3].codes, vec![Code::GyroOpposite]);
        // An estimate without an interval, and one with an error against every method.
        c.heading = Some(estimate(1e-3));
        c.heading.as_mut().unwrap().e_b_ci95 = [f64::NAN; 2];
        c.warnings.push(warn(
            Code::IntervalUnavailable,
            "heading method: no interval (few runs)",
        ));
        c.umbmark = Some(estimate(1e-3));
        c.warnings.push(warn(
            Code::GeometryMismatch,
            "run 2: encoders 90°, gyro 30°",
        ));
        let k = choose(&c, &[], None);
        assert_eq!(k.method, None);
        assert_eq!(k.methods[0].codes, vec![Code::IntervalUnavailable]);
        assert!(
            k.methods[0].reason.contains("few runs"),
            "{}",
            k.methods[0].reason
        );
        assert_eq!(k.methods[1].codes, vec![Code::GeometryMismatch]);
    }

    #[test]
    fn a_forced_method_is_used_whenever_it_has_an_estimate() {
        let mut c = both();
        c.warnings.push(warn(Code::NoRuns, "no runs"));
        let k = choose(&c, &[], Some(Method::Umbmark));
        assert_eq!(
            (k.selection, k.method),
            (Selection::Forced, Some(Method::Umbmark))
        );
        assert!(k.why.contains("would not use it"), "{}", k.why);
        let k = choose(&c, &[], Some(Method::Gyro));
        assert_eq!(k.method, None);
        assert!(k.why.contains("gave no estimate"), "{}", k.why);
    }
}
