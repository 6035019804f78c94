//! The block's calibrated model as it goes into its NVM: built from the device's current
//! stored sets (`docs/nvm.md`), with the consistency rule that the sensor-level sets were
//! fitted against the channel set written with them.
//!
//! Three hops for a coefficient: computed in `procedures` (the fits), stored by `storage`
//! (the sets), put into the image here, and written into the block by
//! `strapcal_drivers::nvm::transfer` (station step `station::model_write`).

pub mod export;

use strapcal_drivers::ChannelCoefficients;
use strapcal_drivers::nvm::{
    AccelSection, AxisMap, BlockModel, GyroSection, ImageError, Metadata, Pendulosity, SetKind,
    SetReference, TemperatureRole, TemperatureTransfer, ThermalGroup, ThermalPolynomial,
    ThermalTarget,
};
use strapcal_procedures::thermal::ThermalModel;

use crate::config::Config;
use crate::storage::{ModelSources, StoredSetId, ThermalGroupView};

/// Why no image can be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ModelImageError {
    /// The device has no channel set.
    #[error("{serial} has no channel set: run `--procedure channels` (or `full`) first")]
    NoChannelSet {
        /// The serial.
        serial: String,
    },
    /// A sensor-level set was fitted against another channel set than the current one.
    #[error(
        "the {kind} set of run {set_run} was fitted against {fitted}, but the channel set to be \
         written is set {channel_set} (run {channel_run}): a stale combination, refused. \
         Recalibrate the {kind}s (`--procedure {procedure}` or `full`) on this channel set"
    )]
    Stale {
        /// `accelerometer` or `gyro`.
        kind: &'static str,
        /// The set's run.
        set_run: i64,
        /// What it was fitted against, in words.
        fitted: String,
        /// The channel set to be written.
        channel_set: i64,
        /// Its run.
        channel_run: i64,
        /// The procedure that recalibrates it.
        procedure: &'static str,
    },
    /// A channel the configuration names is not in the channel set.
    #[error("{what} {name:?} is not a calibrated channel of this block (it has {channels})")]
    UnknownChannel {
        /// Which setting.
        what: &'static str,
        /// The channel name.
        name: String,
        /// The channels it has.
        channels: String,
    },
    /// A thermal parameter the image layout has no place for.
    #[error(
        "thermal set of run {run}: parameter {name:?} of the {group} model has no place in the NVM image"
    )]
    ThermalParameter {
        /// The thermal set's run.
        run: i64,
        /// The group.
        group: &'static str,
        /// The parameter.
        name: String,
    },
    /// The image could not be encoded.
    #[error(transparent)]
    Image(#[from] ImageError),
}

/// Who builds the image: the station's id and strapcal's version, for the metadata.
#[derive(Debug, Clone)]
pub struct Builder<'a> {
    /// The station configuration (sensor channel names and nominal scales, temperature
    /// channels and their nominal transfer).
    pub config: &'a Config,
    /// strapcal's version, e.g. `strapcal 0.1.0`.
    pub software_version: String,
}

impl Builder<'_> {
    /// The model of the device's current sets. Refuses a sensor set fitted against another
    /// channel set than the current one ([`ModelImageError::Stale`]).
    pub fn build(&self, sources: &ModelSources) -> Result<BlockModel, ModelImageError> {
        let c = &sources.coefficients;
        let serial = c.serial.to_string();
        let Some(channel_set) = &sources.channel_set else {
            return Err(ModelImageError::NoChannelSet { serial });
        };
        let mut records = c.channels.clone();
        records.sort_by_key(|r| r.index);
        let names: Vec<String> = records.iter().map(|r| r.name.clone()).collect();
        let position = |what: &'static str, name: &String| {
            names
                .iter()
                .position(|n| n == name)
                .map(|i| i as u8)
                .ok_or_else(|| ModelImageError::UnknownChannel {
                    what,
                    name: name.clone(),
                    channels: names.join(", "),
                })
        };
        let s = &self.config.station.sensors;
        let mut axes = AxisMap {
            channel: [0; 6],
            units_per_v: [0.0; 6],
        };
        for k in 0..3 {
            axes.channel[k] = position("sensors.accel_channels", &s.accel_channels[k])?;
            axes.units_per_v[k] = s.g_unit_mps2 / s.accel_v_per_g;
            axes.channel[3 + k] = position("sensors.gyro_channels", &s.gyro_channels[k])?;
            axes.units_per_v[3 + k] = 1f64.to_radians() / s.gyro_v_per_deg_s;
        }
        // The consistency rule: a sensor set is written only with the channel set it was
        // fitted against.
        let check =
            |kind: &'static str, procedure, set: Option<(i64, Option<i64>, Option<i64>)>| {
                let Some((set_run, fitted_set, fitted_run)) = set else {
                    return Ok(());
                };
                if fitted_set == Some(channel_set.set_id) {
                    return Ok(());
                }
                Err(ModelImageError::Stale {
                    kind,
                    set_run,
                    fitted: match (fitted_set, fitted_run) {
                        (Some(id), Some(run)) => format!("channel set {id} (run {run})"),
                        (Some(id), None) => format!("channel set {id}"),
                        _ => "no recorded channel set".to_owned(),
                    },
                    channel_set: channel_set.set_id,
                    channel_run: channel_set.run_id,
                    procedure,
                })
            };
        let accel_view = c.accelerometer.as_ref();
        let gyro_view = c.gyro.as_ref();
        check(
            "accelerometer",
            "accel",
            accel_view.map(|v| (v.run_id, v.channel_set_id, v.channel_run_id)),
        )?;
        check(
            "gyro",
            "gyro",
            gyro_view.map(|v| (v.run_id, v.channel_set_id, v.channel_run_id)),
        )?;
        let accelerometers = accel_view.map(|v| {
            let e = &v.estimate;
            AccelSection {
                bias_mps2: e.bias_mps2,
                scale_misalignment: e.scale_misalignment,
                pendulosity: e.pendulosity_s2_per_m.map(|chi_s2_per_m| Pendulosity {
                    chi_s2_per_m,
                    perpendicular_axis: cyclic_perpendicular_axes(),
                }),
            }
        });
        let gyros = gyro_view.map(|v| GyroSection {
            bias_rad_s: v.estimate.bias_rad_s,
            scale_misalignment: v.estimate.scale_misalignment,
            g_sensitivity_rad_s_per_mps2: v.estimate.g_sensitivity_rad_s_per_mps2,
        });
        let t = &self.config.station.thermal;
        let mut temperature_sensors = Vec::new();
        let mut thermal = Vec::new();
        match &c.thermal {
            Some(record) => {
                let set = &record.set;
                for sensor in &set.temperature_sensors {
                    let role = if sensor.role == "gyros" {
                        TemperatureRole::Gyros
                    } else {
                        TemperatureRole::Accelerometers
                    };
                    let p = &sensor.calibration;
                    temperature_sensors.push(TemperatureTransfer {
                        role,
                        channel: position("thermal temperature sensor", &sensor.channel)?,
                        calibrated: true,
                        v0_v: p.v0_v,
                        coefficients: p.coefficients.clone(),
                        range_v: p.range_v,
                    });
                }
                let groups = [
                    (
                        &set.accelerometer,
                        ThermalTarget::Accelerometers,
                        TemperatureRole::Accelerometers,
                    ),
                    (&set.gyro, ThermalTarget::Gyros, TemperatureRole::Gyros),
                    (
                        &set.channels,
                        ThermalTarget::Channels,
                        TemperatureRole::Accelerometers,
                    ),
                ];
                for (view, target, index) in groups {
                    let base = match target {
                        ThermalTarget::Accelerometers => accelerometers.is_some(),
                        ThermalTarget::Gyros => gyros.is_some(),
                        ThermalTarget::Channels => true,
                    };
                    if base {
                        thermal.push(thermal_group(view, target, index, &names, record.run_id)?);
                    }
                }
            }
            None => {
                for (role, name) in [
                    (
                        TemperatureRole::Accelerometers,
                        &t.accel_temperature_channel,
                    ),
                    (TemperatureRole::Gyros, &t.gyro_temperature_channel),
                ] {
                    if let Ok(channel) = position("thermal temperature channel", name) {
                        temperature_sensors.push(TemperatureTransfer {
                            role,
                            channel,
                            calibrated: false,
                            v0_v: t.sensor_offset_v,
                            coefficients: vec![0.0, 1.0 / t.sensor_v_per_c],
                            range_v: [
                                -t.sensor_offset_v.abs() - 10.0,
                                t.sensor_offset_v.abs() + 10.0,
                            ],
                        });
                    }
                }
            }
        }
        let reference = |kind, id: &Option<StoredSetId>| {
            id.as_ref().map(|s| SetReference {
                kind,
                set_id: s.set_id,
                run_id: s.run_id,
                sha256: s.sha256,
            })
        };
        let sets: Vec<SetReference> = [
            reference(SetKind::Channels, &sources.channel_set),
            reference(SetKind::Accelerometers, &sources.accelerometer_set),
            reference(SetKind::Gyros, &sources.gyro_set),
            reference(SetKind::Thermal, &sources.thermal_set),
        ]
        .into_iter()
        .flatten()
        .collect();
        // The newest set's run and time.
        let mut newest = (c.run_id, c.calibrated_at.clone());
        for (run, at) in [
            accel_view.map(|v| (v.run_id, &v.calibrated_at)),
            gyro_view.map(|v| (v.run_id, &v.calibrated_at)),
            c.thermal.as_ref().map(|t| (t.run_id, &t.calibrated_at)),
        ]
        .into_iter()
        .flatten()
        {
            if run > newest.0 {
                newest = (run, at.clone());
            }
        }
        Ok(BlockModel {
            channels: records
                .iter()
                .map(|r| ChannelCoefficients {
                    offset_v: r.offset_v,
                    gain: r.gain,
                })
                .collect(),
            axes,
            accelerometers,
            gyros,
            thermal,
            temperature_sensors,
            metadata: Metadata {
                serial,
                station_id: self.config.station.station_id.clone(),
                software_version: self.software_version.clone(),
                calibrated_at: newest.1,
                run_id: newest.0,
                sets,
            },
        })
    }
}

/// strapcal's version as the metadata carries it.
pub fn software_version() -> String {
    format!("strapcal {}", env!("CARGO_PKG_VERSION"))
}

/// ⊥(i) of the pendulosity terms: the station fits them with the cyclic axes
/// (`sensors.accel_model = "pendulosity"`: X → Y, Y → Z, Z → X).
fn cyclic_perpendicular_axes() -> [u8; 3] {
    match strapcal_procedures::sensor::AccelModel::PENDULOSITY_CYCLIC {
        strapcal_procedures::sensor::AccelModel::WithPendulosity { perpendicular_axis } => {
            perpendicular_axis.map(|a| a as u8)
        }
        _ => [1, 2, 0],
    }
}

/// One thermal group of the image from a stored model: every parameter by name to its
/// target (`docs/nvm.md` §3.5).
fn thermal_group(
    view: &ThermalGroupView,
    target: ThermalTarget,
    index: TemperatureRole,
    channel_names: &[String],
    run: i64,
) -> Result<ThermalGroup, ModelImageError> {
    let model: &ThermalModel = &view.model;
    let count = target.target_count(channel_names.len());
    let mut polynomials = Vec::with_capacity(model.parameters.len());
    for p in &model.parameters {
        let t = (0..count)
            .find(|&t| target.target_name(t, channel_names).as_deref() == Some(p.name.as_str()))
            .ok_or_else(|| ModelImageError::ThermalParameter {
                run,
                group: target.name(),
                name: p.name.clone(),
            })?;
        polynomials.push(ThermalPolynomial {
            target: t as u16,
            coefficients: p.coefficients.clone(),
        });
    }
    polynomials.sort_by_key(|p| p.target);
    Ok(ThermalGroup {
        target,
        index,
        t0_c: model.t0_c,
        range_c: model.range_c,
        margin_c: model.margin_c,
        polynomials,
    })
}
