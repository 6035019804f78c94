//! Verification: applies fresh calibration coefficients to a new zero and reference
//! measurement and judges the residual errors against limits.
//!
//! This closes the loop on the calibration: if the coefficients are right, a corrected zero
//! reads 0 and a corrected reference reads U_ref, within the noise of the two measurements.

use serde::{Deserialize, Serialize};

use crate::channel::{ChannelEstimate, Reference};
use crate::cycles::StageData;
use crate::error::{ProcedureError, Result};
use crate::verdict::{Limits, Measurement, Verdict, decide};

/// Acceptance limits of the verification.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct VerificationLimits {
    /// The corrected zero must lie within ±this, volts.
    pub zero_limit_v: f64,
    /// The corrected reference must lie within U_ref ± this, volts.
    pub reference_limit_v: f64,
    /// Coverage factor k of the guard band (e.g. 2).
    pub coverage_k: f64,
}

/// Two [`Measurement`]s per channel (step "verification", unit "V"), in channel order:
/// "zero_error" then "reference_error".
///
/// Zero error: e₀ = (z̄ − ō)/g, with u²(e₀) = (u²(z̄) + u²(ō))/g² (GUM 5.1.2; the sensitivity
/// to g is −e₀/g ≈ 0, so u(g) drops out).
///
/// Reference error: e_r = (r̄ − ō)/g − U_ref. Because g was itself measured against the same
/// reference, g = (r̄₀ − ō)/U_ref with r̄₀ the calibration's reference mean, so
///
/// e_r = U_ref·(r̄ − ō)/(r̄₀ − ō) − U_ref = U_ref·(r̄ − r̄₀)/(r̄₀ − ō).
///
/// Its sensitivities are ∂e_r/∂r̄ = U_ref/(r̄₀ − ō) = 1/g, ∂e_r/∂r̄₀ = −(1/g)·(r̄ − ō)/(r̄₀ − ō)
/// ≈ −1/g, ∂e_r/∂ō = (1/g)·(r̄ − r̄₀)/(r̄₀ − ō) ≈ 0 and ∂e_r/∂U_ref = e_r/U_ref ≈ 0: U_ref and
/// ō cancel to first order, and u²(e_r) = (u²(r̄) + u²(r̄₀))/g² (GUM 5.1.2). The verification
/// thus checks repeatability against the calibration, not the reference's certificate.
///
/// Errors if the stages are unusable (fewer than 2 cycles, channel counts differing from
/// `estimates`) or a channel's coefficients are not finite or its gain is zero.
pub fn verification_measurements(
    zero: &StageData,
    reference_stage: &StageData,
    estimates: &[ChannelEstimate],
    reference: Reference,
    limits: &VerificationLimits,
) -> Result<Vec<Measurement>> {
    reference.validate()?;
    zero.validate("verification zero stage", 2)?;
    reference_stage.validate("verification reference stage", 2)?;
    for (what, got) in [
        ("verification zero stage", zero.channels()),
        ("verification reference stage", reference_stage.channels()),
    ] {
        if got != estimates.len() {
            return Err(ProcedureError::ChannelCountMismatch {
                what,
                expected: estimates.len(),
                got,
            });
        }
    }
    let mut out = Vec::with_capacity(2 * estimates.len());
    for (ch, e) in estimates.iter().enumerate() {
        check_coefficients(ch, e)?;
        // Validated above: ≥ 2 finite cycle means per channel.
        let z_v = zero.mean_v(ch).unwrap_or(f64::NAN);
        let z_u_v = zero.mean_u_v(ch).unwrap_or(f64::NAN);
        let r_v = reference_stage.mean_v(ch).unwrap_or(f64::NAN);
        let r_u_v = reference_stage.mean_u_v(ch).unwrap_or(f64::NAN);
        let g = e.gain.abs();
        // e₀ = (z̄ − ō)/g, u²(e₀) = (u²(z̄) + u²(ō))/g².
        let e0_v = (z_v - e.offset_v) / e.gain;
        let e0_u_v = z_u_v.hypot(e.offset_u_v) / g;
        // e_r = (r̄ − ō)/g − U_ref, u²(e_r) = (u²(r̄) + u²(r̄₀))/g² (derivation above).
        let er_v = (r_v - e.offset_v) / e.gain - reference.value_v;
        let er_u_v = r_u_v.hypot(e.reference_mean_u_v) / g;
        out.push(measurement(
            ch,
            "zero_error",
            e0_v,
            e0_u_v,
            limits.zero_limit_v,
            limits,
        ));
        out.push(measurement(
            ch,
            "reference_error",
            er_v,
            er_u_v,
            limits.reference_limit_v,
            limits,
        ));
    }
    Ok(out)
}

fn check_coefficients(channel: usize, e: &ChannelEstimate) -> Result<()> {
    let reason = if !(e.gain.is_finite() && e.offset_v.is_finite()) {
        "non-finite gain or offset"
    } else if e.gain == 0.0 {
        "zero gain"
    } else if !(e.offset_u_v.is_finite() && e.reference_mean_u_v.is_finite()) {
        "non-finite uncertainty"
    } else {
        return Ok(());
    };
    Err(ProcedureError::UnusableCoefficients { channel, reason })
}

fn measurement(
    ch: usize,
    name: &str,
    value: f64,
    u: f64,
    half_width_v: f64,
    limits: &VerificationLimits,
) -> Measurement {
    let lim = Limits::symmetric(half_width_v);
    let verdict: Verdict = decide(value, u, lim, limits.coverage_k);
    Measurement {
        step: "verification".to_owned(),
        channel: Some(ch),
        name: name.to_owned(),
        value,
        unit: "V".to_owned(),
        u,
        limits: Some(lim),
        verdict: Some(verdict),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stats::RunningStats;

    const REF: Reference = Reference {
        value_v: 10.0,
        u_v: 1e-4,
    };
    const LIMITS: VerificationLimits = VerificationLimits {
        zero_limit_v: 10e-6,
        reference_limit_v: 20e-6,
        coverage_k: 2.0,
    };

    fn stage(means: Vec<Vec<f64>>) -> StageData {
        let sample_stats = vec![RunningStats::new(); means.len()];
        StageData {
            samples_per_cycle: 1,
            cycle_means_v: means,
            sample_stats,
        }
    }

    fn coefficients(offset_v: f64, gain: f64) -> ChannelEstimate {
        ChannelEstimate {
            offset_v,
            offset_u_v: 1e-6,
            gain,
            gain_u: 1e-6,
            reference_mean_v: gain * REF.value_v + offset_v,
            reference_mean_u_v: 2e-6,
            stages_used: 5,
            offset_birge_ratio: 1.0,
            offset_birge_applied: false,
            gain_u_reference: 1e-5,
        }
    }

    #[test]
    fn small_example() {
        // Channel 0: offset 1 mV, gain 1.001; fresh zero reads 1.003 mV ± 1 µV (cycles
        // 1.002, 1.004 mV), fresh reference reads exactly the calibration's r̄₀.
        let e = coefficients(1e-3, 1.001);
        let zero = stage(vec![vec![1.002e-3, 1.004e-3]]);
        let r0 = e.reference_mean_v;
        let full = stage(vec![vec![r0 - 1e-6, r0 + 1e-6]]);
        let m = verification_measurements(&zero, &full, &[e], REF, &LIMITS).unwrap();
        assert_eq!(m.len(), 2);
        assert_eq!(
            (m[0].name.as_str(), m[1].name.as_str()),
            ("zero_error", "reference_error")
        );
        assert!(
            m.iter()
                .all(|x| x.step == "verification" && x.unit == "V" && x.channel == Some(0))
        );
        // e₀ = 3 µV/1.001 → 2.997 µV, u = √(1² + 1²) µV/1.001.
        assert!((m[0].value - 3e-6 / 1.001).abs() < 1e-15);
        assert!((m[0].u - 2f64.sqrt() * 1e-6 / 1.001).abs() < 1e-15);
        assert_eq!(
            m[0].verdict,
            Some(Verdict::Pass),
            "3 + 2·1.41 = 5.8 µV < 10 µV"
        );
        assert_eq!(m[0].limits, Some(Limits::symmetric(10e-6)));
        // e_r = 0, u = √(1² + 2²) µV/1.001 (the fresh r̄ has u = 1 µV).
        assert!(m[1].value.abs() < 1e-12);
        assert!((m[1].u - 5f64.sqrt() * 1e-6 / 1.001).abs() < 1e-15);
        assert_eq!(m[1].verdict, Some(Verdict::Pass));
    }

    #[test]
    fn errors_beyond_limits_fail() {
        let e = coefficients(0.0, 1.0);
        let zero = stage(vec![vec![30e-6, 30e-6]]);
        let full = stage(vec![vec![10.0 + 50e-6, 10.0 + 50e-6]]);
        let m = verification_measurements(&zero, &full, &[e], REF, &LIMITS).unwrap();
        assert_eq!(m[0].verdict, Some(Verdict::Fail));
        assert!((m[1].value - 50e-6).abs() < 1e-12);
        assert_eq!(m[1].verdict, Some(Verdict::Fail));
    }

    #[test]
    fn rejects_bad_input() {
        let zero = stage(vec![vec![0.0, 0.0]]);
        let full = stage(vec![vec![10.0, 10.0]]);
        let two = [coefficients(0.0, 1.0); 2];
        assert!(matches!(
            verification_measurements(&zero, &full, &two, REF, &LIMITS),
            Err(ProcedureError::ChannelCountMismatch {
                expected: 2,
                got: 1,
                ..
            })
        ));
        let err = verification_measurements(&zero, &full, &[coefficients(0.0, 0.0)], REF, &LIMITS)
            .unwrap_err();
        assert_eq!(
            err.to_string(),
            "channel 0: unusable coefficients (zero gain)"
        );
        let short = stage(vec![vec![0.0]]);
        assert!(verification_measurements(&short, &full, &two[..1], REF, &LIMITS).is_err());
    }
}
