//! Calibration certificate sign-offs: an engineer authorizes the certificate of a passed run
//! once (`certificate_signoffs`, one row per run), with the SHA-256 of the stored sets the
//! engineer signed; the audit row (`certificate.signoff`) goes in the same `BEGIN IMMEDIATE`
//! transaction. Also the ids of a run's sensor sets, which the certificate lists as its
//! record ids.

use serde::Serialize;

use super::users::{NewAudit, commit, insert_audit};
use super::{StorageError, Store, now_text};

/// A stored sign-off.
#[derive(Debug, Clone, PartialEq, Serialize, sqlx::FromRow)]
pub struct SignOff {
    /// The run whose certificate was authorized.
    pub run_id: i64,
    /// The certificate number signed.
    pub certificate_number: String,
    /// The audit actor that signed: `user:erin` or `token:3`.
    pub signed_by: String,
    /// The signer's role (always `engineer`).
    pub signed_role: String,
    /// When (RFC 3339 UTC, microseconds).
    pub signed_at: String,
    /// The SHA-256 (lower-case hex) of the stored sets the signer authorized.
    pub sha256: String,
}

/// What [`Store::sign_certificate`] did.
#[derive(Debug, Clone, PartialEq)]
pub enum SignOffOutcome {
    /// Signed now.
    Signed(SignOff),
    /// The certificate was already signed: the earlier sign-off, unchanged.
    AlreadySigned(SignOff),
}

/// Columns of [`SignOff`].
const SIGNOFF_SELECT: &str = "SELECT run_id, certificate_number, signed_by, signed_role, \
     signed_at, sha256 FROM certificate_signoffs WHERE run_id = ?";

impl Store {
    /// The sign-off of run `run_id`'s certificate, if it was signed.
    pub async fn certificate_signoff(&self, run_id: i64) -> Result<Option<SignOff>, StorageError> {
        sqlx::query_as(SIGNOFF_SELECT)
            .bind(run_id)
            .fetch_optional(&self.reader)
            .await
            .map_err(|e| {
                StorageError::query(
                    format!("reading the certificate sign-off of run {run_id}"),
                    e,
                )
            })
    }

    /// Records that `actor` (an engineer) authorized certificate `certificate_number` of run
    /// `run_id`, whose stored sets hash to `sha256`, with its audit row. A second sign-off of
    /// the same run changes nothing and returns the first. The run must exist and have
    /// passed (a trigger refuses any other: [`StorageError`]).
    pub async fn sign_certificate(
        &self,
        run_id: i64,
        certificate_number: &str,
        sha256: &str,
        actor: &str,
    ) -> Result<SignOffOutcome, StorageError> {
        let action = || format!("signing off the certificate of run {run_id}");
        let mut tx = self.begin_write(&action).await?;
        let existing: Option<SignOff> = sqlx::query_as(SIGNOFF_SELECT)
            .bind(run_id)
            .fetch_optional(&mut *tx)
            .await
            .map_err(|e| StorageError::query(action(), e))?;
        if let Some(existing) = existing {
            return Ok(SignOffOutcome::AlreadySigned(existing));
        }
        let signoff = SignOff {
            run_id,
            certificate_number: certificate_number.to_owned(),
            signed_by: actor.to_owned(),
            signed_role: crate::auth::Role::Engineer.as_str().to_owned(),
            signed_at: now_text(),
            sha256: sha256.to_owned(),
        };
        sqlx::query(
            "INSERT INTO certificate_signoffs
                 (run_id, certificate_number, signed_by, signed_role, signed_at, sha256)
             VALUES (?, ?, ?, ?, ?, ?)",
        )
        .bind(run_id)
        .bind(&signoff.certificate_number)
        .bind(&signoff.signed_by)
        .bind(&signoff.signed_role)
        .bind(&signoff.signed_at)
        .bind(&signoff.sha256)
        .execute(&mut *tx)
        .await
        .map_err(|e| StorageError::query(action(), e))?;
        let audit = NewAudit::new(actor, "certificate.signoff", format!("run:{run_id}"))
            .with_detail(serde_json::json!({
                "certificate": certificate_number,
                "sha256": sha256,
            }));
        insert_audit(&mut tx, &audit, &action).await?;
        commit(tx, &action).await?;
        Ok(SignOffOutcome::Signed(signoff))
    }

    /// The ids of the sensor sets run `run_id` produced, as `(kind, id)` sorted by kind.
    pub async fn run_sensor_set_ids(
        &self,
        run_id: i64,
    ) -> Result<Vec<(String, i64)>, StorageError> {
        sqlx::query_as("SELECT kind, id FROM sensor_sets WHERE run_id = ? ORDER BY kind")
            .bind(run_id)
            .fetch_all(&self.reader)
            .await
            .map_err(|e| {
                StorageError::query(format!("reading the sensor set ids of run {run_id}"), e)
            })
    }
}
