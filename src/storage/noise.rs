//! Noise runs in the database: the Allan/Hadamard curves and the IEEE 952 terms of every
//! channel (tables of `migrations/20261212150000_add_noise.sql`, rebuilt by
//! `20261216000200_noise_chunks.sql`), and the raw recording read whole (it is written and
//! streamed chunk by chunk in `noise_chunks.rs`).

use serde::{Deserialize, Serialize};
use strapcal_procedures::allan::{AllanPoint, ChannelNoise, DeviationKind, FitCheck};

use super::write::require_running;
use super::{StorageError, Store};

/// One channel of a noise run, as written.
#[derive(Debug, Clone)]
pub struct NoiseChannelRecord {
    /// Board channel index.
    pub channel_index: u32,
    /// Channel name.
    pub channel: String,
    /// `"zero"` or `"sensor"`.
    pub input: String,
    /// Volts per ADC code of the recording.
    pub volts_per_code: f64,
    /// Its analysis (of the recording already stored in chunks, `noise.samples` long).
    pub noise: ChannelNoise,
}

/// One IEEE 952 term as served.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NoiseTermView {
    /// Q, N, B, K or R.
    pub term: String,
    /// Value in `unit`.
    pub value: f64,
    /// Standard uncertainty in `unit`.
    pub u: f64,
    /// Unit, e.g. "V/√Hz".
    pub unit: String,
    /// The model fits and the term's coefficient C exceeds 2.576·u(C) (procedures'
    /// `allan::terms`).
    pub significant: bool,
}

/// One channel of a noise run as served by `GET /api/runs/{id}/noise`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NoiseChannelView {
    /// Board channel index.
    pub channel_index: u32,
    /// Channel name.
    pub channel: String,
    /// `"zero"` or `"sensor"`.
    pub input: String,
    /// Sample rate, Hz.
    pub rate_hz: f64,
    /// Samples recorded.
    pub samples: u64,
    /// Overlapping Allan deviation, V.
    pub allan: Vec<AllanPoint>,
    /// Overlapping Hadamard deviation, V.
    pub hadamard: Vec<AllanPoint>,
    /// Extracted terms (only the visible ones).
    pub terms: Vec<NoiseTermView>,
    /// Fitted σ²(τ) = Σ C_k τ^k, k = −2 … 2 (V²·s^−k), if there was a fit.
    pub model_coefficients: Option<[f64; 5]>,
    /// Whether that model fits the curve (`None` if there was no fit, or stored before the
    /// test existed).
    pub fit_check: Option<FitCheck>,
}

/// A noise run's raw recording, in volts.
#[derive(Debug, Clone, PartialEq)]
pub struct NoiseRecording {
    /// Channel names, in channel-index order.
    pub channels: Vec<String>,
    /// Sample rate, Hz.
    pub rate_hz: f64,
    /// Per channel, the samples in volts.
    pub volts: Vec<Vec<f64>>,
    /// False if the run ended before the recording did (kept, never analysed).
    pub complete: bool,
}

type ChannelRow = (
    i64,
    String,
    String,
    f64,
    i64,
    Option<String>,
    Option<String>,
);
type PointRow = (
    String,
    i64,
    f64,
    f64,
    Option<f64>,
    Option<f64>,
    i64,
    f64,
    Option<i64>,
);

impl Store {
    /// Stores the noise analysis of running run `run_id`, all or none, which marks its
    /// recording complete; every channel's recording must be stored with exactly
    /// `noise.samples` samples.
    pub async fn add_noise(
        &self,
        run_id: i64,
        channels: &[NoiseChannelRecord],
    ) -> Result<(), StorageError> {
        let action = || format!("storing the noise analysis of run {run_id}");
        let mut tx = self
            .pool
            .begin_with("BEGIN IMMEDIATE")
            .await
            .map_err(|e| StorageError::query(action(), e))?;
        require_running(&mut tx, run_id, "adding its noise analysis").await?;
        for c in channels {
            let stored: i64 = sqlx::query_scalar(
                "SELECT coalesce(sum(samples), 0) FROM noise_chunks
                 WHERE run_id = ? AND channel_index = ?",
            )
            .bind(run_id)
            .bind(i64::from(c.channel_index))
            .fetch_one(&mut *tx)
            .await
            .map_err(|e| StorageError::query(action(), e))?;
            if stored != c.noise.samples as i64 {
                return Err(StorageError::InvalidRecord {
                    what: format!("noise analysis of run {run_id} channel {}", c.channel),
                    problem: format!(
                        "it analyses {} samples but {stored} are stored",
                        c.noise.samples
                    ),
                });
            }
            let model = c
                .noise
                .terms
                .as_ref()
                .map(|t| serde_json::to_string(&t.model_coefficients).unwrap_or_default());
            let fit_check = c
                .noise
                .terms
                .as_ref()
                .and_then(|t| t.fit.as_ref())
                .map(|f| serde_json::to_string(f).unwrap_or_default());
            sqlx::query(
                "INSERT INTO noise_channels (run_id, channel_index, channel_name, input, rate_hz,
                                             samples, volts_per_code, model_coefficients,
                                             fit_check)
                 VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
            )
            .bind(run_id)
            .bind(i64::from(c.channel_index))
            .bind(&c.channel)
            .bind(&c.input)
            .bind(c.noise.allan.rate_hz)
            .bind(c.noise.samples as i64)
            .bind(c.volts_per_code)
            .bind(model)
            .bind(fit_check)
            .execute(&mut *tx)
            .await
            .map_err(|e| StorageError::query(action(), e))?;
            for curve in [&c.noise.allan, &c.noise.hadamard] {
                for p in &curve.points {
                    sqlx::query(
                        "INSERT INTO noise_curve_points (run_id, channel_index, kind, m, tau_s,
                                         dev, ci_low, ci_high, n_terms, edf, confidence,
                                         noise_alpha)
                         VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                    )
                    .bind(run_id)
                    .bind(i64::from(c.channel_index))
                    .bind(curve.kind.as_str())
                    .bind(p.m as i64)
                    .bind(p.tau_s)
                    .bind(p.dev)
                    .bind(p.ci_low.is_finite().then_some(p.ci_low))
                    .bind(p.ci_high.is_finite().then_some(p.ci_high))
                    .bind(p.n_terms as i64)
                    .bind(p.edf)
                    .bind(curve.confidence)
                    .bind(p.noise_alpha.map(i64::from))
                    .execute(&mut *tx)
                    .await
                    .map_err(|e| StorageError::query(action(), e))?;
                }
            }
            if let Some(terms) = &c.noise.terms {
                for (symbol, term) in terms.named() {
                    let Some(t) = term else { continue };
                    sqlx::query(
                        "INSERT INTO noise_terms (run_id, channel_index, term, value, u, unit,
                                                  significant)
                         VALUES (?, ?, ?, ?, ?, ?, ?)",
                    )
                    .bind(run_id)
                    .bind(i64::from(c.channel_index))
                    .bind(symbol)
                    .bind(t.value)
                    .bind(t.u)
                    .bind(&t.unit)
                    .bind(i64::from(t.significant))
                    .execute(&mut *tx)
                    .await
                    .map_err(|e| StorageError::query(action(), e))?;
                }
            }
        }
        tx.commit()
            .await
            .map_err(|e| StorageError::query(action(), e))
    }

    /// The noise analysis of run `run_id`, channel by channel (empty if it has none).
    pub async fn noise(&self, run_id: i64) -> Result<Vec<NoiseChannelView>, StorageError> {
        let action = || format!("reading the noise analysis of run {run_id}");
        let rows: Vec<ChannelRow> = sqlx::query_as(
            "SELECT channel_index, channel_name, input, rate_hz, samples, model_coefficients,
                    fit_check
             FROM noise_channels WHERE run_id = ? ORDER BY channel_index",
        )
        .bind(run_id)
        .fetch_all(&self.pool)
        .await
        .map_err(|e| StorageError::query(action(), e))?;
        let mut out = Vec::with_capacity(rows.len());
        for (index, channel, input, rate_hz, samples, model, fit_check) in rows {
            let points: Vec<PointRow> = sqlx::query_as(
                "SELECT kind, m, tau_s, dev, ci_low, ci_high, n_terms, edf, noise_alpha
                 FROM noise_curve_points WHERE run_id = ? AND channel_index = ?
                 ORDER BY kind, m",
            )
            .bind(run_id)
            .bind(index)
            .fetch_all(&self.pool)
            .await
            .map_err(|e| StorageError::query(action(), e))?;
            let (mut allan, mut hadamard) = (Vec::new(), Vec::new());
            for (kind, m, tau_s, dev, lo, hi, n_terms, edf, alpha) in points {
                let p = AllanPoint {
                    m: m as usize,
                    tau_s,
                    dev,
                    ci_low: lo.unwrap_or(f64::NAN),
                    ci_high: hi.unwrap_or(f64::NAN),
                    n_terms: n_terms as usize,
                    edf,
                    noise_alpha: alpha.and_then(|a| i32::try_from(a).ok()),
                };
                if kind == DeviationKind::Allan.as_str() {
                    allan.push(p);
                } else {
                    hadamard.push(p);
                }
            }
            let terms: Vec<(String, f64, f64, String, i64)> = sqlx::query_as(
                "SELECT term, value, u, unit, significant FROM noise_terms
                 WHERE run_id = ? AND channel_index = ?
                 ORDER BY instr('QNBKR', term)",
            )
            .bind(run_id)
            .bind(index)
            .fetch_all(&self.pool)
            .await
            .map_err(|e| StorageError::query(action(), e))?;
            let model_coefficients = match model {
                None => None,
                Some(text) => {
                    Some(
                        serde_json::from_str(&text).map_err(|e| StorageError::Corrupt {
                            what: format!("noise model of run {run_id} channel {channel}"),
                            problem: e.to_string(),
                        })?,
                    )
                }
            };
            let fit_check = match fit_check {
                None => None,
                Some(text) => {
                    Some(
                        serde_json::from_str(&text).map_err(|e| StorageError::Corrupt {
                            what: format!("noise fit check of run {run_id} channel {channel}"),
                            problem: e.to_string(),
                        })?,
                    )
                }
            };
            out.push(NoiseChannelView {
                channel_index: index as u32,
                channel,
                input,
                rate_hz,
                samples: samples as u64,
                allan,
                hadamard,
                terms: terms
                    .into_iter()
                    .map(|(term, value, u, unit, significant)| NoiseTermView {
                        term,
                        value,
                        u,
                        unit,
                        significant: significant != 0,
                    })
                    .collect(),
                model_coefficients,
                fit_check,
            });
        }
        Ok(out)
    }

    /// The raw recording of noise run `run_id`, in volts, whole in memory (see
    /// `crate::noise_export` for the streamed export); `None` if it has none.
    pub async fn noise_recording(
        &self,
        run_id: i64,
    ) -> Result<Option<NoiseRecording>, StorageError> {
        let channels = self.noise_recorded_channels(run_id).await?;
        let Some(first) = channels.first() else {
            return Ok(None);
        };
        let mut recording = NoiseRecording {
            channels: Vec::with_capacity(channels.len()),
            rate_hz: first.rate_hz,
            volts: Vec::with_capacity(channels.len()),
            complete: channels.iter().all(|c| c.complete),
        };
        for c in &channels {
            let mut volts = Vec::with_capacity(c.samples as usize);
            for seq in 0..c.chunks as u64 {
                let codes = self.noise_chunk(run_id, c, seq).await?;
                volts.extend(codes.iter().map(|&code| f64::from(code) * c.volts_per_code));
            }
            recording.channels.push(c.channel.clone());
            recording.volts.push(volts);
        }
        Ok(Some(recording))
    }
}
