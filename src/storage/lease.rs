//! Run leases: who holds a running run, its heartbeat, and recovery of runs whose station died.
//!
//! A running run is held by one station process (host and pid, fixed when the run begins).
//! The holder renews the lease with [`Store::heartbeat`] (every
//! [`DEFAULT_HEARTBEAT_INTERVAL`] by default) and each renewal moves `lease_expires_at` to
//! the heartbeat time plus the lease expiry. A process that is killed (`kill -9`, a crash, a
//! power cut) stops renewing: once its lease has expired, the next station start
//! ([`Store::interrupt_expired_runs`], called by `strapcal calibrate` and `strapcal serve`)
//! marks the run `interrupted`, keeping its partial measurements and events, so nothing
//! shows a dead run as running and it can never become current. A run held by a process of
//! this host that no longer exists (no `/proc/<pid>`) is interrupted at once, without waiting
//! for its lease to expire. A run whose lease is still live and whose holder may be alive
//! (another station process on the same database, or on another host) is left alone.

use std::time::Duration;

use super::{RunStatus, StorageError, Store, timestamp_text};

/// How long a lease lasts without a heartbeat, unless configured (`[lease] expiry_s`).
pub const DEFAULT_LEASE_EXPIRY: Duration = Duration::from_secs(10);

/// How often a station renews the leases of its runs, unless configured
/// (`[lease] heartbeat_s`).
pub const DEFAULT_HEARTBEAT_INTERVAL: Duration = Duration::from_secs(2);

/// Who holds a run and for how long each renewal lasts.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunLease {
    /// Host name of the station process.
    pub host: String,
    /// Its process id.
    pub pid: u32,
    /// How long the lease lasts after each heartbeat.
    pub expiry: Duration,
}

impl RunLease {
    /// A lease held by this process on this host.
    pub fn this_process(expiry: Duration) -> Self {
        Self {
            host: this_host(),
            pid: std::process::id(),
            expiry,
        }
    }

    /// When a lease renewed at `now` expires.
    pub(super) fn expires_after(
        &self,
        now: chrono::DateTime<chrono::Utc>,
    ) -> chrono::DateTime<chrono::Utc> {
        let expiry = chrono::Duration::from_std(self.expiry).unwrap_or(chrono::Duration::MAX);
        now.checked_add_signed(expiry)
            .unwrap_or(chrono::DateTime::<chrono::Utc>::MAX_UTC)
    }
}

/// A run [`Store::interrupt_expired_runs`] marked `interrupted`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct InterruptedRun {
    /// The run.
    pub run_id: i64,
    /// Its device.
    pub serial: String,
    /// The reason stored with it.
    pub reason: String,
}

#[derive(sqlx::FromRow)]
struct ExpiredRow {
    id: i64,
    serial: String,
    started_at: String,
    lease_host: Option<String>,
    lease_pid: Option<i64>,
    heartbeat_at: Option<String>,
    lease_expires_at: Option<String>,
}

impl Store {
    /// Renews the lease of running run `run_id` held with `lease`: heartbeat now, expiry
    /// `lease.expiry` later. Refused with [`StorageError::RunNotRunning`] once the run is no
    /// longer running (finished, or interrupted by another station because this process
    /// stalled past its lease).
    pub async fn heartbeat(&self, run_id: i64, lease: &RunLease) -> Result<(), StorageError> {
        let now = chrono::Utc::now();
        let action = || format!("renewing the lease of run {run_id}");
        let updated = sqlx::query(
            "UPDATE runs SET heartbeat_at = ?, lease_expires_at = ?
             WHERE id = ? AND status = 'running'",
        )
        .bind(timestamp_text(now))
        .bind(timestamp_text(lease.expires_after(now)))
        .bind(run_id)
        .execute(&self.pool)
        .await
        .map_err(|e| StorageError::query(action(), e))?;
        if updated.rows_affected() == 1 {
            return Ok(());
        }
        let status: Option<RunStatus> = sqlx::query_scalar("SELECT status FROM runs WHERE id = ?")
            .bind(run_id)
            .fetch_optional(&self.pool)
            .await
            .map_err(|e| StorageError::query(action(), e))?;
        Err(match status {
            None => StorageError::UnknownRun { run_id },
            Some(status) => StorageError::RunNotRunning {
                run_id,
                status,
                action: "renewing its lease",
            },
        })
    }

    /// Marks every running run whose lease expired before now (or that has no lease: begun
    /// before leases existed) `interrupted`, in one transaction, and returns them. Their
    /// measurements, events and recordings are kept; the end time is the last heartbeat (the
    /// last moment the run was known alive), else the start; the reason names the lease
    /// holder and when the lease expired. Runs with a live lease are left alone.
    pub async fn interrupt_expired_runs(&self) -> Result<Vec<InterruptedRun>, StorageError> {
        let action = || "interrupting runs whose station stopped".to_owned();
        let mut tx = self.begin_write(&action).await?;
        let now = timestamp_text(chrono::Utc::now());
        let rows: Vec<ExpiredRow> = sqlx::query_as(
            "SELECT id, serial, started_at, lease_host, lease_pid, heartbeat_at, lease_expires_at
             FROM runs
             WHERE status = 'running'
             ORDER BY id",
        )
        .fetch_all(&mut *tx)
        .await
        .map_err(|e| StorageError::query(action(), e))?;
        let host_here = this_host();
        let mut interrupted = Vec::with_capacity(rows.len());
        for row in rows {
            let expired = row
                .lease_expires_at
                .as_deref()
                .is_none_or(|t| t < now.as_str());
            let gone = match (&row.lease_host, row.lease_pid) {
                (Some(host), Some(pid)) => *host == host_here && process_is_gone(pid),
                _ => false,
            };
            if !expired && !gone {
                continue;
            }
            let reason = match (&row.lease_host, row.lease_pid, &row.lease_expires_at) {
                (Some(host), Some(pid), Some(_)) if gone => format!(
                    "station stopped without finishing the run (its process, pid {pid} on host \
                     {host}, is gone)"
                ),
                (Some(host), Some(pid), Some(expired)) => format!(
                    "station stopped without finishing the run (lease of pid {pid} on host \
                     {host} expired at {expired})"
                ),
                _ => "station stopped without finishing the run (begun before run leases \
                      existed; found running at a station start)"
                    .to_owned(),
            };
            let ended_at = row.heartbeat_at.as_deref().unwrap_or(&row.started_at);
            sqlx::query(
                "UPDATE runs SET status = 'interrupted', reason = ?, ended_at = ?
                 WHERE id = ? AND status = 'running'",
            )
            .bind(&reason)
            .bind(ended_at)
            .bind(row.id)
            .execute(&mut *tx)
            .await
            .map_err(|e| StorageError::query(action(), e))?;
            tracing::warn!(run_id = row.id, serial = %row.serial, "run interrupted: {reason}");
            interrupted.push(InterruptedRun {
                run_id: row.id,
                serial: row.serial,
                reason,
            });
        }
        tx.commit()
            .await
            .map_err(|e| StorageError::query(action(), e))?;
        Ok(interrupted)
    }
}

/// Whether process `pid` of this host is known to be gone: no `/proc/<pid>` (Linux). Never
/// this process; elsewhere than Linux nothing is known, and only the lease's expiry counts. A
/// reused pid reads as alive, so the run waits for its lease to expire: the safe side.
fn process_is_gone(pid: i64) -> bool {
    if !cfg!(target_os = "linux") || pid == i64::from(std::process::id()) || pid <= 0 {
        return false;
    }
    if !std::path::Path::new("/proc/self").exists() {
        return false;
    }
    // Gone: no such process, or one that has died and waits to be reaped (state Z or X).
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Err(_) => true,
        Ok(stat) => stat
            .rsplit_once(')')
            .and_then(|(_, rest)| rest.trim_start().chars().next())
            .is_some_and(|state| matches!(state, 'Z' | 'X')),
    }
}

/// This machine's host name (Linux: the kernel's; else `$HOSTNAME`; else `"localhost"`).
fn this_host() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .ok()
        .map(|s| s.trim().to_owned())
        .filter(|s| !s.is_empty())
        .or_else(|| std::env::var("HOSTNAME").ok().filter(|s| !s.is_empty()))
        .unwrap_or_else(|| "localhost".to_owned())
}
