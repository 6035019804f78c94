//! A production-size database on demand (`strapcal dev populate`): real template runs cloned
//! by SQL for many simulated devices.
//!
//! The benchmark of the HTTP server needs a database the size of a factory's (10⁶ devices)
//! that anyone can rebuild. Running 10⁶ mock calibrations would take days, so a few real mock
//! runs are stored first (the *templates*) and their rows are copied with
//! `INSERT … SELECT` for each new device: the run, its measurements and events, its channel
//! coefficient set with its coefficients, its accelerometer and gyro sets with their
//! parameters, and the devices' current-set pointers. Every copy goes through the schema's
//! triggers like a real run: the run is inserted `running`, its results are added, then it
//! is finished with the template's status, all in one transaction per batch of devices.
//!
//! Not copied: the raw recordings (`sensor_segments`, noise chunks; megabytes per run), so
//! `strapcal export` of a cloned run finds no samples. Copies keep the template's values
//! bit for bit (so the NVM views agree with the current sets); only the serials, the ids and
//! the times differ. Times are shifted: device *i* of *N* is first calibrated at
//! now − 3 years + (*i*/*N*)·3 years, so serial order is creation order, and its further
//! runs follow at random gaps of 1 h … 30 days (never after now).

use sqlx::{Connection, QueryBuilder, Sqlite, SqliteConnection};

use super::{StorageError, Store};

/// Devices per transaction unless told otherwise.
pub const DEFAULT_BATCH_DEVICES: u64 = 10_000;

/// Digits of a populated serial: `SIM-0000001` … `SIM-9999999`.
pub const SERIAL_DIGITS: usize = 7;

/// Most devices one database can be populated with (the 7-digit serials).
pub const MAX_POPULATED_DEVICES: u64 = 9_999_999;

/// How far back the first populated device was calibrated, in microseconds (3 years).
const SPAN_US: i64 = 3 * 365 * 86_400 * 1_000_000;

/// The populated serial with number `index` (`SIM-0000042`).
pub fn populated_serial(index: u64) -> String {
    format!("SIM-{index:0width$}", width = SERIAL_DIGITS)
}

/// What [`Store::populate_from_templates`] builds.
#[derive(Debug, Clone)]
pub struct PopulateSpec {
    /// Number of the first new device's serial (1 for an empty database).
    pub first_index: u64,
    /// New devices.
    pub devices: u64,
    /// Mean runs per device (≥ 1): each device gets ⌊K⌋ or ⌊K⌋ + 1 runs, the latter with
    /// probability K − ⌊K⌋.
    pub runs_per_device: f64,
    /// Every `full_every`-th device (by serial number) has a `full` template run as its last
    /// run, the others only channel runs; 0: never.
    pub full_every: u64,
    /// Seed of the run counts and time gaps.
    pub seed: u64,
    /// Devices per transaction.
    pub batch_devices: u64,
    /// The stored channel-calibration run every other run is copied from.
    pub channel_template: i64,
    /// The stored `full` run (channel and sensor sets), if any.
    pub full_template: Option<i64>,
}

/// Progress of a populate: devices done so far and in all.
#[derive(Debug, Clone, Copy)]
pub struct PopulateProgress {
    /// Devices stored so far.
    pub done: u64,
    /// Devices to store.
    pub total: u64,
}

/// What one template run has, to number its copies' sets.
#[derive(Debug, Clone, Copy)]
struct Template {
    run_id: i64,
    started_us: i64,
    channel_set: bool,
    accelerometer: bool,
    gyro: bool,
}

/// One row of the per-batch plan (`temp.populate_plan`): one new run.
struct PlanRow {
    serial: String,
    run_id: i64,
    template: i64,
    start_us: i64,
    delta_us: i64,
    channel_set: Option<i64>,
    accelerometer: Option<i64>,
    gyro: Option<i64>,
    /// The device's first run (its `devices` row is made from it).
    first: bool,
    /// Start of the device's last run (its `updated_at`).
    device_updated_us: i64,
}

/// splitmix64: a small, seeded, well-mixed generator (no dependency for a dev tool).
struct SplitMix(u64);

impl SplitMix {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    fn unit(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// SQL text of the stored timestamp (RFC 3339, microseconds, `Z`) of the Unix time `us` (µs).
fn format_us(us: &str) -> String {
    format!(
        "(strftime('%Y-%m-%dT%H:%M:%S', ({us}) / 1000000, 'unixepoch') \
         || printf('.%06dZ', ({us}) % 1000000))"
    )
}

/// SQL text of the stored timestamp `column` moved by `p.delta_us` (NULL stays NULL). Exact
/// to the microsecond: the seconds through `unixepoch`, the fraction as text.
fn shifted(column: &str) -> String {
    format_us(&format!(
        "unixepoch(substr({column}, 1, 19)) * 1000000 + CAST(substr({column}, 21, 6) AS INTEGER) \
         + p.delta_us"
    ))
}

/// Unix microseconds of a stored timestamp.
fn parse_us(text: &str) -> Result<i64, StorageError> {
    chrono::DateTime::parse_from_rfc3339(text)
        .map(|t| t.timestamp_micros())
        .map_err(|e| StorageError::Corrupt {
            what: format!("timestamp {text:?}"),
            problem: e.to_string(),
        })
}

impl Store {
    /// Number of devices in the database.
    pub async fn device_count(&self) -> Result<i64, StorageError> {
        sqlx::query_scalar("SELECT COUNT(*) FROM devices")
            .fetch_one(&self.pool)
            .await
            .map_err(|e| StorageError::query("counting devices", e))
    }

    /// The highest populated serial number (`SIM-` and 7 digits) in the database, 0 if none.
    pub async fn last_populated_index(&self) -> Result<u64, StorageError> {
        let serial: Option<String> = sqlx::query_scalar(
            "SELECT max(serial) FROM devices
             WHERE serial GLOB 'SIM-[0-9][0-9][0-9][0-9][0-9][0-9][0-9]'",
        )
        .fetch_one(&self.pool)
        .await
        .map_err(|e| StorageError::query("finding the last populated serial", e))?;
        Ok(serial.and_then(|s| s[4..].parse().ok()).unwrap_or(0))
    }

    /// Rows of every table a populate writes (and of the raw-recording tables it does not),
    /// in schema order.
    pub async fn table_counts(&self) -> Result<Vec<(&'static str, i64)>, StorageError> {
        const TABLES: [&str; 12] = [
            "devices",
            "runs",
            "measurements",
            "run_events",
            "coefficient_sets",
            "coefficients",
            "current_coefficients",
            "sensor_sets",
            "sensor_parameters",
            "current_sensor_sets",
            "sensor_segments",
            "noise_recordings",
        ];
        let mut counts = Vec::with_capacity(TABLES.len());
        for table in TABLES {
            let count: i64 =
                sqlx::query_scalar(sqlx::AssertSqlSafe(format!("SELECT COUNT(*) FROM {table}")))
                    .fetch_one(&self.pool)
                    .await
                    .map_err(|e| StorageError::query(format!("counting {table}"), e))?;
            counts.push((table, count));
        }
        Ok(counts)
    }

    /// Adds `spec.devices` devices `SIM-<first_index>` … by copying the template runs (see the
    /// module docs), `spec.batch_devices` per transaction, calling `progress` after each.
    ///
    /// The templates must have passed. One connection does all the work with
    /// `PRAGMA synchronous = OFF` (restored afterwards): a crash may lose the last batches,
    /// never break the schema's rules, which the triggers check row by row.
    pub async fn populate_from_templates(
        &self,
        spec: &PopulateSpec,
        mut progress: impl FnMut(PopulateProgress),
    ) -> Result<(), StorageError> {
        if spec.devices == 0
            || spec.first_index == 0
            || spec.first_index + spec.devices - 1 > MAX_POPULATED_DEVICES
            || !(spec.runs_per_device.is_finite() && spec.runs_per_device >= 1.0)
            || spec.batch_devices == 0
        {
            return Err(StorageError::InvalidRecord {
                what: "populate request".into(),
                problem: format!(
                    "need 1 ≤ devices, serials ≤ {MAX_POPULATED_DEVICES}, runs per device ≥ 1 \
                     and a batch ≥ 1 (got {} devices from {}, {} runs each, batch {})",
                    spec.devices, spec.first_index, spec.runs_per_device, spec.batch_devices
                ),
            });
        }
        let action = || "populating the database".to_owned();
        let mut conn = self
            .pool
            .acquire()
            .await
            .map_err(|e| StorageError::query(action(), e))?;
        let channel = template(&mut conn, spec.channel_template).await?;
        let full = match spec.full_template {
            Some(id) => Some(template(&mut conn, id).await?),
            None => None,
        };
        let synchronous: i64 = sqlx::query_scalar("PRAGMA synchronous")
            .fetch_one(&mut *conn)
            .await
            .map_err(|e| StorageError::query(action(), e))?;
        let cache_size: i64 = sqlx::query_scalar("PRAGMA cache_size")
            .fetch_one(&mut *conn)
            .await
            .map_err(|e| StorageError::query(action(), e))?;
        for pragma in [
            "PRAGMA synchronous = OFF",
            "PRAGMA cache_size = -262144",
            "PRAGMA temp_store = MEMORY",
            "CREATE TEMP TABLE IF NOT EXISTS populate_plan (
                 serial TEXT NOT NULL, run_id INTEGER PRIMARY KEY, template INTEGER NOT NULL,
                 start_us INTEGER NOT NULL, delta_us INTEGER NOT NULL, channel_set INTEGER,
                 accelerometer INTEGER, gyro INTEGER, first INTEGER NOT NULL,
                 device_updated_us INTEGER NOT NULL)",
        ] {
            sqlx::query(pragma)
                .execute(&mut *conn)
                .await
                .map_err(|e| StorageError::query(action(), e))?;
        }
        let result = populate_batches(&mut conn, spec, channel, full, &mut progress).await;
        // Back to the pool as it came out, even after an error.
        let restore = [
            format!("PRAGMA synchronous = {synchronous}"),
            format!("PRAGMA cache_size = {cache_size}"),
            "DROP TABLE IF EXISTS temp.populate_plan".to_owned(),
        ];
        for statement in restore {
            sqlx::query(sqlx::AssertSqlSafe(statement))
                .execute(&mut *conn)
                .await
                .map_err(|e| StorageError::query(action(), e))?;
        }
        result
    }
}

/// Reads what template run `run_id` has; it must exist and have passed.
async fn template(conn: &mut SqliteConnection, run_id: i64) -> Result<Template, StorageError> {
    let action = || format!("reading template run {run_id}");
    let row: Option<(String, String, bool, bool, bool)> = sqlx::query_as(
        "SELECT started_at, status,
                EXISTS (SELECT 1 FROM coefficient_sets WHERE run_id = r.id),
                EXISTS (SELECT 1 FROM sensor_sets WHERE run_id = r.id AND kind = 'accelerometer'),
                EXISTS (SELECT 1 FROM sensor_sets WHERE run_id = r.id AND kind = 'gyro')
         FROM runs r WHERE id = ?",
    )
    .bind(run_id)
    .fetch_optional(&mut *conn)
    .await
    .map_err(|e| StorageError::query(action(), e))?;
    let Some((started_at, status, channel_set, accelerometer, gyro)) = row else {
        return Err(StorageError::UnknownRun { run_id });
    };
    if status != "passed" {
        return Err(StorageError::InvalidRecord {
            what: format!("template run {run_id}"),
            problem: format!("it is {status}; only a passed run can be copied"),
        });
    }
    Ok(Template {
        run_id,
        started_us: parse_us(&started_at)?,
        channel_set,
        accelerometer,
        gyro,
    })
}

/// Next free id of `table` (inside the write transaction, so no other writer takes it).
async fn next_id(conn: &mut SqliteConnection, table: &str) -> Result<i64, StorageError> {
    sqlx::query_scalar(sqlx::AssertSqlSafe(format!(
        "SELECT COALESCE(max(id), 0) + 1 FROM {table}"
    )))
    .fetch_one(&mut *conn)
    .await
    .map_err(|e| StorageError::query(format!("numbering new rows of {table}"), e))
}

async fn populate_batches(
    conn: &mut SqliteConnection,
    spec: &PopulateSpec,
    channel: Template,
    full: Option<Template>,
    progress: &mut impl FnMut(PopulateProgress),
) -> Result<(), StorageError> {
    let now_us = chrono::Utc::now().timestamp_micros();
    let mut rng = SplitMix(spec.seed);
    let statements = batch_statements();
    let mut done = 0;
    while done < spec.devices {
        let count = spec.batch_devices.min(spec.devices - done);
        let first = spec.first_index + done;
        let action = || format!("populating devices {first} … {}", first + count - 1);
        let mut tx = conn
            .begin_with("BEGIN IMMEDIATE")
            .await
            .map_err(|e| StorageError::query(action(), e))?;
        let mut ids = [
            next_id(&mut tx, "runs").await?,
            next_id(&mut tx, "coefficient_sets").await?,
            next_id(&mut tx, "sensor_sets").await?,
        ];
        let mut plan = Vec::new();
        for index in first..first + count {
            plan_device(
                spec, index, now_us, channel, full, &mut rng, &mut ids, &mut plan,
            );
        }
        sqlx::query("DELETE FROM temp.populate_plan")
            .execute(&mut *tx)
            .await
            .map_err(|e| StorageError::query(action(), e))?;
        // 10 binds per row; SQLite takes up to 32 766 per statement.
        for chunk in plan.chunks(1000) {
            let mut insert = QueryBuilder::<Sqlite>::new(
                "INSERT INTO temp.populate_plan (serial, run_id, template, start_us, delta_us, \
                 channel_set, accelerometer, gyro, first, device_updated_us) ",
            );
            insert.push_values(chunk, |mut b, row| {
                b.push_bind(row.serial.clone())
                    .push_bind(row.run_id)
                    .push_bind(row.template)
                    .push_bind(row.start_us)
                    .push_bind(row.delta_us)
                    .push_bind(row.channel_set)
                    .push_bind(row.accelerometer)
                    .push_bind(row.gyro)
                    .push_bind(row.first)
                    .push_bind(row.device_updated_us);
            });
            insert
                .build()
                .execute(&mut *tx)
                .await
                .map_err(|e| StorageError::query(action(), e))?;
        }
        for statement in &statements {
            sqlx::query(sqlx::AssertSqlSafe(statement.as_str()))
                .execute(&mut *tx)
                .await
                .map_err(|e| StorageError::query(action(), e))?;
        }
        tx.commit()
            .await
            .map_err(|e| StorageError::query(action(), e))?;
        done += count;
        progress(PopulateProgress {
            done,
            total: spec.devices,
        });
    }
    Ok(())
}

/// Appends the runs of device `index` to `plan`, numbering them from `ids` (runs, channel
/// sets, sensor sets).
#[allow(clippy::too_many_arguments)]
fn plan_device(
    spec: &PopulateSpec,
    index: u64,
    now_us: i64,
    channel: Template,
    full: Option<Template>,
    rng: &mut SplitMix,
    ids: &mut [i64; 3],
    plan: &mut Vec<PlanRow>,
) {
    let whole = spec.runs_per_device.floor();
    let runs = whole as u64 + u64::from(rng.unit() < spec.runs_per_device - whole);
    let end = spec.first_index + spec.devices;
    // Over the span, in serial order across this populate, leaving the last hour free.
    let fraction = (index - spec.first_index) as f64 / (end - spec.first_index) as f64;
    let first_us = now_us - SPAN_US + (fraction * (SPAN_US - 3_600_000_000) as f64) as i64;
    let mut starts = Vec::with_capacity(runs as usize);
    let mut at = first_us;
    for j in 0..runs {
        if j > 0 {
            // 1 h … 30 days later.
            at += 3_600_000_000 + (rng.unit() * (30.0 * 86_400e6 - 3_600e6)) as i64;
        }
        let latest = now_us - (runs - j) as i64 * 60_000_000;
        starts.push(at.min(latest));
    }
    let serial = populated_serial(index);
    let device_updated_us = *starts.last().expect("at least one run");
    let wants_full = spec.full_every > 0 && index.is_multiple_of(spec.full_every);
    for (j, &start_us) in starts.iter().enumerate() {
        let last = j + 1 == starts.len();
        let template = match full {
            Some(full) if last && wants_full => full,
            _ => channel,
        };
        let mut take = |has: bool, slot: usize| {
            has.then(|| {
                let id = ids[slot];
                ids[slot] += 1;
                id
            })
        };
        let channel_set = take(template.channel_set, 1);
        let accelerometer = take(template.accelerometer, 2);
        let gyro = take(template.gyro, 2);
        plan.push(PlanRow {
            serial: serial.clone(),
            run_id: ids[0],
            template: template.run_id,
            start_us,
            delta_us: start_us - template.started_us,
            channel_set,
            accelerometer,
            gyro,
            first: j == 0,
            device_updated_us,
        });
        ids[0] += 1;
    }
}

/// The statements that turn `temp.populate_plan` into devices, running runs, their results,
/// finished runs and current pointers, in the order the triggers require.
fn batch_statements() -> Vec<String> {
    let mut s = Vec::new();
    s.push(format!(
        "INSERT INTO devices (serial, first_seen, firmware_version, channel_names, adc_bits,
                              adc_full_scale_v, updated_at)
         SELECT p.serial, {}, d.firmware_version, d.channel_names, d.adc_bits,
                d.adc_full_scale_v, {}
         FROM populate_plan p JOIN runs t ON t.id = p.template JOIN devices d ON d.serial = t.serial
         WHERE p.first ORDER BY p.run_id",
        format_us("p.start_us"),
        format_us("p.device_updated_us"),
    ));
    s.push(format!(
        "INSERT INTO runs (id, serial, procedure, started_at, status, station_id, operator,
                           config_toml, reference_instrument, reference_certificate,
                           reference_value_v, reference_u_v, software_version, board,
                           lease_host, lease_pid, heartbeat_at, lease_expires_at,
                           nvm_state, nvm_contents)
         SELECT p.run_id, p.serial, t.procedure, {}, 'running', t.station_id, t.operator,
                t.config_toml, t.reference_instrument, t.reference_certificate,
                t.reference_value_v, t.reference_u_v, t.software_version, t.board,
                t.lease_host, t.lease_pid, {}, {}, t.nvm_state, t.nvm_contents
         FROM populate_plan p JOIN runs t ON t.id = p.template ORDER BY p.run_id",
        format_us("p.start_us"),
        shifted("t.heartbeat_at"),
        shifted("t.lease_expires_at"),
    ));
    s.push(
        "INSERT INTO measurements (run_id, step, channel, name, value, unit, u, lower_limit,
                                   upper_limit, verdict)
         SELECT p.run_id, m.step, m.channel, m.name, m.value, m.unit, m.u, m.lower_limit,
                m.upper_limit, m.verdict
         FROM populate_plan p JOIN measurements m ON m.run_id = p.template
         ORDER BY p.run_id, m.id"
            .to_owned(),
    );
    s.push(format!(
        "INSERT INTO run_events (run_id, at, step, channel, kind, message)
         SELECT p.run_id, {}, e.step, e.channel, e.kind, e.message
         FROM populate_plan p JOIN run_events e ON e.run_id = p.template
         ORDER BY p.run_id, e.id",
        shifted("e.at"),
    ));
    s.push(format!(
        "INSERT INTO coefficient_sets (id, run_id, serial, kind, created_at)
         SELECT p.channel_set, p.run_id, p.serial, cs.kind, {}
         FROM populate_plan p JOIN coefficient_sets cs ON cs.run_id = p.template
         WHERE p.channel_set IS NOT NULL ORDER BY p.channel_set",
        shifted("cs.created_at"),
    ));
    s.push(
        "INSERT INTO coefficients (set_id, channel_index, channel_name, coefficient, value, unit, u)
         SELECT p.channel_set, c.channel_index, c.channel_name, c.coefficient, c.value, c.unit, c.u
         FROM populate_plan p JOIN coefficient_sets cs ON cs.run_id = p.template
         JOIN coefficients c ON c.set_id = cs.id
         WHERE p.channel_set IS NOT NULL
         ORDER BY p.channel_set, c.channel_index, c.coefficient"
            .to_owned(),
    );
    let sensor_id = "CASE ss.kind WHEN 'accelerometer' THEN p.accelerometer ELSE p.gyro END";
    s.push(format!(
        "INSERT INTO sensor_sets (id, run_id, serial, kind, created_at, estimate)
         SELECT {sensor_id}, p.run_id, p.serial, ss.kind, {}, ss.estimate
         FROM populate_plan p JOIN sensor_sets ss ON ss.run_id = p.template
         ORDER BY 1",
        shifted("ss.created_at"),
    ));
    s.push(format!(
        "INSERT INTO sensor_parameters (set_id, idx, name, unit, value, u)
         SELECT {sensor_id}, sp.idx, sp.name, sp.unit, sp.value, sp.u
         FROM populate_plan p JOIN sensor_sets ss ON ss.run_id = p.template
         JOIN sensor_parameters sp ON sp.set_id = ss.id
         ORDER BY 1, sp.idx"
    ));
    // The templates' sensor sets come from a `full` run: fitted against its own channel set.
    s.push(format!(
        "INSERT INTO sensor_set_channel_sets (set_id, channel_set_id)
         SELECT {sensor_id}, p.channel_set
         FROM populate_plan p JOIN sensor_sets ss ON ss.run_id = p.template
         ORDER BY 1"
    ));
    s.push(format!(
        "UPDATE runs SET status = t.status, reason = t.reason, ended_at = {}
         FROM populate_plan p JOIN runs t ON t.id = p.template
         WHERE runs.id = p.run_id",
        shifted("t.ended_at"),
    ));
    // The templates passed, so each device's newest set of a kind is its current one.
    s.push(
        "INSERT INTO current_coefficients (serial, kind, set_id)
         SELECT p.serial, cs.kind, max(p.channel_set)
         FROM populate_plan p JOIN coefficient_sets cs ON cs.run_id = p.template
         WHERE p.channel_set IS NOT NULL GROUP BY p.serial, cs.kind"
            .to_owned(),
    );
    s.push(format!(
        "INSERT INTO current_sensor_sets (serial, kind, set_id)
         SELECT p.serial, ss.kind, max({sensor_id})
         FROM populate_plan p JOIN sensor_sets ss ON ss.run_id = p.template
         GROUP BY p.serial, ss.kind"
    ));
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn serials_are_zero_padded_so_text_order_is_number_order() {
        assert_eq!(populated_serial(42), "SIM-0000042");
        assert!(populated_serial(999) < populated_serial(1000));
    }

    #[test]
    fn timestamps_round_trip_to_the_microsecond() {
        assert_eq!(
            parse_us("2026-12-16T09:00:20.390109Z").unwrap() % 1_000_000,
            390_109
        );
    }
}
