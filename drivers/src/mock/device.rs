//! The simulated board's firmware logic, sans-I/O: requests in, responses and samples out.
//!
//! [`SimDevice`] is what both the in-process [`super::SimBoard`] and the byte-stream
//! firmware ([`super::firmware`]) run, so they behave identically.

use super::air::AirHandle;
use super::analog::AnalogFrontEnd;
use super::block::BlockSpec;
use super::model_memory::ModelMemory;
use super::motion::{MotionHandle, MotionReceiver};
use super::table::TurningTable;
use super::thermal::{BlockTemperatures, ThermalProbe};
use crate::board::{
    ChannelCoefficients, CompensatedSample, Identity, InputSource, ModelStatus, OutputMode, Sample,
};
use crate::nvm::Compensator;
use crate::nvm::slots::SlotStore;
use crate::protocol::{NackCode, Request, Response};

/// What the device does after a request.
#[derive(Debug, Clone, PartialEq)]
pub enum Reply {
    /// Send this response.
    Send(Response),
    /// Send nothing (a silent board).
    Nothing,
}

/// The simulated board: configuration, streaming state, NVM, analog front end.
#[derive(Debug)]
pub struct SimDevice {
    front_end: AnalogFrontEnd,
    rate_hz: u32,
    mask: u32,
    configured: bool,
    streaming: bool,
    sequence: u32,
    timestamp_us: u64,
    streamed: u64,
    segments: u64,
    nvm: Vec<ChannelCoefficients>,
    nvm_writes: u64,
    memory: ModelMemory,
    motion: Option<MotionReceiver>,
    // The turning table of the current motion state, integrated per sample.
    table: Option<TurningTable>,
}

impl SimDevice {
    /// A powered-up board with empty NVM; with `faults.already_streaming`, one a previous
    /// host left streaming (1 kHz or the board's maximum, every channel, inputs on the
    /// reference).
    pub fn new(spec: BlockSpec) -> Self {
        let left_streaming = spec.faults.already_streaming;
        let mut device = Self::powered_up(spec);
        if left_streaming {
            let all = device.all_channels_mask();
            device.rate_hz = device.spec().adc.max_sample_rate_hz.clamp(1, 1000);
            device.mask = all;
            device.configured = true;
            device.front_end.set_input(all, InputSource::Reference);
            device.streaming = true;
            device.front_end.start_segment(0);
            device.segments = 1;
        }
        device
    }

    fn powered_up(spec: BlockSpec) -> Self {
        let memory = ModelMemory::new(
            spec.adc.bits,
            spec.adc.full_scale_v,
            spec.faults.power_cut_after_nvm_bytes,
        );
        Self {
            memory,
            front_end: AnalogFrontEnd::new(spec),
            rate_hz: 1000,
            mask: 0,
            configured: false,
            streaming: false,
            sequence: 0,
            timestamp_us: 0,
            streamed: 0,
            segments: 0,
            nvm: Vec::new(),
            nvm_writes: 0,
            motion: None,
            table: None,
        }
    }

    /// Power off and on (`docs/protocol.md` §6.1): idle, not configured, every input on its
    /// sensor, raw output; the NVM (coefficients and model slots) stays, and the newest valid
    /// model slot is loaded. A pending injected power cut is gone (the power is back).
    pub fn power_cycle(&mut self) {
        self.streaming = false;
        self.configured = false;
        self.sequence = 0;
        let all = self.all_channels_mask();
        self.front_end.set_input(all, InputSource::Sensor);
        self.memory.power_cycle();
    }

    /// The model slots as MODEL_STATUS reports them.
    pub fn model_status(&self) -> ModelStatus {
        self.memory.status()
    }

    /// The model NVM (both slots and their commit records).
    pub fn model_slots(&self) -> &SlotStore {
        self.memory.slots()
    }

    /// The model the board runs on (loaded at power-up or by ACTIVATE_MODEL).
    pub fn loaded_model(&self) -> Option<&Compensator> {
        self.memory.loaded()
    }

    /// Lets a rig move the block: the device takes `handle`'s state before every sample.
    /// Without this call the block rests level, Z up, X north ([`super::motion`]).
    pub fn attach_motion(&mut self, handle: &MotionHandle) {
        self.motion = Some(handle.receiver());
    }

    /// Lets the block feel a simulated chamber's air: the device advances `air` to its own
    /// simulated time as it samples, and a block with `[thermal]` follows it (before the
    /// first sample the block powers up at that air's temperature). Without this call the
    /// air is `environment.temperature_c`, constant.
    pub fn attach_air(&mut self, air: &AirHandle) {
        self.front_end.attach_air(air.clone());
    }

    /// A cloneable view of the block's temperatures at its latest sample, for a test or
    /// station that does not own the device (behind a [`super::SimBoard`] or a firmware task).
    pub fn thermal_probe(&self) -> ThermalProbe {
        self.front_end.thermal_probe()
    }

    /// The block's temperatures at its latest sample.
    pub fn temperatures(&self) -> BlockTemperatures {
        self.front_end.temperatures()
    }

    /// The block description.
    pub fn spec(&self) -> &BlockSpec {
        self.front_end.spec()
    }

    /// Whether samples are flowing.
    pub fn is_streaming(&self) -> bool {
        self.streaming && !self.is_silent()
    }

    /// Whether an injected "silent board" fault has struck (after samples or an NVM write).
    pub fn is_silent(&self) -> bool {
        let faults = &self.spec().faults;
        faults
            .silent_after_samples
            .is_some_and(|n| self.streamed >= n)
            || faults
                .nvm_silent_after_write
                .is_some_and(|n| self.nvm_writes >= n)
            || self.memory.power_lost()
    }

    /// Whether the injected "unplugged" fault has struck.
    pub fn is_unplugged(&self) -> bool {
        self.spec()
            .faults
            .unplug_after_samples
            .is_some_and(|n| self.streamed >= n)
    }

    /// The board's IDENTITY.
    pub fn identity(&self) -> Identity {
        self.spec().identity()
    }

    /// Handles one request.
    pub fn handle(&mut self, request: Request) -> Reply {
        if self.is_silent() {
            return Reply::Nothing;
        }
        let kind = request.message_type();
        let nack = |code| {
            Reply::Send(Response::Nack {
                request: kind,
                code,
            })
        };
        let ack = Reply::Send(Response::Ack { request: kind });
        let channels = self.spec().channels.len();
        let all = self.all_channels_mask();
        if self.spec().protocol_version >= 2 {
            if let Some(answer) = self.memory.handle(&request, self.streaming) {
                return answer.map_or(Reply::Nothing, Reply::Send);
            }
        } else if kind >= crate::protocol::msg::MODEL_STATUS {
            // A v1 board knows no v2 request.
            return nack(NackCode::UnknownMessage);
        }
        match request {
            Request::Identify => Reply::Send(Response::Identity(self.identity())),
            Request::Configure {
                sample_rate_hz,
                channel_mask,
            } => {
                if self.streaming {
                    return nack(NackCode::Busy);
                }
                if sample_rate_hz == 0
                    || sample_rate_hz > self.spec().adc.max_sample_rate_hz
                    || channel_mask == 0
                    || channel_mask & !all != 0
                {
                    return nack(NackCode::BadParameter);
                }
                self.rate_hz = sample_rate_hz;
                self.mask = channel_mask;
                self.configured = true;
                ack
            }
            Request::SetInput {
                channel_mask,
                input,
            } => {
                if channel_mask & !all != 0 {
                    return nack(NackCode::BadParameter);
                }
                self.front_end.set_input(channel_mask, input);
                ack
            }
            Request::StartStream => {
                if !self.configured {
                    return nack(NackCode::NotConfigured);
                }
                if self.streaming {
                    return nack(NackCode::Busy);
                }
                self.streaming = true;
                self.sequence = 0;
                self.front_end.start_segment(self.segments);
                self.segments += 1;
                ack
            }
            Request::StopStream => {
                self.streaming = false;
                ack
            }
            Request::WriteCoefficients(coefficients) => {
                if self.streaming {
                    return nack(NackCode::Busy);
                }
                if coefficients.len() != channels
                    || coefficients
                        .iter()
                        .any(|c| !(c.offset_v.is_finite() && c.gain.is_finite()))
                {
                    return nack(NackCode::BadParameter);
                }
                self.write_nvm(coefficients, kind)
            }
            Request::ReadCoefficients => Reply::Send(Response::Coefficients(self.nvm.clone())),
            Request::ModelStatus
            | Request::WriteModel { .. }
            | Request::ReadModel { .. }
            | Request::ActivateModel { .. }
            | Request::SetOutput(_) => nack(NackCode::UnknownMessage),
        }
    }

    /// Stores an accepted WRITE_COEFFICIENTS, applying the injected NVM faults of this write.
    fn write_nvm(&mut self, mut coefficients: Vec<ChannelCoefficients>, kind: u8) -> Reply {
        self.nvm_writes += 1;
        let n = self.nvm_writes;
        let faults = &self.front_end.spec().faults;
        let corrupt =
            faults.nvm_corrupt_writes.is_empty() || faults.nvm_corrupt_writes.contains(&n);
        if let (Some(err), true, Some(first)) = (
            faults.nvm_offset_corruption_v,
            corrupt,
            coefficients.first_mut(),
        ) {
            first.offset_v += err;
        }
        if faults.nvm_fail_writes.contains(&n) {
            let half = coefficients.len() / 2;
            if self.nvm.len() == coefficients.len() {
                coefficients[half..].copy_from_slice(&self.nvm[half..]);
            } else {
                coefficients.truncate(half);
            }
            self.nvm = coefficients;
            return Reply::Send(Response::Nack {
                request: kind,
                code: NackCode::NvmFailure,
            });
        }
        self.nvm = coefficients;
        if self.is_silent() {
            return Reply::Nothing;
        }
        Reply::Send(Response::Ack { request: kind })
    }

    /// What the stream carries (SET_OUTPUT).
    pub fn output_mode(&self) -> OutputMode {
        self.memory.output()
    }

    /// The next stream frame: SAMPLES, or COMPENSATED after SET_OUTPUT compensated.
    pub fn next_frame(&mut self) -> Option<Response> {
        match self.memory.output() {
            OutputMode::Raw => self.next_sample().map(Response::Samples),
            OutputMode::Compensated => self.next_compensated().map(Response::Compensated),
        }
    }

    /// The next COMPENSATED frame: every channel acquired at one instant and the loaded model
    /// applied (`crate::nvm::compensate`), rounded to f32 as on the wire.
    pub fn next_compensated(&mut self) -> Option<CompensatedSample> {
        self.next_compensated_traced().map(|(_, c)| c)
    }

    /// [`Self::next_compensated`] with the raw codes of every channel it was computed from
    /// (for an independent check of the compensation, `tests/interop/nvm_check.py`).
    pub fn next_compensated_traced(&mut self) -> Option<(Sample, CompensatedSample)> {
        let mask = self.mask;
        self.mask = self.all_channels_mask();
        let sample = self.next_sample();
        self.mask = mask;
        let sample = sample?;
        let c = self.memory.loaded()?.compensate(&sample.codes);
        let compensated = CompensatedSample {
            sequence: sample.sequence,
            timestamp_us: sample.timestamp_us,
            status: c.status.0,
            accel_mps2: c.accel_mps2.map(|x| x as f32),
            rate_rad_s: c.rate_rad_s.map(|x| x as f32),
            temperature_c: c.temperature_c.map(|x| x as f32),
        };
        Some((sample, compensated))
    }

    /// The next sample while streaming (advances the simulated clock by 1/rate).
    pub fn next_sample(&mut self) -> Option<Sample> {
        if !self.is_streaming() || self.is_unplugged() {
            return None;
        }
        let dt_s = 1.0 / f64::from(self.rate_hz);
        if let Some(state) = self.motion.as_mut().and_then(MotionReceiver::poll) {
            self.table = state.table.map(|m| TurningTable::new(m, state));
            self.front_end.set_motion(&state);
        }
        if let Some(table) = &mut self.table {
            // The table turns: the attitude at this sample (module docs of `super::table`).
            let state = table.step(dt_s);
            self.front_end.set_motion(&state);
            if let Some(rx) = &self.motion {
                rx.report_table(table.readout());
            }
        }
        let step_v = match &self.spec().faults.transient {
            Some(t) if (t.from_sample..t.from_sample + t.samples).contains(&self.streamed) => {
                t.offset_v
            }
            _ => 0.0,
        };
        let mut codes = Vec::with_capacity(self.mask.count_ones() as usize);
        self.front_end.sample(dt_s, self.mask, step_v, &mut codes);
        self.timestamp_us = (self.front_end.time_s() * 1e6).round() as u64;
        let sample = Sample {
            sequence: self.sequence,
            timestamp_us: self.timestamp_us,
            codes,
        };
        self.sequence = self.sequence.wrapping_add(1);
        self.streamed += 1;
        Some(sample)
    }

    /// The simulated clock: seconds of board time since power-up.
    pub fn time_s(&self) -> f64 {
        self.front_end.time_s()
    }

    /// Configured sample rate, Hz.
    pub fn sample_rate_hz(&self) -> u32 {
        self.rate_hz
    }

    /// Every channel's bit.
    fn all_channels_mask(&self) -> u32 {
        match self.spec().channels.len() {
            n @ 0..32 => (1u32 << n) - 1,
            _ => u32::MAX,
        }
    }

    /// What channel `channel`'s input is switched to (`None` past the last channel).
    pub fn input(&self, channel: usize) -> Option<InputSource> {
        self.front_end.input(channel)
    }

    /// What the NVM holds.
    pub fn nvm(&self) -> &[ChannelCoefficients] {
        &self.nvm
    }
}
