//! Conformity decisions with guard bands (ILAC-G8), and the measurement record they go into.
//!
//! A result is only declared in or out of its limits when its expanded uncertainty
//! U = k·u leaves no doubt; otherwise it is marginal and the operator decides.

use serde::{Deserialize, Serialize};

/// The outcome of a conformity decision.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Verdict {
    /// The interval value ± k·u lies within the limits.
    Pass,
    /// The interval straddles a limit: conformity can be neither shown nor excluded.
    Marginal,
    /// The interval lies entirely outside the limits (or the result cannot be evaluated).
    Fail,
}

impl Verdict {
    /// "pass", "marginal" or "fail" (the same as the serde form).
    pub fn as_str(&self) -> &'static str {
        match self {
            Verdict::Pass => "pass",
            Verdict::Marginal => "marginal",
            Verdict::Fail => "fail",
        }
    }
}

/// Acceptance limits, in the unit of the measured value.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Limits {
    /// Lowest acceptable value.
    pub lower: f64,
    /// Highest acceptable value.
    pub upper: f64,
}

impl Limits {
    /// Symmetric limits ±`half_width`.
    pub fn symmetric(half_width: f64) -> Self {
        Self {
            lower: -half_width,
            upper: half_width,
        }
    }
}

/// Decides conformity of `value` with standard uncertainty `u` against `limits`, using the
/// expanded uncertainty U = `coverage_k`·u as a guard band (ILAC-G8:09/2019, simple
/// acceptance with guard band w = U):
///
/// * Pass if value − U ≥ lower and value + U ≤ upper;
/// * Fail if value + U < lower or value − U > upper;
/// * Marginal otherwise.
///
/// Non-finite value/u/k, negative u or k, or inverted limits give Fail: a result that cannot
/// be evaluated does not demonstrate conformity.
///
/// ```
/// use strapcal_procedures::{decide, Limits, Verdict};
/// let lim = Limits::symmetric(10e-6);
/// assert_eq!(decide(2e-6, 1e-6, lim, 2.0), Verdict::Pass);
/// assert_eq!(decide(9e-6, 1e-6, lim, 2.0), Verdict::Marginal);
/// assert_eq!(decide(13e-6, 1e-6, lim, 2.0), Verdict::Fail);
/// ```
pub fn decide(value: f64, u: f64, limits: Limits, coverage_k: f64) -> Verdict {
    // `lower <= upper` is false if either is NaN; infinite limits (one-sided) are allowed.
    let usable = value.is_finite()
        && u.is_finite()
        && u >= 0.0
        && coverage_k.is_finite()
        && coverage_k >= 0.0
        && limits.lower <= limits.upper;
    if !usable {
        return Verdict::Fail;
    }
    let expanded = coverage_k * u;
    if value - expanded >= limits.lower && value + expanded <= limits.upper {
        Verdict::Pass
    } else if value + expanded < limits.lower || value - expanded > limits.upper {
        Verdict::Fail
    } else {
        Verdict::Marginal
    }
}

/// One reported result, as it goes into the calibration record.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Measurement {
    /// The procedure step, e.g. "verification".
    pub step: String,
    /// The channel, if the result belongs to one.
    pub channel: Option<usize>,
    /// What was measured, e.g. "zero_error".
    pub name: String,
    /// The result, in `unit`.
    pub value: f64,
    /// Its unit, e.g. "V".
    pub unit: String,
    /// Its standard uncertainty, in `unit`.
    pub u: f64,
    /// Acceptance limits, if any.
    pub limits: Option<Limits>,
    /// The decision against `limits`, if any.
    pub verdict: Option<Verdict>,
}

#[cfg(test)]
mod tests {
    use super::*;

    const LIM: Limits = Limits {
        lower: -1.0,
        upper: 1.0,
    };

    #[test]
    fn guard_band_cases() {
        assert_eq!(decide(0.0, 0.1, LIM, 2.0), Verdict::Pass);
        assert_eq!(
            decide(0.8, 0.1, LIM, 2.0),
            Verdict::Pass,
            "0.8 + 0.2 = 1.0 is on the limit"
        );
        assert_eq!(decide(0.81, 0.1, LIM, 2.0), Verdict::Marginal);
        assert_eq!(
            decide(1.1, 0.1, LIM, 2.0),
            Verdict::Marginal,
            "inside after the guard band"
        );
        assert_eq!(decide(1.21, 0.1, LIM, 2.0), Verdict::Fail);
        assert_eq!(decide(-1.21, 0.1, LIM, 2.0), Verdict::Fail);
        assert_eq!(decide(-0.9, 0.1, LIM, 2.0), Verdict::Marginal);
        assert_eq!(
            decide(0.0, 5.0, LIM, 2.0),
            Verdict::Marginal,
            "too uncertain to tell"
        );
        assert_eq!(decide(1.0, 0.0, LIM, 2.0), Verdict::Pass);
        assert_eq!(decide(1.0 + 1e-12, 0.0, LIM, 2.0), Verdict::Fail);
    }

    #[test]
    fn unusable_inputs_fail() {
        assert_eq!(decide(f64::NAN, 0.1, LIM, 2.0), Verdict::Fail);
        assert_eq!(decide(0.0, f64::INFINITY, LIM, 2.0), Verdict::Fail);
        assert_eq!(decide(0.0, -0.1, LIM, 2.0), Verdict::Fail);
        assert_eq!(decide(0.0, 0.1, LIM, f64::NAN), Verdict::Fail);
        assert_eq!(
            decide(
                0.0,
                0.1,
                Limits {
                    lower: 1.0,
                    upper: -1.0
                },
                2.0
            ),
            Verdict::Fail
        );
        let one_sided = Limits {
            lower: f64::NEG_INFINITY,
            upper: 1.0,
        };
        assert_eq!(decide(-1e9, 0.1, one_sided, 2.0), Verdict::Pass);
    }

    #[test]
    fn verdict_strings_and_serde() {
        for (v, s) in [
            (Verdict::Pass, "pass"),
            (Verdict::Marginal, "marginal"),
            (Verdict::Fail, "fail"),
        ] {
            assert_eq!(v.as_str(), s);
        }
        let m = Measurement {
            step: "verification".into(),
            channel: Some(2),
            name: "zero_error".into(),
            value: 1e-6,
            unit: "V".into(),
            u: 1e-7,
            limits: Some(Limits::symmetric(1e-5)),
            verdict: Some(Verdict::Marginal),
        };
        let json = serde_json::to_value(&m).unwrap();
        assert_eq!(json["verdict"], "marginal");
        assert_eq!(json["channel"], 2);
        assert_eq!(json["limits"]["lower"], -1e-5);
        let back: Measurement = serde_json::from_value(json).unwrap();
        assert_eq!(back, m);
        assert_eq!(serde_json::to_string(&Verdict::Pass).unwrap(), "\"pass\"");
    }
}
