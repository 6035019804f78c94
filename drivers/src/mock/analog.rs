//! The simulated block's analog front end and ADC, sample by sample.
//!
//! Per channel i and sample time t (simulated clock, `1/rate` per sample):
//!
//! ```text
//!     v_in(t)   = 0 (zero) | U_true + a·sin(2π f t) (reference) | sensor voltage (sensor)
//!     v_s(t)    = v_s(t−dt) + (v_in − v_s(t−dt))·(1 − e^(−dt/τ))       (input settling)
//!     v_adc(t)  = (1 + gain_error_i)·v_s(t) + offset_i + w_i(t) + n_i(t)
//!     code(t)   = clamp(round(v_adc / lsb), −2^(b−1), 2^(b−1) − 1)
//! ```
//!
//! On the sensor input, a motion state with vibration ([`super::motion::MotionState`]) adds
//! white Gaussian noise to v_in: v_per_g·vib_mps2/G rms on an accelerometer,
//! v_per_deg_s·vib_rad_s[°/s] rms on a gyro, drawn (before the channel's own noise) only
//! when that rms is > 0, so samples without vibration are unchanged. It passes through the
//! input settling like the sensor voltage, a first-order low-pass: after it the rms is
//! √(α/(2 − α)) times that on v_in, α = 1 − e^(−dt/τ) (×0.49 at 1 kHz with τ = 2 ms, ×0.99
//! at 100 Hz).
//!
//! with w_i a random walk of `drift_v_per_sqrt_s`, n_i white Gaussian noise of `noise_v` rms
//! plus the extra processes of [`super::noise`] (bias instability, ramp, channel ripple; all
//! off by default) and lsb = full_scale_v / 2^(b−1). A code at either clamp is a saturated
//! sample. The 24-bit quantization of each sample adds white noise of lsb/√12 rms (it shows
//! on the −½ slope, not as IEEE 952 quantization, which is of the integrated output).
//!
//! Noise is drawn per stream segment: START_STREAM number k reseeds the generator from
//! (noise_seed, k), so the values a host receives do not depend on how many samples a
//! transport generated ahead and discarded after STOP_STREAM. With the default settings
//! (cycles of whole ripple periods, inputs settled, no drift) every transport therefore
//! yields the same samples and the same coefficients.

use rand::prelude::*;
use rand_distr::StandardNormal;

use super::block::BlockSpec;
use super::noise::ExtraNoise;
use crate::board::InputSource;

/// The running state of a simulated block's channels.
#[derive(Debug)]
pub struct AnalogFrontEnd {
    spec: BlockSpec,
    rng: StdRng,
    inputs: Vec<InputSource>,
    settled_v: Vec<f64>,
    drift_v: Vec<f64>,
    sensor_v: Vec<f64>,
    vibration_v: Vec<f64>,
    saturated: Vec<bool>,
    extra: Vec<ExtraNoise>,
    time_s: f64,
    ripple_time_s: f64,
}

impl AnalogFrontEnd {
    /// A front end at t = 0 with every input on its sensor, already settled.
    pub fn new(spec: BlockSpec) -> Self {
        let n = spec.channels.len();
        let sensor_v: Vec<f64> = (0..n).map(|i| spec.sensor_voltage_v(i)).collect();
        let saturated = spec
            .channels
            .iter()
            .map(|c| spec.faults.saturate_channel.as_deref() == Some(c.name.as_str()))
            .collect();
        Self {
            rng: StdRng::seed_from_u64(spec.noise_seed),
            inputs: vec![InputSource::Sensor; n],
            settled_v: sensor_v.clone(),
            drift_v: vec![0.0; n],
            vibration_v: vec![0.0; n],
            sensor_v,
            saturated,
            extra: spec.channels.iter().map(ExtraNoise::new).collect(),
            time_s: 0.0,
            ripple_time_s: 0.0,
            spec,
        }
    }

    /// The block description behind this front end.
    pub fn spec(&self) -> &BlockSpec {
        &self.spec
    }

    /// Starts stream segment `k` (one per START_STREAM): reseeds the noise generator and
    /// draws the mains phase at the start of the stream (the ripple clock restarts at a random
    /// point of a 1 s window, so ripple does not depend on samples generated ahead either).
    pub fn start_segment(&mut self, k: u64) {
        let key = self.spec.noise_seed ^ k.wrapping_add(1).wrapping_mul(0x9E37_79B9_7F4A_7C15);
        self.rng = StdRng::seed_from_u64(key);
        self.ripple_time_s = self.rng.random_range(0.0..1.0);
    }

    /// What channel `channel`'s input is switched to.
    pub fn input(&self, channel: usize) -> Option<InputSource> {
        self.inputs.get(channel).copied()
    }

    /// Switches the channels in `mask` to `input`.
    pub fn set_input(&mut self, mask: u32, input: InputSource) {
        for (i, slot) in self.inputs.iter_mut().enumerate() {
            if mask & (1 << i) != 0 {
                *slot = input;
            }
        }
    }

    /// Moves the block: recomputes every sensor input for motion state `state`, and the
    /// rms of the vibration each sensor input carries from then on
    /// ([`super::motion::vibration_rms_v`]).
    pub fn set_motion(&mut self, state: &super::motion::MotionState) {
        for (i, v) in self.sensor_v.iter_mut().enumerate() {
            *v = super::motion::sensor_voltage_v(&self.spec, i, state).unwrap_or(*v);
        }
        for (i, v) in self.vibration_v.iter_mut().enumerate() {
            let rms_v = super::motion::vibration_rms_v(&self.spec, i, state);
            *v = if rms_v.is_finite() {
                rms_v.max(0.0)
            } else {
                0.0
            };
        }
    }

    /// Simulated time, s.
    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// Advances the clock by `dt_s` and writes one code per channel in `mask` into `out`.
    /// `extra_offset_v` is added to every channel (injected offset step).
    pub fn sample(&mut self, dt_s: f64, mask: u32, extra_offset_v: f64, out: &mut Vec<i32>) {
        self.time_s += dt_s;
        self.ripple_time_s += dt_s;
        let adc = &self.spec.adc;
        let half = f64::from(1u32 << (adc.bits - 1).min(31));
        let lsb_v = adc.full_scale_v / half;
        let code_max = half - 1.0;
        let alpha = 1.0 - (-dt_s / adc.settling_tau_s.max(1e-9)).exp();
        let reference = &self.spec.reference;
        let ref_v = reference.true_v
            + reference.ripple_amplitude_v
                * (std::f64::consts::TAU * reference.ripple_hz * self.ripple_time_s).sin();
        for (i, ch) in self.spec.channels.iter().enumerate() {
            if mask & (1 << i) == 0 {
                continue;
            }
            let target_v = match self.inputs[i] {
                InputSource::Zero => 0.0,
                InputSource::Reference => ref_v,
                InputSource::Sensor if self.vibration_v[i] > 0.0 => {
                    // Drawn only with vibration, so samples without it stay bit-identical.
                    let n: f64 = self.rng.sample(StandardNormal);
                    self.sensor_v[i] + self.vibration_v[i] * n
                }
                InputSource::Sensor => self.sensor_v[i],
            };
            self.settled_v[i] += (target_v - self.settled_v[i]) * alpha;
            if ch.drift_v_per_sqrt_s > 0.0 {
                let step: f64 = self.rng.sample(StandardNormal);
                self.drift_v[i] += ch.drift_v_per_sqrt_s * dt_s.sqrt() * step;
            }
            let noise: f64 = self.rng.sample(StandardNormal);
            let extra_v =
                self.extra[i].sample(&mut self.rng, dt_s, self.time_s, self.ripple_time_s);
            let v_adc = (1.0 + ch.adc_gain_error) * self.settled_v[i]
                + ch.adc_offset_v
                + extra_offset_v
                + self.drift_v[i]
                + extra_v
                + ch.noise_v * noise;
            let code = if self.saturated[i] {
                code_max
            } else {
                (v_adc / lsb_v).round().clamp(-half, code_max)
            };
            out.push(code as i32);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::SerialNumber;
    use crate::mock::block::{G_MPS2, SensorSpec};
    use crate::mock::motion::MotionState;

    /// Sample standard deviation per channel, V, of `n` samples at 1 kHz.
    fn spread_v(fe: &mut AnalogFrontEnd, n: usize) -> Vec<f64> {
        let channels = fe.spec().channels.len();
        let lsb_v = fe.spec().adc.full_scale_v / f64::from(1u32 << (fe.spec().adc.bits - 1));
        let mut rows = Vec::with_capacity(n);
        for _ in 0..n {
            let mut out = Vec::new();
            fe.sample(1e-3, u32::MAX >> (32 - channels), 0.0, &mut out);
            rows.push(out);
        }
        (0..channels)
            .map(|i| {
                let v: Vec<f64> = rows.iter().map(|r| f64::from(r[i]) * lsb_v).collect();
                let mean = v.iter().sum::<f64>() / n as f64;
                (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt()
            })
            .collect()
    }

    #[test]
    fn vibration_shows_on_the_sensor_inputs_only() {
        let mut spec = BlockSpec::random(21, SerialNumber::parse("VIB").unwrap());
        // No input low-pass, so the vibration reaches the ADC at its full rms.
        spec.adc.settling_tau_s = 1e-12;
        let (vib_mps2, vib_rad_s) = (0.05, 1e-3);
        let state = MotionState::at_rest(&spec.environment).with_vibration(vib_mps2, vib_rad_s);
        let mut fe = AnalogFrontEnd::new(spec.clone());
        fe.set_motion(&state);
        let spread = spread_v(&mut fe, 20_000);
        for (i, ch) in spec.channels.iter().enumerate() {
            let vib_v = match ch.sensor {
                SensorSpec::Accelerometer { v_per_g, .. } => v_per_g * vib_mps2 / G_MPS2,
                SensorSpec::Gyro { v_per_deg_s, .. } => v_per_deg_s * vib_rad_s.to_degrees(),
                SensorSpec::Temperature { .. } => 0.0,
            };
            let want = ((1.0 + ch.adc_gain_error) * vib_v).hypot(ch.noise_v);
            assert!(
                (spread[i] / want - 1.0).abs() < 0.05,
                "{}: spread {:e} V, expected {want:e} V",
                ch.name,
                spread[i]
            );
        }
        // On the zero input the vibration is gone.
        fe.set_input(u32::MAX, InputSource::Zero);
        let zero = spread_v(&mut fe, 20_000);
        for (i, ch) in spec.channels.iter().enumerate() {
            assert!(zero[i] < 2.0 * ch.noise_v, "{}: {:e}", ch.name, zero[i]);
        }
        // Back to a state without vibration: only the channel noise is left.
        fe.set_input(u32::MAX, InputSource::Sensor);
        fe.set_motion(&MotionState::at_rest(&spec.environment));
        let calm = spread_v(&mut fe, 20_000);
        for (i, ch) in spec.channels.iter().enumerate() {
            assert!(calm[i] < 2.0 * ch.noise_v, "{}: {:e}", ch.name, calm[i]);
        }
    }

    #[test]
    fn a_state_without_vibration_draws_nothing_extra() {
        let spec = BlockSpec::random(22, SerialNumber::parse("VIB").unwrap());
        let mut a = AnalogFrontEnd::new(spec.clone());
        let mut b = AnalogFrontEnd::new(spec.clone());
        b.set_motion(&MotionState::at_rest(&spec.environment).with_vibration(0.0, 0.0));
        let (mut out_a, mut out_b) = (Vec::new(), Vec::new());
        for _ in 0..500 {
            a.sample(1e-3, 0xFF, 0.0, &mut out_a);
            b.sample(1e-3, 0xFF, 0.0, &mut out_b);
        }
        assert_eq!(out_a, out_b);
    }
}
