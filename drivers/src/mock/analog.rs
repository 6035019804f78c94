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
//! transport generated ahead and discarded after STOP_STREAM. A temperature channel reading
//! its sensor draws from a generator of its own (reseeded from (noise_seed, k, channel)), so
//! streaming the temperatures along with the six sensors leaves the sensors' samples exactly
//! what they are without them; on the zero or reference input it draws from the shared one,
//! like every other channel. With the default settings
//! (cycles of whole ripple periods, inputs settled, no drift) every transport therefore
//! yields the same samples and the same coefficients.

use rand::prelude::*;
use rand_distr::StandardNormal;

use super::air::AirHandle;
use super::block::{BlockSpec, SensorSpec};
use super::motion::MotionState;
use super::noise::ExtraNoise;
use super::thermal::{self, BlockTemperatures, ThermalProbe, ThermalState};
use crate::board::InputSource;

/// How often a block without a thermal model advances an attached air, s of simulated time.
const AIR_INTERVAL_S: f64 = 0.01;

/// The running state of a simulated block's channels.
#[derive(Debug)]
pub struct AnalogFrontEnd {
    spec: BlockSpec,
    rng: StdRng,
    // Per channel: the own generator of a temperature channel on its sensor input.
    own_rng: Vec<Option<StdRng>>,
    inputs: Vec<InputSource>,
    settled_v: Vec<f64>,
    drift_v: Vec<f64>,
    sensor_v: Vec<f64>,
    vibration_v: Vec<f64>,
    saturated: Vec<bool>,
    extra: Vec<ExtraNoise>,
    time_s: f64,
    ripple_time_s: f64,
    // The ADC path's gain and offset per channel (temperature dependent with a thermal model).
    gain: Vec<f64>,
    offset_v: Vec<f64>,
    // The latest motion state, kept to recompute the sensor voltages at new temperatures.
    motion: MotionState,
    air: Option<AirHandle>,
    thermal: Option<ThermalState>,
    temperatures: BlockTemperatures,
    // The sensors with their parameters at `temperatures` (thermal model only).
    effective: Vec<SensorSpec>,
    probe: ThermalProbe,
    next_update_s: f64,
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
        let env_c = spec.environment.temperature_c;
        let temperatures = BlockTemperatures::uniform(0.0, env_c, env_c);
        let coefficients = spec.true_channel_coefficients();
        let mut front_end = Self {
            rng: StdRng::seed_from_u64(spec.noise_seed),
            own_rng: own_generators(&spec, spec.noise_seed),
            inputs: vec![InputSource::Sensor; n],
            settled_v: sensor_v.clone(),
            drift_v: vec![0.0; n],
            vibration_v: vec![0.0; n],
            sensor_v,
            saturated,
            extra: spec.channels.iter().map(ExtraNoise::new).collect(),
            time_s: 0.0,
            ripple_time_s: 0.0,
            gain: coefficients.iter().map(|c| c.gain).collect(),
            offset_v: coefficients.iter().map(|c| c.offset_v).collect(),
            motion: MotionState::at_rest(&spec.environment),
            air: None,
            thermal: None,
            temperatures,
            effective: Vec::new(),
            probe: ThermalProbe::new(temperatures),
            next_update_s: 0.0,
            spec,
        };
        front_end.power_up_thermal(env_c);
        front_end
    }

    /// With a thermal model: the temperatures at power-up in air at `air_c`, the sensor
    /// voltages there, inputs settled on them.
    fn power_up_thermal(&mut self, air_c: f64) {
        let Some(spec) = &self.spec.thermal else {
            return;
        };
        let state = ThermalState::new(spec, self.time_s, air_c);
        self.thermal = Some(state);
        self.apply_temperatures();
        for (i, input) in self.inputs.iter().enumerate() {
            if *input == InputSource::Sensor {
                self.settled_v[i] = self.sensor_v[i];
            }
        }
    }

    /// Takes the thermal state's temperatures: sensor parameters, sensor voltages and ADC
    /// path coefficients there; publishes them to the probe.
    fn apply_temperatures(&mut self) {
        let Some(state) = &self.thermal else {
            return;
        };
        let Some(spec) = &self.spec.thermal else {
            return;
        };
        let t = state.temperatures();
        self.temperatures = t;
        self.effective.clear();
        for (i, ch) in self.spec.channels.iter().enumerate() {
            let effective = thermal::sensor_at(ch, spec, &t);
            self.sensor_v[i] =
                thermal::sensor_voltage_at_v(&self.spec, spec, &effective, i, &self.motion, &t);
            self.effective.push(effective);
            let c = thermal::channel_coefficients_at(ch, Some(spec), t.board_c);
            self.gain[i] = c.gain;
            self.offset_v[i] = c.offset_v;
        }
        self.probe.publish(t);
    }

    /// Lets the block feel `air`: from now on it advances the air with its own clock and,
    /// with a thermal model, follows it. Before the first sample, the block powers up at
    /// that air's temperature (its inputs settled there).
    pub fn attach_air(&mut self, air: AirHandle) {
        let air_c = air.snapshot().air_c;
        self.air = Some(air);
        if self.time_s == 0.0 {
            self.power_up_thermal(air_c);
        }
        self.temperatures.air_c = air_c;
        self.probe.publish(self.temperatures);
    }

    /// A cloneable view of the temperatures at the latest sample.
    pub fn thermal_probe(&self) -> ThermalProbe {
        self.probe.clone()
    }

    /// The temperatures the latest sample was generated with.
    pub fn temperatures(&self) -> BlockTemperatures {
        self.temperatures
    }

    /// Advances the air and the temperatures to the current time (every update interval).
    fn update_temperatures(&mut self) {
        let interval = self
            .spec
            .thermal
            .as_ref()
            .map_or(AIR_INTERVAL_S, |t| t.update_interval_s);
        // A little slack so that float time steps of exactly the interval do not skip one.
        if self.time_s + 1e-9 * interval < self.next_update_s {
            return;
        }
        self.next_update_s = self.time_s + interval;
        let air_c = match &self.air {
            Some(air) => {
                air.advance_to(self.time_s);
                air.snapshot().air_c
            }
            None => self.spec.environment.temperature_c,
        };
        match &mut self.thermal {
            Some(state) => {
                state.advance(self.time_s, air_c);
                self.apply_temperatures();
            }
            None => {
                if self.air.is_some() {
                    self.temperatures.time_s = self.time_s;
                    self.temperatures.air_c = air_c;
                    self.probe.publish(self.temperatures);
                }
            }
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
        self.own_rng = own_generators(&self.spec, key);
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
        self.motion = *state;
        match &self.spec.thermal {
            Some(spec) if self.effective.len() == self.sensor_v.len() => {
                for (i, v) in self.sensor_v.iter_mut().enumerate() {
                    *v = thermal::sensor_voltage_at_v(
                        &self.spec,
                        spec,
                        &self.effective[i],
                        i,
                        state,
                        &self.temperatures,
                    );
                }
            }
            _ => {
                for (i, v) in self.sensor_v.iter_mut().enumerate() {
                    *v = super::motion::sensor_voltage_v(&self.spec, i, state).unwrap_or(*v);
                }
            }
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
        if self.thermal.is_some() || self.air.is_some() {
            self.update_temperatures();
        }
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
            let rng = match (&mut self.own_rng[i], self.inputs[i]) {
                (Some(own), InputSource::Sensor) => own,
                _ => &mut self.rng,
            };
            let target_v = match self.inputs[i] {
                InputSource::Zero => 0.0,
                InputSource::Reference => ref_v,
                InputSource::Sensor if self.vibration_v[i] > 0.0 => {
                    // Drawn only with vibration, so samples without it stay bit-identical.
                    let n: f64 = rng.sample(StandardNormal);
                    self.sensor_v[i] + self.vibration_v[i] * n
                }
                InputSource::Sensor => self.sensor_v[i],
            };
            self.settled_v[i] += (target_v - self.settled_v[i]) * alpha;
            if ch.drift_v_per_sqrt_s > 0.0 {
                let step: f64 = rng.sample(StandardNormal);
                self.drift_v[i] += ch.drift_v_per_sqrt_s * dt_s.sqrt() * step;
            }
            let noise: f64 = rng.sample(StandardNormal);
            let extra_v = self.extra[i].sample(rng, dt_s, self.time_s, self.ripple_time_s);
            // Without a thermal model gain = 1 + adc_gain_error and offset = adc_offset_v,
            // exactly the expression before the thermal model existed.
            let v_adc = self.gain[i] * self.settled_v[i]
                + self.offset_v[i]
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

/// The own generators of the temperature channels (`None` for the others), from `key`.
fn own_generators(spec: &BlockSpec, key: u64) -> Vec<Option<StdRng>> {
    spec.channels
        .iter()
        .enumerate()
        .map(|(i, ch)| {
            matches!(ch.sensor, SensorSpec::Temperature { .. }).then(|| {
                let salt = (i as u64 + 1).wrapping_mul(0xD1B5_4A32_D192_ED03);
                StdRng::seed_from_u64(key ^ salt ^ 0x7E3F_0C1A_5B2D_9E47)
            })
        })
        .collect()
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
