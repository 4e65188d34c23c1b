//! Calibration estimators as pure functions (math.md §2–§4):
//! - [`umbmark`]: Borenstein's UMBmark (x, y and averaged forms) and the exact position-based
//!   Gauss–Newton alternative;
//! - [`heading`]: the exact heading method (closed form, least squares over runs, encoder sums);
//! - [`gyro`]: wheels against the gyro over intervals of ordinary driving (E_d, E_b/E_s) and
//!   the effective wheelbase by turn rate;
//! - [`nonsys`]: the non-systematic constants k_r, k_l from repeated back-and-forth runs;
//! - [`uncertainty`]: confidence intervals and the run bootstrap.
//!
//! All factor estimates are **belief-relative** (math.md §3.2): apply them with
//! [`crate::model::WheelParams::corrected`].

pub mod gps;
pub mod gyro;
pub mod heading;
pub mod legs;
pub mod nonsys;
pub mod trajectory;
pub mod umbmark;
pub mod uncertainty;

pub use uncertainty::Interval;

/// Why an estimator could not produce a result.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EstimateError {
    #[error("not enough data: {0}")]
    NotEnoughData(String),
    #[error("invalid input: {0}")]
    InvalidInput(String),
    #[error("degenerate geometry: {0}")]
    Degenerate(String),
    #[error("did not converge: {0}")]
    NoConvergence(String),
}

pub type Result<T> = std::result::Result<T, EstimateError>;

pub(crate) fn require_finite(what: &str, v: &[f64]) -> Result<()> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(EstimateError::InvalidInput(format!(
            "{what} contains a non-finite value"
        )))
    }
}

/// `a > b`; false when either is NaN, so `!gt(x, 0.0)` also rejects NaN.
#[inline]
pub(crate) fn gt(a: f64, b: f64) -> bool {
    a > b
}

/// `a < b`; false when either is NaN.
#[inline]
pub(crate) fn lt(a: f64, b: f64) -> bool {
    a < b
}
