//! [`CanBoard`]: the [`Board`] trait over a CAN bus, through the block's CANopen mapping.
//!
//! Every board request becomes SDO transfers to the objects of [`crate::can::canopen::objects`];
//! samples arrive as TPDOs. While it waits for anything, the board watches the bus:
//!
//! | event | error |
//! |---|---|
//! | SDO abort from the node | [`ErrorKind::Nack`], naming the object and the abort code |
//! | no SDO answer within [`CanSettings::sdo_timeout`] | [`ErrorKind::Timeout`] (the client sends abort 0x05040000) |
//! | error frame, receive overrun, adapter refusal | [`ErrorKind::Protocol`] |
//! | bus-off | [`ErrorKind::Disconnected`] |
//! | no heartbeat for [`CanSettings::heartbeat_consumer_time`] | [`ErrorKind::Disconnected`] |
//! | TPDO counter gap or incomplete sample set | [`ErrorKind::Protocol`] (counted in `lost_samples`) |
//!
//! Sample timestamps are reconstructed: `timestamp_us = sequence · 10⁶ / sample_rate_hz`,
//! from stream start (CANopen TPDOs here carry no board time). A v2 node's output mode
//! (0x2103) chooses what the TPDOs carry: raw codes ([`super::canopen::pdo`]) or compensated
//! outputs ([`super::canopen::pdo_compensated`]), read with `read_samples` and
//! `read_compensated`.

mod link;

use std::collections::VecDeque;
use std::time::Duration;

use async_trait::async_trait;
use tokio::time::Instant;

use super::bus::CanBus;
use super::canopen::nmt::{HeartbeatConsumer, NMT_COB_ID, NmtCommand};
use super::canopen::objects::*;
use super::canopen::pdo::{MAX_CHANNELS, TpdoAssembler};
use super::canopen::pdo_compensated::CompensatedAssembler;
use super::canopen::sdo_client::SdoTransfer;
use super::frame::CanFrame;
use crate::board::{
    Board, ChannelCoefficients, CompensatedSample, Identity, InputSource, LinkStats, ModelStatus,
    OutputMode, Sample,
};
use crate::protocol::{PROTOCOL_VERSION, Response, SUPPORTED_VERSIONS};
use crate::{Error, ErrorKind, Result, SerialNumber};

/// Timing of the CANopen host side.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CanSettings {
    /// How long one SDO response may take.
    pub sdo_timeout: Duration,
    /// How long to wait for the next sample set while streaming.
    pub sample_timeout: Duration,
    /// Longest silence between two heartbeats before the node counts as gone.
    pub heartbeat_consumer_time: Duration,
    /// How many times an SDO transfer without a response is started again (after the
    /// client's abort). Every transfer of the mapping is idempotent except stream start,
    /// which is recovered with a stop first.
    pub sdo_retries: u32,
}

impl Default for CanSettings {
    fn default() -> Self {
        Self {
            sdo_timeout: Duration::from_millis(500),
            sample_timeout: Duration::from_millis(2000),
            heartbeat_consumer_time: Duration::from_millis(500),
            sdo_retries: 2,
        }
    }
}

/// What the TPDOs of the running stream are assembled into.
enum Assembly {
    /// Raw codes of the enabled channels.
    Raw(TpdoAssembler),
    /// Compensated outputs (protocol v2).
    Compensated(CompensatedAssembler),
}

/// A block reached as CANopen node `node_id` on a CAN bus.
pub struct CanBoard<B> {
    bus: B,
    node_id: u8,
    settings: CanSettings,
    heartbeat: HeartbeatConsumer,
    assembler: Option<Assembly>,
    samples: VecDeque<Sample>,
    compensated: VecDeque<CompensatedSample>,
    /// The output mode last set (raw at connect: the station sets it, a node reset clears it).
    output: OutputMode,
    /// Whether the node has the output mode object 0x2103 (None until asked).
    has_output_mode: Option<bool>,
    sequence: u32,
    sample_rate_hz: u32,
    channel_mask: u32,
    stats: LinkStats,
    name: String,
    /// Model chunks not sent yet (slot, image so far).
    model_pending: Option<(u8, Vec<u8>)>,
    /// The last model domain read (slot, bytes), served chunk by chunk.
    model_read: Option<(u8, Vec<u8>)>,
}

impl<B: CanBus> CanBoard<B> {
    /// Starts node `node_id` (1–127) on `bus` (NMT start) and watches its heartbeat.
    pub async fn connect(bus: B, node_id: u8, settings: CanSettings) -> Result<Self> {
        if !(1..=127).contains(&node_id) {
            return Err(Error::new(
                ErrorKind::InvalidInput,
                format!("CANopen node id {node_id} is outside 1-127"),
            ));
        }
        let name = format!("{} node {node_id}", bus.describe());
        let mut board = Self {
            heartbeat: HeartbeatConsumer::new(node_id, settings.heartbeat_consumer_time),
            bus,
            node_id,
            settings,
            assembler: None,
            samples: VecDeque::new(),
            compensated: VecDeque::new(),
            output: OutputMode::Raw,
            has_output_mode: None,
            sequence: 0,
            sample_rate_hz: 1000,
            channel_mask: 0,
            stats: LinkStats::default(),
            name,
            model_pending: None,
            model_read: None,
        };
        board.nmt(NmtCommand::Start).await?;
        Ok(board)
    }

    /// Sends an NMT command to the node.
    pub async fn nmt(&mut self, command: NmtCommand) -> Result<()> {
        let frame = CanFrame::standard(NMT_COB_ID, &command.frame_data(self.node_id))?;
        self.bus.send(&frame).await
    }

    /// The bus the board talks over.
    pub fn bus(&self) -> &B {
        &self.bus
    }

    /// A new assembler for a stream in the current output mode.
    fn assembly(&self) -> Assembly {
        match self.output {
            OutputMode::Raw => {
                let channels = (self.channel_mask.count_ones() as usize).min(MAX_CHANNELS);
                Assembly::Raw(TpdoAssembler::new(channels))
            }
            OutputMode::Compensated => Assembly::Compensated(CompensatedAssembler::new()),
        }
    }

    /// Whether the node has the output mode object 0x2103 (asked once).
    async fn has_output_mode(&mut self) -> Result<bool> {
        if let Some(known) = self.has_output_mode {
            return Ok(known);
        }
        let known = match self.read(OUTPUT_MODE, 0).await {
            Ok(_) => true,
            Err(e) if e.kind() == ErrorKind::Nack => false,
            Err(e) => return Err(e),
        };
        self.has_output_mode = Some(known);
        Ok(known)
    }

    /// Sends the model chunks gathered since the last flush as one domain to 0x2400:1.
    async fn flush_model(&mut self) -> Result<()> {
        if let Some((_, image)) = self.model_pending.take() {
            self.model_read = None;
            self.write(MODEL_IMAGE, MODEL_WRITE, &image).await?;
        }
        Ok(())
    }
}

#[async_trait]
impl<B: CanBus> Board for CanBoard<B> {
    async fn identify(&mut self) -> Result<Identity> {
        // The version first: a host must not go beyond it with a board of another version.
        let [protocol_version] = self.read_fixed(BOARD_INFO, 1).await?;
        if !SUPPORTED_VERSIONS.contains(&protocol_version) {
            return Err(Error::new(
                ErrorKind::Protocol,
                format!(
                    "{} speaks protocol version {protocol_version} ({}); this station speaks versions 1 and {PROTOCOL_VERSION} only",
                    self.name,
                    object_name(BOARD_INFO, 1)
                ),
            ));
        }
        let serial_text = self.read_text(SERIAL_TEXT, 0).await?;
        let serial = SerialNumber::parse(&serial_text).map_err(|e| {
            Error::new(
                ErrorKind::Protocol,
                format!("{}: serial number object 0x2000: {e}", self.name),
            )
        })?;
        let [channel_count] = self.read_fixed(BOARD_INFO, 2).await?;
        let [adc_bits] = self.read_fixed(BOARD_INFO, 3).await?;
        let full_scale = self.read_fixed(BOARD_INFO, 4).await?;
        let max_rate = self.read_fixed(BOARD_INFO, 5).await?;
        let mut channel_names = Vec::with_capacity(usize::from(channel_count));
        for sub in 1..=channel_count {
            channel_names.push(self.read_text(CHANNEL_NAMES, sub).await?);
        }
        // Version 2 over CANopen: the model image record 0x2400 (docs/protocol.md §9.6) and
        // the output mode 0x2103 with the compensated TPDOs (§9.7).
        let mut capabilities = Vec::new();
        if protocol_version >= 2 {
            match self.read(MODEL_IMAGE, 0).await {
                Ok(_) => capabilities.push(crate::board::capability::MODEL_IMAGE),
                Err(e) if e.kind() == ErrorKind::Nack => {}
                Err(e) => return Err(e),
            }
            self.has_output_mode = None;
            if self.has_output_mode().await? {
                capabilities.push(crate::board::capability::COMPENSATED_OUTPUT);
            }
        } else {
            self.has_output_mode = Some(false);
        }
        let identity = Identity {
            protocol_version,
            serial,
            firmware_version: self.read_text(SOFTWARE_VERSION, 0).await?,
            channel_count,
            adc_bits,
            adc_full_scale_v: f64::from_le_bytes(full_scale),
            max_sample_rate_hz: u32::from_le_bytes(max_rate),
            channel_names,
            capabilities,
        };
        // The IDENTITY rules of docs/protocol.md §4.2 hold for the objects too.
        Response::Identity(identity.clone())
            .validate()
            .map_err(|e| {
                Error::new(
                    ErrorKind::Protocol,
                    format!("{}: malformed identity objects: {}", self.name, e.reason),
                )
            })?;
        Ok(identity)
    }

    async fn configure(&mut self, sample_rate_hz: u32, channel_mask: u32) -> Result<()> {
        self.write(CONFIGURATION, 1, &sample_rate_hz.to_le_bytes())
            .await?;
        self.write(CONFIGURATION, 2, &channel_mask.to_le_bytes())
            .await?;
        self.sample_rate_hz = sample_rate_hz;
        self.channel_mask = channel_mask;
        Ok(())
    }

    async fn set_input(&mut self, channel_mask: u32, input: InputSource) -> Result<()> {
        self.write(INPUT_SELECTION, 1, &channel_mask.to_le_bytes())
            .await?;
        self.write(INPUT_SELECTION, 2, &[input.code()]).await
    }

    async fn start_stream(&mut self) -> Result<()> {
        self.samples.clear();
        self.compensated.clear();
        self.sequence = 0;
        // The node's own output mode decides what its TPDOs carry (an NMT reset node sets it
        // back to raw without the host's knowing).
        if self.has_output_mode == Some(true) {
            let [mode] = self.read_fixed(OUTPUT_MODE, 0).await?;
            self.output = OutputMode::from_code(mode).ok_or_else(|| {
                Error::new(
                    ErrorKind::Protocol,
                    format!(
                        "{}: {} reads {mode}, neither raw (0) nor compensated (1)",
                        self.name,
                        object_name(OUTPUT_MODE, 0)
                    ),
                )
            })?;
        }
        self.assembler = Some(self.assembly());
        // A node that rebooted since connect is pre-operational again; NMT start is
        // idempotent and reaches the node before the SDO that follows it (frames stay in order).
        self.nmt(NmtCommand::Start).await?;
        let mut attempt = 0;
        loop {
            let start = SdoTransfer::download(STREAM_CONTROL, 0, &[1]);
            match self.sdo_attempts(start, "download", 1).await {
                Ok(_) => return Ok(()),
                // The node may have started and its answer got lost: a second start would be
                // refused as busy, so stop first (as docs/protocol.md 6.3 does for serial).
                Err(e) if e.kind() == ErrorKind::Timeout && attempt < self.settings.sdo_retries => {
                    attempt += 1;
                    tracing::warn!(board = %self.name, attempt, "stream start unanswered; stopping, then starting again");
                    self.assembler = None;
                    self.write(STREAM_CONTROL, 0, &[0]).await?;
                    self.samples.clear();
                    self.compensated.clear();
                    self.sequence = 0;
                    self.assembler = Some(self.assembly());
                }
                Err(e) => {
                    self.assembler = None;
                    return Err(e);
                }
            }
        }
    }

    async fn stop_stream(&mut self) -> Result<()> {
        // TPDOs still in flight are not assembled (and cannot count as lost).
        self.assembler = None;
        let stopped = self.write(STREAM_CONTROL, 0, &[0]).await;
        self.samples.clear();
        self.compensated.clear();
        stopped
    }

    async fn read_samples(&mut self, out: &mut Vec<Sample>, max: usize) -> Result<()> {
        let deadline = Instant::now() + self.settings.sample_timeout;
        while self.samples.is_empty() {
            if !self.pump(deadline, "TPDO sample sets").await? {
                return Err(Error::new(
                    ErrorKind::Timeout,
                    format!(
                        "{} sent no sample set within {} ms",
                        self.name,
                        self.settings.sample_timeout.as_millis()
                    ),
                ));
            }
        }
        let n = self.samples.len().min(max.max(1));
        out.extend(self.samples.drain(..n));
        Ok(())
    }

    async fn write_coefficients(&mut self, coefficients: &[ChannelCoefficients]) -> Result<()> {
        for (i, c) in coefficients.iter().enumerate() {
            let sub = u8::try_from(i + 1).map_err(|_| {
                Error::new(
                    ErrorKind::InvalidInput,
                    format!(
                        "{} coefficient entries do not fit 0x2200",
                        coefficients.len()
                    ),
                )
            })?;
            self.write(COEFFICIENTS, sub, &encode_coefficients(c))
                .await?;
        }
        self.write(STORE_COEFFICIENTS, 0, &SAVE_SIGNATURE.to_le_bytes())
            .await
    }

    async fn read_coefficients(&mut self) -> Result<Vec<ChannelCoefficients>> {
        let [count] = self.read_fixed(COEFFICIENTS, 0).await?;
        let mut out = Vec::with_capacity(usize::from(count));
        for sub in 1..=count {
            let data = self.read(COEFFICIENTS, sub).await?;
            out.push(decode_coefficients(&data).ok_or_else(|| {
                Error::new(
                    ErrorKind::Protocol,
                    format!(
                        "{}: {} has {} bytes, expected 16",
                        self.name,
                        object_name(COEFFICIENTS, sub),
                        data.len()
                    ),
                )
            })?);
        }
        Ok(out)
    }

    async fn model_status(&mut self) -> Result<ModelStatus> {
        let body = self.read(MODEL_IMAGE, MODEL_SLOTS).await?;
        let mut payload = vec![crate::protocol::msg::MODEL_SLOTS];
        payload.extend_from_slice(&body);
        match Response::decode(&payload) {
            Ok(Response::ModelSlots(status)) => Ok(status),
            Ok(_) => unreachable!("a MODEL_SLOTS payload decodes to MODEL_SLOTS"),
            Err(e) => Err(Error::new(
                ErrorKind::Protocol,
                format!(
                    "{}: {} is not a MODEL_SLOTS body: {}",
                    self.name,
                    object_name(MODEL_IMAGE, MODEL_SLOTS),
                    e.reason
                ),
            )),
        }
    }

    /// Chunks are gathered here and sent as one domain (0x2400:1) when the image is read back
    /// or activated: CANopen moves the image whole, segmented.
    async fn write_model_chunk(&mut self, slot: u8, offset: u32, data: &[u8]) -> Result<()> {
        let (pending_slot, image) = self.model_pending.get_or_insert_with(|| (slot, Vec::new()));
        if *pending_slot != slot {
            *pending_slot = slot;
            image.clear();
        }
        let end = offset as usize + data.len();
        if end > crate::nvm::MAX_IMAGE_LEN {
            return Err(Error::new(
                ErrorKind::InvalidInput,
                format!(
                    "{}: model bytes up to {end}, a slot holds {}",
                    self.name,
                    crate::nvm::MAX_IMAGE_LEN
                ),
            ));
        }
        if image.len() < end {
            image.resize(end, 0xFF);
        }
        image[offset as usize..end].copy_from_slice(data);
        self.model_read = None;
        Ok(())
    }

    async fn read_model_chunk(&mut self, slot: u8, offset: u32, len: u16) -> Result<Vec<u8>> {
        self.flush_model().await?;
        if self.model_read.as_ref().is_none_or(|(s, _)| *s != slot) {
            let active = self.model_status().await?.active;
            let sub = if active == Some(slot) {
                MODEL_ACTIVE
            } else {
                MODEL_WRITE
            };
            let bytes = self.read(MODEL_IMAGE, sub).await?;
            self.model_read = Some((slot, bytes));
        }
        let bytes = &self.model_read.as_ref().expect("just read").1;
        let start = (offset as usize).min(bytes.len());
        let end = (offset as usize + usize::from(len)).min(bytes.len());
        let mut out = bytes[start..end].to_vec();
        // Past what the domain holds, a slot reads erased.
        out.resize(usize::from(len), 0xFF);
        Ok(out)
    }

    async fn activate_model(&mut self, _slot: u8, _image_len: u32, image_crc: u32) -> Result<()> {
        self.flush_model().await?;
        self.model_read = None;
        self.write(MODEL_IMAGE, MODEL_ACTIVATE, &image_crc.to_le_bytes())
            .await
    }

    /// Writes the output mode 0x2103; a node without it has raw codes only.
    async fn set_output(&mut self, mode: OutputMode) -> Result<()> {
        if !self.has_output_mode().await? {
            return match mode {
                OutputMode::Raw => Ok(()),
                OutputMode::Compensated => Err(Error::new(
                    ErrorKind::Protocol,
                    format!(
                        "{} has no output mode object {}: it sends raw codes only (protocol v1, \
                         or a v2 node without compensated TPDOs, docs/protocol.md §9.7)",
                        self.name,
                        object_name(OUTPUT_MODE, 0)
                    ),
                )),
            };
        }
        self.write(OUTPUT_MODE, 0, &[mode as u8]).await?;
        self.output = mode;
        Ok(())
    }

    async fn read_compensated(
        &mut self,
        out: &mut Vec<CompensatedSample>,
        max: usize,
    ) -> Result<()> {
        if self.output != OutputMode::Compensated {
            return Err(Error::new(
                ErrorKind::InvalidInput,
                format!(
                    "{}: compensated outputs asked for while the output mode is raw codes",
                    self.name
                ),
            ));
        }
        let deadline = Instant::now() + self.settings.sample_timeout;
        while self.compensated.is_empty() {
            if !self.pump(deadline, "compensated TPDO sets").await? {
                return Err(Error::new(
                    ErrorKind::Timeout,
                    format!(
                        "{} sent no compensated sample set within {} ms",
                        self.name,
                        self.settings.sample_timeout.as_millis()
                    ),
                ));
            }
        }
        let n = self.compensated.len().min(max.max(1));
        out.extend(self.compensated.drain(..n));
        Ok(())
    }

    fn link_stats(&self) -> LinkStats {
        self.stats
    }

    fn describe(&self) -> String {
        self.name.clone()
    }
}
