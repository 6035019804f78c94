//! Recording: the six sensor channels and their conversion to SI readings, one step moved
//! to and recorded, the optional Allan pilot, and the face-up check of a static step.

use nalgebra::Vector3;
use strapcal_drivers::rig::Rig;
use strapcal_drivers::{Board, InputSource};
use strapcal_procedures::allan::{NoiseTerms, SumsBuilder, analyze_sums};
use strapcal_procedures::sensor::channel_errors::ChannelUncertainty;
use strapcal_procedures::sensor::segments::SegmentAccumulator;
use strapcal_procedures::sensor::stillness::{StillnessConfig, check_orientation};

use crate::config::{Config, SensorsConfig};
use crate::station::acquire::{BoardContext, Stream, stream};
use crate::station::channel_run::RunLog;
use crate::station::error::RunError;
use crate::station::progress::Progress;
use crate::storage::ChannelCoefficientRecord;

use super::plan::Step;

/// How a board channel's nominal volts become one SI reading.
#[derive(Debug, Clone, Copy)]
pub(super) struct Conversion {
    pub(super) offset_v: f64,
    pub(super) gain: f64,
    pub(super) reading_per_v: f64,
}

/// The six sensor channels on the board, their context and conversions (axis order:
/// accelerometers x, y, z, gyros x, y, z).
pub(super) struct SensorChannels {
    pub(super) ctx: BoardContext,
    /// For axis k, its position in `ctx.channels`.
    pub(super) slot: [usize; 6],
    pub(super) conversion: [Conversion; 6],
    pub(super) accel_uncertainty: ChannelUncertainty,
    pub(super) gyro_uncertainty: ChannelUncertainty,
    /// The positions in `ctx.channels` of the accelerometers' and the gyros' temperature
    /// channels (`thermal.accel_temperature_channel`, `thermal.gyro_temperature_channel`),
    /// recorded with every sample; `None` when the board lacks either.
    pub(super) temperature_slot: Option<[usize; 2]>,
}

pub(super) fn sensor_channels(
    board_ctx: &BoardContext,
    config: &Config,
    channel_set: &[ChannelCoefficientRecord],
) -> Result<SensorChannels, RunError> {
    const STEP: &str = "sensor channels";
    let s = &config.station.sensors;
    let identity = &board_ctx.identity;
    let names: Vec<&String> = s.accel_channels.iter().chain(&s.gyro_channels).collect();
    let mut index = [0usize; 6];
    let mut conversion = [Conversion {
        offset_v: 0.0,
        gain: 1.0,
        reading_per_v: 1.0,
    }; 6];
    let mut u_offset_v = [0.0; 6];
    let mut u_gain = [0.0; 6];
    for (k, name) in names.iter().enumerate() {
        let i = identity
            .channel_names
            .iter()
            .position(|n| n == *name)
            .ok_or_else(|| RunError::BadData {
                step: STEP.into(),
                message: format!(
                    "sensor channel {name:?} (sensors.{}) is not on this board (it has {})",
                    if k < 3 {
                        "accel_channels"
                    } else {
                        "gyro_channels"
                    },
                    identity.channel_names.join(", ")
                ),
            })?;
        let c = channel_set
            .iter()
            .find(|c| c.index as usize == i)
            .ok_or_else(|| RunError::BadData {
                step: STEP.into(),
                message: format!(
                    "channel {name} has no channel calibration: run `--procedure channels` \
                     (or `full`) first"
                ),
            })?;
        index[k] = i;
        conversion[k] = Conversion {
            offset_v: c.offset_v,
            gain: c.gain,
            reading_per_v: if k < 3 {
                s.g_unit_mps2 / s.accel_v_per_g
            } else {
                1f64.to_radians() / s.gyro_v_per_deg_s
            },
        };
        u_offset_v[k] = c.offset_u_v;
        u_gain[k] = c.gain_u;
    }
    // The temperature channels ride along when the board has both (and they are not sensor
    // channels): their nominal volts are stored with each sample.
    let t = &config.station.thermal;
    let position = |name: &String| identity.channel_names.iter().position(|n| n == name);
    let temperature_index = position(&t.accel_temperature_channel)
        .zip(position(&t.gyro_temperature_channel))
        .map(|(a, g)| [a, g])
        .filter(|ag| ag.iter().all(|i| !index.contains(i)));
    let mut channels: Vec<usize> = index.to_vec();
    channels.extend(temperature_index.iter().flatten());
    channels.sort_unstable();
    channels.dedup();
    let slot_of = |i: usize| channels.iter().position(|&c| c == i).unwrap_or(0);
    let slot = index.map(slot_of);
    let temperature_slot = temperature_index.map(|ag| ag.map(slot_of));
    let mask = channels.iter().fold(0u32, |m, &i| m | (1 << i));
    let ctx = BoardContext {
        identity: identity.clone(),
        names: channels
            .iter()
            .map(|&i| identity.channel_names[i].clone())
            .collect(),
        channels,
        mask,
        cancel: board_ctx.cancel.clone(),
    };
    let r = &config.station.reference;
    let u_ref_rel = r.u_v / r.value_v;
    let triad = |o: usize| {
        ChannelUncertainty::from_channels(
            std::array::from_fn(|i| u_offset_v[o + i]),
            std::array::from_fn(|i| conversion[o + i].gain),
            std::array::from_fn(|i| u_gain[o + i]),
            std::array::from_fn(|i| conversion[o + i].reading_per_v),
            u_ref_rel,
        )
    };
    Ok(SensorChannels {
        ctx,
        slot,
        conversion,
        accel_uncertainty: triad(0),
        gyro_uncertainty: triad(3),
        temperature_slot,
    })
}

/// What one step recorded: its accumulator, its samples and, per sample, the nominal volts
/// of the temperature channels (empty without them).
pub(super) struct StepRecording {
    pub(super) acc: SegmentAccumulator,
    pub(super) samples: Vec<[f64; 6]>,
    pub(super) temperature_v: Vec<[f64; 2]>,
}

/// Moves the rig for `step` and records it.
pub(super) async fn record_step(
    board: &mut dyn Board,
    rig: &mut dyn Rig,
    ch: &SensorChannels,
    step: &Step,
    config: &SensorsConfig,
    max_lost_fraction: f64,
    progress: &dyn Progress,
) -> Result<StepRecording, RunError> {
    let describe = rig.describe();
    let rig_error = |e| RunError::Rig {
        step: step.name.clone(),
        rig: describe.clone(),
        source: e,
    };
    rig.position(&step.orientation).await.map_err(rig_error)?;
    if let Some(rate) = &step.rate {
        rig.rotate(rate).await.map_err(rig_error)?;
    }
    // A static step records its dwell; a rate step whole revolutions at the commanded rate.
    let n = match &step.rate {
        Some(rate) => config.rate_samples(rate.rate_rad_s.to_degrees()),
        None => config.dwell_samples(),
    };
    let mut acc = SegmentAccumulator::for_segment(
        &step.spec,
        f64::from(config.sample_rate_hz),
        config.dwell_samples() as u64,
    );
    let mut samples = Vec::with_capacity(n);
    let mut temperature_v = Vec::with_capacity(if ch.temperature_slot.is_some() { n } else { 0 });
    let what = Stream {
        step: &step.name,
        input: InputSource::Sensor,
        settle: config.settle_samples,
        samples: n,
        max_lost_fraction,
    };
    stream(board, &ch.ctx, &what, progress, &mut |_, volts| {
        let row: [f64; 6] = std::array::from_fn(|k| {
            let c = ch.conversion[k];
            (volts[ch.slot[k]] - c.offset_v) / c.gain * c.reading_per_v
        });
        acc.push(
            &Vector3::new(row[0], row[1], row[2]),
            &Vector3::new(row[3], row[4], row[5]),
        );
        samples.push(row);
        if let Some(slot) = ch.temperature_slot {
            temperature_v.push(slot.map(|i| volts[i]));
        }
        Ok(())
    })
    .await?;
    if step.rate.is_some() {
        rig.stop().await.map_err(rig_error)?;
    }
    Ok(StepRecording {
        acc,
        samples,
        temperature_v,
    })
}

/// Records `sensors.allan_pilot_s` at the first step's position and fits the IEEE 952 model
/// of every axis (`procedures::allan`); `None` for an axis too short or too quiet to fit.
#[allow(clippy::too_many_arguments)]
pub(super) async fn allan_pilot(
    board: &mut dyn Board,
    rig: &mut dyn Rig,
    ch: &SensorChannels,
    first: &Step,
    s: &SensorsConfig,
    max_lost_fraction: f64,
    progress: &dyn Progress,
    log: &mut RunLog,
) -> Result<[Option<NoiseTerms>; 6], RunError> {
    const STEP: &str = "allan pilot";
    let describe = rig.describe();
    rig.position(&first.orientation)
        .await
        .map_err(|e| RunError::Rig {
            step: STEP.into(),
            rig: describe,
            source: e,
        })?;
    let rate_hz = f64::from(s.sample_rate_hz);
    let mut builders = (0..6)
        .map(|k| SumsBuilder::new(rate_hz, k))
        .collect::<Result<Vec<_>, _>>()
        .map_err(RunError::procedure(STEP))?;
    let what = Stream {
        step: STEP,
        input: InputSource::Sensor,
        settle: s.settle_samples,
        samples: (s.allan_pilot_s * rate_hz).round() as usize,
        max_lost_fraction,
    };
    stream(board, &ch.ctx, &what, progress, &mut |_, volts| {
        for (k, b) in builders.iter_mut().enumerate() {
            let c = ch.conversion[k];
            b.push((volts[ch.slot[k]] - c.offset_v) / c.gain * c.reading_per_v)
                .map_err(RunError::procedure(STEP))?;
        }
        Ok(())
    })
    .await?;
    let mut out: [Option<NoiseTerms>; 6] = Default::default();
    for (k, b) in builders.into_iter().enumerate() {
        let unit = if k < 3 { "m/s²" } else { "rad/s" };
        let sums = b.finish().map_err(RunError::procedure(STEP))?;
        let terms = analyze_sums(&sums, unit, 0.95).terms;
        let axis = format!(
            "{} {}",
            if k < 3 { "accel" } else { "gyro" },
            strapcal_procedures::sensor::AXIS_NAMES[k % 3]
        );
        let message = terms.as_ref().map_or_else(
            || "too short for an Allan fit: white-noise averaging".to_owned(),
            |t| {
                format!(
                    "Allan minimum {:.3e} {unit} at τ = {:.3} s; model σ_A({} s) = {:.3e} {unit}",
                    t.minimum_adev,
                    t.minimum_tau_s,
                    s.dwell_s,
                    t.model_adev(s.dwell_s)
                )
            },
        );
        log.event(STEP, Some(&axis), "noise", message);
        out[k] = terms;
    }
    Ok(out)
}

pub(super) fn check_face(
    acc: &SegmentAccumulator,
    step: &Step,
    stillness: &StillnessConfig,
) -> Result<(), RunError> {
    if !step.spec.is_static() {
        return Ok(());
    }
    let f = Vector3::from_fn(|i, _| acc.stats()[i].mean());
    check_orientation(&f, &step.spec.down_block(), stillness).map_err(|source| {
        RunError::WrongOrientation {
            step: step.name.clone(),
            source,
        }
    })
}
