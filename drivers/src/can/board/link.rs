//! The link side of [`super::CanBoard`]: sorting bus events (heartbeat, TPDOs, bus errors)
//! and running SDO transfers to the end, with the errors of the table in [`super`].

use tokio::time::Instant;

use super::{Assembly, CanBoard};
use crate::board::{CompensatedSample, Sample};
use crate::can::bus::CanBus;
use crate::can::canopen::objects::object_name;
use crate::can::canopen::pdo::{TpdoError, tpdo_number};
use crate::can::canopen::sdo::{SDO_REQUEST_BASE, SDO_RESPONSE_BASE};
use crate::can::canopen::sdo_client::{SdoStep, SdoTransfer};
use crate::can::frame::{BusError, CanEvent, CanFrame};
use crate::{Error, ErrorKind, Result};

impl<B: CanBus> CanBoard<B> {
    /// Sorts one event; an error for a bus fault, a lost frame or a silent node.
    pub(super) fn on_event(&mut self, event: Option<CanEvent>, waiting_for: &str) -> Result<()> {
        let name = &self.name;
        match event {
            Some(CanEvent::Error(BusError::BusOff)) => {
                return Err(Error::new(
                    ErrorKind::Disconnected,
                    format!(
                        "{name}: the CAN controller went bus-off while waiting for {waiting_for}; check termination, bitrate and wiring"
                    ),
                ));
            }
            Some(CanEvent::Error(e)) => {
                return Err(Error::new(
                    ErrorKind::Protocol,
                    format!("{name}: {e} while waiting for {waiting_for}"),
                ));
            }
            Some(CanEvent::Frame(frame)) => {
                let raw = frame.id().raw();
                self.heartbeat.observe(raw, frame.data());
                if let (Some(k), Some(assembler)) =
                    (tpdo_number(raw, self.node_id), self.assembler.as_mut())
                {
                    self.stats.frames_ok += 1;
                    let timestamp_us = u64::from(self.sequence) * 1_000_000
                        / u64::from(self.sample_rate_hz.max(1));
                    let sequence = self.sequence;
                    let completed = match assembler {
                        Assembly::Raw(a) => a.push(k, frame.data()).map(|set| {
                            set.map(|codes| {
                                self.samples.push_back(Sample {
                                    sequence,
                                    timestamp_us,
                                    codes,
                                });
                            })
                        }),
                        Assembly::Compensated(a) => a.push(k, frame.data()).map(|set| {
                            set.map(|s| {
                                self.compensated.push_back(CompensatedSample {
                                    sequence,
                                    timestamp_us,
                                    status: s.status,
                                    accel_mps2: s.accel_mps2,
                                    rate_rad_s: s.rate_rad_s,
                                    temperature_c: s.temperature_c,
                                });
                            })
                        }),
                    };
                    match completed {
                        Ok(Some(())) => self.sequence = self.sequence.wrapping_add(1),
                        Ok(None) => {}
                        Err(e) => return Err(self.lost(e)),
                    }
                }
            }
            None => {}
        }
        if let Some(silent) = self.heartbeat.silence() {
            return Err(Error::new(
                ErrorKind::Disconnected,
                format!(
                    "{}: no heartbeat for {} ms (consumer time {} ms) while waiting for {waiting_for}; the node went silent",
                    self.name,
                    silent.as_millis(),
                    self.heartbeat.consumer_time().as_millis()
                ),
            ));
        }
        Ok(())
    }

    fn lost(&mut self, e: TpdoError) -> Error {
        let what = match e {
            TpdoError::Gap {
                expected,
                got,
                lost,
            } => {
                self.stats.lost_samples += u64::from(lost);
                format!(
                    "TPDO counter gap: expected sample set {expected}, got {got} ({lost} sets lost)"
                )
            }
            TpdoError::Incomplete { counter, missing } => {
                self.stats.lost_samples += 1;
                format!("sample set {counter} is missing TPDO{}", missing + 1)
            }
            TpdoError::BadLength { tpdo, len } => {
                self.stats.malformed += 1;
                format!(
                    "TPDO{} has {len} data bytes, which does not fit the TPDO mapping",
                    tpdo + 1
                )
            }
        };
        Error::new(
            ErrorKind::Protocol,
            format!("{}: lost frames: {what}", self.name),
        )
    }

    /// Waits until `deadline` for one event and sorts it; `Ok(false)` at the deadline.
    pub(super) async fn pump(&mut self, deadline: Instant, waiting_for: &str) -> Result<bool> {
        let wait = deadline.saturating_duration_since(Instant::now());
        let event = self
            .bus
            .recv(wait.min(self.settings.heartbeat_consumer_time))
            .await?;
        let got = event.is_some();
        self.on_event(event, waiting_for)?;
        Ok(got || Instant::now() < deadline)
    }

    /// Runs one SDO transfer to the end.
    async fn sdo(&mut self, start: (SdoTransfer, [u8; 8]), verb: &str) -> Result<Vec<u8>> {
        self.sdo_attempts(start, verb, self.settings.sdo_retries + 1)
            .await
    }

    /// Runs one SDO transfer, started again up to `attempts` times in all while unanswered.
    pub(super) async fn sdo_attempts(
        &mut self,
        start: (SdoTransfer, [u8; 8]),
        verb: &str,
        attempts: u32,
    ) -> Result<Vec<u8>> {
        let mut attempt = 1;
        loop {
            match self.sdo_once(start.clone(), verb).await {
                Err(e) if e.kind() == ErrorKind::Timeout && attempt < attempts => {
                    tracing::warn!(board = %self.name, attempt, error = %e, "SDO unanswered, retrying");
                    attempt += 1;
                }
                other => return other,
            }
        }
    }

    /// Runs one SDO transfer to the end, without retrying.
    async fn sdo_once(
        &mut self,
        (mut transfer, first): (SdoTransfer, [u8; 8]),
        verb: &str,
    ) -> Result<Vec<u8>> {
        let (index, sub) = transfer.object();
        let what = format!("the SDO {verb} of {}", object_name(index, sub));
        let request_id = SDO_REQUEST_BASE + u16::from(self.node_id);
        let response_id = u32::from(SDO_RESPONSE_BASE) + u32::from(self.node_id);
        let mut request = first;
        loop {
            self.bus
                .send(&CanFrame::standard(request_id, &request)?)
                .await?;
            let deadline = Instant::now() + self.settings.sdo_timeout;
            let response = loop {
                let wait = deadline.saturating_duration_since(Instant::now());
                match self
                    .bus
                    .recv(wait.min(self.settings.heartbeat_consumer_time))
                    .await?
                {
                    Some(CanEvent::Frame(f)) if f.id().raw() == response_id => break Some(f),
                    event => {
                        self.on_event(event, &what)?;
                        if Instant::now() >= deadline {
                            break None;
                        }
                    }
                }
            };
            let Some(response) = response else {
                let failure = transfer.timed_out();
                if let Some(abort) = failure.send {
                    self.bus
                        .send(&CanFrame::standard(request_id, &abort)?)
                        .await?;
                }
                return Err(Error::new(
                    ErrorKind::Timeout,
                    format!(
                        "{} did not answer {what} within {} ms (sent abort {})",
                        self.name,
                        self.settings.sdo_timeout.as_millis(),
                        failure.code
                    ),
                ));
            };
            match transfer.on_response(response.data()) {
                Ok(SdoStep::Send(next)) => request = next,
                Ok(SdoStep::Done(data)) => return Ok(data),
                Err(failure) if failure.by_server => {
                    return Err(Error::new(
                        ErrorKind::Nack,
                        format!("{} aborted {what}: {}", self.name, failure.code),
                    ));
                }
                Err(failure) => {
                    if let Some(abort) = failure.send {
                        self.bus
                            .send(&CanFrame::standard(request_id, &abort)?)
                            .await?;
                    }
                    return Err(Error::new(
                        ErrorKind::Protocol,
                        format!(
                            "{} answered {what} out of protocol; the station aborted it with {}",
                            self.name, failure.code
                        ),
                    ));
                }
            }
        }
    }

    pub(super) async fn read(&mut self, index: u16, sub: u8) -> Result<Vec<u8>> {
        self.sdo(SdoTransfer::upload(index, sub), "upload").await
    }

    pub(super) async fn read_fixed<const N: usize>(
        &mut self,
        index: u16,
        sub: u8,
    ) -> Result<[u8; N]> {
        let data = self.read(index, sub).await?;
        <[u8; N]>::try_from(data.as_slice()).map_err(|_| {
            Error::new(
                ErrorKind::Protocol,
                format!(
                    "{}: {} has {} bytes, expected {N}",
                    self.name,
                    object_name(index, sub),
                    data.len()
                ),
            )
        })
    }

    pub(super) async fn read_text(&mut self, index: u16, sub: u8) -> Result<String> {
        let data = self.read(index, sub).await?;
        String::from_utf8(data).map_err(|_| {
            Error::new(
                ErrorKind::Protocol,
                format!("{}: {} is not text", self.name, object_name(index, sub)),
            )
        })
    }

    pub(super) async fn write(&mut self, index: u16, sub: u8, data: &[u8]) -> Result<()> {
        self.sdo(SdoTransfer::download(index, sub, data), "download")
            .await
            .map(drop)
    }
}
