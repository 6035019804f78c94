//! Writes: devices, runs, measurements, events, and finishing a run.

use sqlx::{Sqlite, Transaction};

use super::lease::{DEFAULT_LEASE_EXPIRY, RunLease};
use super::{
    DeviceInfo, MeasurementRecord, NewCoefficientSet, NewRun, NewSensorSet, RunEvent, RunOutcome,
    RunStatus, StorageError, Store, now_text, timestamp_text,
};

impl Store {
    /// Records `device`, or refreshes its firmware version, channel names and ADC description
    /// (its `first_seen` is kept).
    pub async fn upsert_device(&self, device: &DeviceInfo) -> Result<(), StorageError> {
        let channel_names = serde_json::to_string(&device.channel_names).map_err(|e| {
            StorageError::InvalidRecord {
                what: format!("channel names of device {}", device.serial),
                problem: e.to_string(),
            }
        })?;
        if let Some(stored) = self.stored_serial(&device.serial).await?
            && stored != device.serial
        {
            return Err(StorageError::SerialCaseConflict {
                serial: device.serial.clone(),
                stored,
            });
        }
        let now = now_text();
        sqlx::query(
            "INSERT INTO devices (serial, first_seen, firmware_version, channel_names, adc_bits,
                                  adc_full_scale_v, updated_at)
             VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?2)
             ON CONFLICT (serial) DO UPDATE SET
                 firmware_version = excluded.firmware_version,
                 channel_names = excluded.channel_names,
                 adc_bits = excluded.adc_bits,
                 adc_full_scale_v = excluded.adc_full_scale_v,
                 updated_at = excluded.updated_at",
        )
        .bind(device.serial.as_str())
        .bind(now)
        .bind(&device.firmware_version)
        .bind(channel_names)
        .bind(i64::from(device.adc_bits))
        .bind(device.adc_full_scale_v)
        .execute(&self.pool)
        .await
        .map_err(|e| StorageError::query(format!("upserting device {}", device.serial), e))?;
        Ok(())
    }

    /// Starts a run with status `running` held by this process with the default lease
    /// ([`RunLease::this_process`] with [`DEFAULT_LEASE_EXPIRY`]) and returns its id.
    pub async fn begin_run(&self, run: &NewRun) -> Result<i64, StorageError> {
        self.begin_run_with_lease(run, &RunLease::this_process(DEFAULT_LEASE_EXPIRY))
            .await
    }

    /// Starts a run with status `running` held by `lease` and returns its id. The holder
    /// renews the lease with [`Store::heartbeat`] until it finishes the run.
    pub async fn begin_run_with_lease(
        &self,
        run: &NewRun,
        lease: &RunLease,
    ) -> Result<i64, StorageError> {
        let now = chrono::Utc::now();
        let result = sqlx::query_scalar::<_, i64>(
            "INSERT INTO runs (serial, procedure, started_at, status, station_id, operator,
                               config_toml, reference_instrument, reference_certificate,
                               reference_value_v, reference_u_v, software_version, board,
                               lease_host, lease_pid, heartbeat_at, lease_expires_at)
             VALUES (?, ?, ?, 'running', ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)
             RETURNING id",
        )
        .bind(run.serial.as_str())
        .bind(&run.procedure)
        .bind(timestamp_text(run.started_at))
        .bind(&run.station_id)
        .bind(&run.operator)
        .bind(&run.config_toml)
        .bind(&run.reference.instrument)
        .bind(&run.reference.certificate)
        .bind(run.reference.value_v)
        .bind(run.reference.u_v)
        .bind(&run.software_version)
        .bind(&run.board)
        .bind(&lease.host)
        .bind(i64::from(lease.pid))
        .bind(timestamp_text(now))
        .bind(timestamp_text(lease.expires_after(now)))
        .fetch_one(&self.pool)
        .await;
        match result {
            Ok(id) => Ok(id),
            Err(sqlx::Error::Database(e)) if e.is_foreign_key_violation() => {
                Err(StorageError::UnknownDevice {
                    serial: run.serial.clone(),
                })
            }
            Err(e) => Err(StorageError::query(
                format!("beginning a run for {}", run.serial),
                e,
            )),
        }
    }

    /// Appends `items` to running run `run_id`, all or none.
    pub async fn add_measurements(
        &self,
        run_id: i64,
        items: &[MeasurementRecord],
    ) -> Result<(), StorageError> {
        for item in items {
            check_measurement(run_id, item)?;
        }
        let action = || format!("inserting measurements of run {run_id}");
        let mut tx = self.begin_write(&action).await?;
        require_running(&mut tx, run_id, "adding measurements").await?;
        for item in items {
            sqlx::query(
                "INSERT INTO measurements (run_id, step, channel, name, value, unit, u,
                                           lower_limit, upper_limit, verdict)
                 VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            )
            .bind(run_id)
            .bind(&item.step)
            .bind(&item.channel)
            .bind(&item.name)
            .bind(item.value)
            .bind(&item.unit)
            .bind(item.u)
            .bind(item.lower_limit)
            .bind(item.upper_limit)
            .bind(&item.verdict)
            .execute(&mut *tx)
            .await
            .map_err(|e| StorageError::query(action(), e))?;
        }
        tx.commit()
            .await
            .map_err(|e| StorageError::query(action(), e))
    }

    /// Appends `event` to run `run_id` with its own time [`RunEvent::at`] (when it happened,
    /// not when it is stored; normalized to UTC with microseconds). Events may be added after
    /// the run finished (e.g. link statistics at disconnect). A time that is not RFC 3339 is
    /// refused with [`StorageError::InvalidRecord`].
    pub async fn add_event(&self, run_id: i64, event: &RunEvent) -> Result<(), StorageError> {
        let at = chrono::DateTime::parse_from_rfc3339(&event.at).map_err(|e| {
            StorageError::InvalidRecord {
                what: format!("{} event of run {run_id}", event.kind),
                problem: format!("time {:?} is not RFC 3339: {e}", event.at),
            }
        })?;
        let result = sqlx::query(
            "INSERT INTO run_events (run_id, at, step, channel, kind, message)
             VALUES (?, ?, ?, ?, ?, ?)",
        )
        .bind(run_id)
        .bind(timestamp_text(at.with_timezone(&chrono::Utc)))
        .bind(&event.step)
        .bind(&event.channel)
        .bind(&event.kind)
        .bind(&event.message)
        .execute(&self.pool)
        .await;
        match result {
            Ok(_) => Ok(()),
            Err(sqlx::Error::Database(e)) if e.is_foreign_key_violation() => {
                Err(StorageError::UnknownRun { run_id })
            }
            Err(e) => Err(StorageError::query(
                format!("adding a {} event to run {run_id}", event.kind),
                e,
            )),
        }
    }

    /// Ends running run `run_id` with `outcome`, in one transaction.
    ///
    /// `Passed` stores its coefficient set and makes it the device's current set of that kind,
    /// returning the set id; `PassedSensors` stores its optional channel set and every sensor
    /// set, makes each current for its kind and returns the channel set's id (if any);
    /// `PassedThermal` stores the thermal set and makes it current (returns `None`);
    /// `Failed` and `Aborted` record the reason and leave the current sets alone. Every set
    /// is checked before anything is written ([`StorageError::InvalidRecord`] naming the run,
    /// the kind and the field). A run that is not running is refused with
    /// [`StorageError::RunNotRunning`].
    pub async fn finish_run(
        &self,
        run_id: i64,
        outcome: RunOutcome,
    ) -> Result<Option<i64>, StorageError> {
        match &outcome {
            RunOutcome::Passed(set) => check_coefficient_set(run_id, set)?,
            RunOutcome::PassedSensors { channel, sensors } => {
                if let Some(set) = channel {
                    check_coefficient_set(run_id, set)?;
                }
                check_sensor_sets(run_id, channel.is_some(), sensors)?;
            }
            RunOutcome::PassedThermal(set) => super::thermal::check_thermal_set(run_id, set)?,
            _ => {}
        }
        let action = || format!("finishing run {run_id}");
        let mut tx = self.begin_write(&action).await?;
        let serial = require_running(&mut tx, run_id, "finishing it").await?;
        let now = now_text();
        let (status, reason, set_id) = match &outcome {
            RunOutcome::Passed(set) => {
                let set_id = insert_coefficient_set(&mut tx, run_id, &serial, set, &now).await?;
                (RunStatus::Passed, None, Some(set_id))
            }
            RunOutcome::PassedSensors { channel, sensors } => {
                let set_id = match channel {
                    Some(set) => {
                        Some(insert_coefficient_set(&mut tx, run_id, &serial, set, &now).await?)
                    }
                    None => None,
                };
                for set in sensors {
                    insert_sensor_set(&mut tx, run_id, &serial, set, &now).await?;
                }
                (RunStatus::Passed, None, set_id)
            }
            RunOutcome::PassedThermal(set) => {
                super::thermal::insert_thermal_set(&mut tx, run_id, &serial, set, &now).await?;
                (RunStatus::Passed, None, None)
            }
            RunOutcome::Measured => (RunStatus::Passed, None, None),
            RunOutcome::Failed { reason } => (RunStatus::Failed, Some(reason.as_str()), None),
            RunOutcome::Aborted { reason } => (RunStatus::Aborted, Some(reason.as_str()), None),
        };
        sqlx::query("UPDATE runs SET status = ?, reason = ?, ended_at = ? WHERE id = ?")
            .bind(status)
            .bind(reason)
            .bind(&now)
            .bind(run_id)
            .execute(&mut *tx)
            .await
            .map_err(|e| StorageError::query(action(), e))?;
        tx.commit()
            .await
            .map_err(|e| StorageError::query(action(), e))?;
        Ok(set_id)
    }

    /// Begins a write transaction that takes the write lock at once, so that concurrent
    /// writers queue on the busy timeout instead of failing on a lock upgrade.
    pub(super) async fn begin_write(
        &self,
        action: &(dyn Fn() -> String + Sync),
    ) -> Result<Transaction<'static, Sqlite>, StorageError> {
        self.pool
            .begin_with("BEGIN IMMEDIATE")
            .await
            .map_err(|e| StorageError::query(action(), e))
    }
}

/// Checks that run `run_id` exists and is running; returns its serial (as stored).
pub(super) async fn require_running(
    tx: &mut Transaction<'static, Sqlite>,
    run_id: i64,
    action: &'static str,
) -> Result<String, StorageError> {
    let row: Option<(String, RunStatus)> =
        sqlx::query_as("SELECT serial, status FROM runs WHERE id = ?")
            .bind(run_id)
            .fetch_optional(&mut **tx)
            .await
            .map_err(|e| StorageError::query(format!("reading run {run_id}"), e))?;
    match row {
        None => Err(StorageError::UnknownRun { run_id }),
        Some((serial, RunStatus::Running)) => Ok(serial),
        Some((_, status)) => Err(StorageError::RunNotRunning {
            run_id,
            status,
            action,
        }),
    }
}

/// Inserts `set` as produced by run `run_id` and makes it current; returns its id.
async fn insert_coefficient_set(
    tx: &mut Transaction<'static, Sqlite>,
    run_id: i64,
    serial: &str,
    set: &NewCoefficientSet,
    now: &str,
) -> Result<i64, StorageError> {
    let action = || format!("storing the {} coefficient set of run {run_id}", set.kind);
    let set_id = sqlx::query_scalar::<_, i64>(
        "INSERT INTO coefficient_sets (run_id, serial, kind, created_at)
         VALUES (?, ?, ?, ?) RETURNING id",
    )
    .bind(run_id)
    .bind(serial)
    .bind(&set.kind)
    .bind(now)
    .fetch_one(&mut **tx)
    .await
    .map_err(|e| StorageError::query(action(), e))?;
    for channel in &set.channels {
        let rows = [
            ("offset", channel.offset_v, "V", channel.offset_u_v),
            ("gain", channel.gain, "1", channel.gain_u),
        ];
        for (coefficient, value, unit, u) in rows {
            sqlx::query(
                "INSERT INTO coefficients (set_id, channel_index, channel_name, coefficient,
                                           value, unit, u)
                 VALUES (?, ?, ?, ?, ?, ?, ?)",
            )
            .bind(set_id)
            .bind(i64::from(channel.index))
            .bind(&channel.name)
            .bind(coefficient)
            .bind(value)
            .bind(unit)
            .bind(u)
            .execute(&mut **tx)
            .await
            .map_err(|e| StorageError::query(action(), e))?;
        }
    }
    sqlx::query(
        "INSERT INTO current_coefficients (serial, kind, set_id) VALUES (?, ?, ?)
         ON CONFLICT (serial, kind) DO UPDATE SET set_id = excluded.set_id",
    )
    .bind(serial)
    .bind(&set.kind)
    .bind(set_id)
    .execute(&mut **tx)
    .await
    .map_err(|e| StorageError::query(action(), e))?;
    Ok(set_id)
}

/// Inserts sensor set `set` as produced by run `run_id`, with its parameter rows, and makes it
/// current for its kind; returns its id.
async fn insert_sensor_set(
    tx: &mut Transaction<'static, Sqlite>,
    run_id: i64,
    serial: &str,
    set: &NewSensorSet,
    now: &str,
) -> Result<i64, StorageError> {
    let kind = set.kind();
    let action = || format!("storing the {kind} set of run {run_id}");
    let estimate = match set {
        NewSensorSet::Accelerometer(view) => serde_json::to_string(view),
        NewSensorSet::Gyro(view) => serde_json::to_string(view),
    }
    .map_err(|e| StorageError::InvalidRecord {
        what: format!("{kind} set of run {run_id}"),
        problem: e.to_string(),
    })?;
    let set_id = sqlx::query_scalar::<_, i64>(
        "INSERT INTO sensor_sets (run_id, serial, kind, created_at, estimate)
         VALUES (?, ?, ?, ?, ?) RETURNING id",
    )
    .bind(run_id)
    .bind(serial)
    .bind(kind)
    .bind(now)
    .bind(estimate)
    .fetch_one(&mut **tx)
    .await
    .map_err(|e| StorageError::query(action(), e))?;
    // The channel set the fit was made against: the device's current one (in a `full` run,
    // the run's own set, made current just before).
    sqlx::query(
        "INSERT INTO sensor_set_channel_sets (set_id, channel_set_id)
         VALUES (?, (SELECT set_id FROM current_coefficients WHERE serial = ? AND kind = ?))",
    )
    .bind(set_id)
    .bind(serial)
    .bind(super::read::CHANNEL_KIND)
    .execute(&mut **tx)
    .await
    .map_err(|e| StorageError::query(action(), e))?;
    for (idx, p) in set.parameters().iter().enumerate() {
        sqlx::query(
            "INSERT INTO sensor_parameters (set_id, idx, name, unit, value, u)
             VALUES (?, ?, ?, ?, ?, ?)",
        )
        .bind(set_id)
        .bind(idx as i64)
        .bind(&p.name)
        .bind(&p.unit)
        .bind(p.value)
        .bind(p.u)
        .execute(&mut **tx)
        .await
        .map_err(|e| StorageError::query(action(), e))?;
    }
    sqlx::query(
        "INSERT INTO current_sensor_sets (serial, kind, set_id) VALUES (?, ?, ?)
         ON CONFLICT (serial, kind) DO UPDATE SET set_id = excluded.set_id",
    )
    .bind(serial)
    .bind(kind)
    .bind(set_id)
    .execute(&mut **tx)
    .await
    .map_err(|e| StorageError::query(action(), e))?;
    Ok(set_id)
}

/// Checks the sensor sets of a passing run: at most one per kind, at least one set in all
/// (else the outcome is [`RunOutcome::Measured`]), each estimate storable.
fn check_sensor_sets(
    run_id: i64,
    has_channel: bool,
    sensors: &[NewSensorSet],
) -> Result<(), StorageError> {
    if sensors.is_empty() && !has_channel {
        return Err(StorageError::InvalidRecord {
            what: format!("outcome of run {run_id}"),
            problem: "PassedSensors without any set (a run without coefficients is Measured)"
                .into(),
        });
    }
    for (i, set) in sensors.iter().enumerate() {
        let what = || format!("{} set of run {run_id}", set.kind());
        if sensors[..i].iter().any(|other| other.kind() == set.kind()) {
            return Err(StorageError::InvalidRecord {
                what: what(),
                problem: "given twice (one set per kind and run)".into(),
            });
        }
        set.check().map_err(|problem| StorageError::InvalidRecord {
            what: what(),
            problem,
        })?;
    }
    Ok(())
}

/// SQLite stores NaN as NULL and JSON has no infinities: refuse non-finite numbers up front.
fn check_measurement(run_id: i64, item: &MeasurementRecord) -> Result<(), StorageError> {
    let numbers = [
        ("value", Some(item.value)),
        ("u", Some(item.u)),
        ("lower_limit", item.lower_limit),
        ("upper_limit", item.upper_limit),
    ];
    for (field, number) in numbers {
        if number.is_some_and(|x| !x.is_finite()) {
            return Err(StorageError::InvalidRecord {
                what: format!("measurement {:?} of run {run_id}", item.name),
                problem: format!("{field} is not finite"),
            });
        }
    }
    if let Some(verdict) = &item.verdict
        && !matches!(verdict.as_str(), "pass" | "marginal" | "fail")
    {
        return Err(StorageError::InvalidRecord {
            what: format!("measurement {:?} of run {run_id}", item.name),
            problem: format!("verdict {verdict:?} is not pass, marginal or fail"),
        });
    }
    Ok(())
}

fn check_coefficient_set(run_id: i64, set: &NewCoefficientSet) -> Result<(), StorageError> {
    let what = || format!("{} coefficient set of run {run_id}", set.kind);
    if set.kind.is_empty() || set.channels.is_empty() {
        return Err(StorageError::InvalidRecord {
            what: what(),
            problem: "a coefficient set needs a kind and at least one channel".into(),
        });
    }
    for channel in &set.channels {
        let numbers = [
            channel.offset_v,
            channel.offset_u_v,
            channel.gain,
            channel.gain_u,
        ];
        if numbers.iter().any(|x| !x.is_finite()) {
            return Err(StorageError::InvalidRecord {
                what: what(),
                problem: format!("channel {} has a non-finite coefficient", channel.index),
            });
        }
    }
    let mut indices: Vec<u32> = set.channels.iter().map(|c| c.index).collect();
    indices.sort_unstable();
    if let Some(pair) = indices.windows(2).find(|pair| pair[0] == pair[1]) {
        return Err(StorageError::InvalidRecord {
            what: what(),
            problem: format!("channel index {} appears twice", pair[0]),
        });
    }
    Ok(())
}
