//! The simulated block as a CANopen node: [`SimDevice`] behind the object dictionary of
//! [`crate::can::canopen::objects`], on any [`CanBus`].
//!
//! After boot-up (heartbeat 0x00) the node is pre-operational and answers SDO; NMT start
//! makes it operational, and once stream control (0x2102) is 1 it sends one sample set of
//! TPDOs per simulated sample, as fast as the bus takes them (the simulated clock advances
//! 1/rate per sample, as in [`super::firmware`]). It sends its heartbeat every 0x1017 ms of
//! wall time. The block's injected faults apply: a silent block stops sending altogether
//! (heartbeat included), an unplugged one leaves the bus, one `already_streaming` starts
//! operational and streaming (no boot-up), as a host that vanished mid-run leaves it.

use std::time::Duration;

use tokio::time::Instant;

use super::device::{Reply, SimDevice};
use crate::Result;
use crate::board::OutputMode;
use crate::board::{ChannelCoefficients, InputSource};
use crate::can::bus::CanBus;
use crate::can::canopen::nmt::{HEARTBEAT_BASE, NMT_COB_ID, NmtCommand, NmtState};
use crate::can::canopen::objects::*;
use crate::can::canopen::od::{Access, ObjectDictionary};
use crate::can::canopen::pdo::{MAX_CHANNELS, MAX_TPDOS, encode_set, tpdo_cob_id};
use crate::can::canopen::pdo_compensated::encode_compensated;
use crate::can::canopen::sdo::{
    ObjectAccess, SDO_REQUEST_BASE, SDO_RESPONSE_BASE, SdoAbort, SdoServer,
};
use crate::can::frame::{CanEvent, CanFrame};
use crate::protocol::{MAX_MODEL_CHUNK, NackCode, Request, Response};

/// Default producer heartbeat time, ms.
pub const DEFAULT_HEARTBEAT_MS: u16 = 100;

/// The node's application: the object dictionary over the simulated device.
#[derive(Debug)]
pub struct CanopenBlock {
    device: SimDevice,
    od: ObjectDictionary,
    staged: Vec<Option<ChannelCoefficients>>,
    /// The slot and length of the last image written through 0x2400:1, until activated.
    model_written: Option<(u8, usize)>,
    state: NmtState,
    counter: u8,
}

fn u32_of(bytes: &[u8]) -> u32 {
    bytes
        .iter()
        .rev()
        .fold(0, |acc, &b| acc << 8 | u32::from(b))
}

impl CanopenBlock {
    /// Node `node_id` for `device`, in boot-up.
    pub fn new(device: SimDevice, node_id: u8) -> Self {
        let identity = device.identity();
        let channels = identity.channel_count;
        let mut od = ObjectDictionary::new();
        use Access::{ReadOnly as Ro, ReadWrite as Rw, WriteOnly as Wo};
        od.insert(DEVICE_TYPE, 0, Ro, 0u32.to_le_bytes());
        od.insert(ERROR_REGISTER, 0, Ro, [0u8]);
        od.insert_var(DEVICE_NAME, 0, Ro, b"strapcal simulated block".to_vec());
        od.insert_var(
            SOFTWARE_VERSION,
            0,
            Ro,
            identity.firmware_version.as_bytes().to_vec(),
        );
        od.insert(HEARTBEAT_TIME, 0, Rw, DEFAULT_HEARTBEAT_MS.to_le_bytes());
        let serial = identity.serial.as_str();
        od.insert(IDENTITY, 0, Ro, [4u8]);
        for (sub, value) in [VENDOR_ID, PRODUCT_CODE, REVISION, serial_number_u32(serial)]
            .into_iter()
            .enumerate()
        {
            od.insert(IDENTITY, sub as u8 + 1, Ro, value.to_le_bytes());
        }
        od.insert_var(SERIAL_TEXT, 0, Ro, serial.as_bytes().to_vec());
        od.insert(BOARD_INFO, 0, Ro, [5u8]);
        od.insert(BOARD_INFO, 1, Ro, [identity.protocol_version]);
        od.insert(BOARD_INFO, 2, Ro, [channels]);
        od.insert(BOARD_INFO, 3, Ro, [identity.adc_bits]);
        od.insert(BOARD_INFO, 4, Ro, identity.adc_full_scale_v.to_le_bytes());
        od.insert(BOARD_INFO, 5, Ro, identity.max_sample_rate_hz.to_le_bytes());
        od.insert(CHANNEL_NAMES, 0, Ro, [channels]);
        for (i, name) in identity.channel_names.iter().enumerate() {
            od.insert_var(CHANNEL_NAMES, i as u8 + 1, Ro, name.as_bytes().to_vec());
        }
        od.insert(CONFIGURATION, 0, Ro, [2u8]);
        od.insert(CONFIGURATION, 1, Rw, device.sample_rate_hz().to_le_bytes());
        od.insert(CONFIGURATION, 2, Rw, 0u32.to_le_bytes());
        od.insert(INPUT_SELECTION, 0, Ro, [2u8]);
        od.insert(INPUT_SELECTION, 1, Rw, 0u32.to_le_bytes());
        od.insert(INPUT_SELECTION, 2, Rw, [0u8]);
        od.insert(STREAM_CONTROL, 0, Rw, [0u8]);
        od.insert(COEFFICIENTS, 0, Ro, [0u8]);
        for sub in 1..=channels {
            od.insert(COEFFICIENTS, sub, Rw, [0u8; 16]);
        }
        od.insert(STORE_COEFFICIENTS, 0, Wo, 0u32.to_le_bytes());
        if identity.protocol_version >= 2 {
            od.insert(MODEL_IMAGE, 0, Ro, [MODEL_SLOTS]);
            od.insert_var(MODEL_IMAGE, MODEL_WRITE, Rw, Vec::new());
            od.insert(MODEL_IMAGE, MODEL_ACTIVATE, Wo, 0u32.to_le_bytes());
            od.insert_var(MODEL_IMAGE, MODEL_ACTIVE, Ro, Vec::new());
            od.insert_var(MODEL_IMAGE, MODEL_SLOTS, Ro, Vec::new());
            od.insert(OUTPUT_MODE, 0, Rw, [OutputMode::Raw as u8]);
            for (index, n) in [(COMPENSATED_ACCEL, 3u8), (COMPENSATED_RATE, 3)] {
                od.insert(index, 0, Ro, [n]);
                for sub in 1..=n {
                    od.insert(index, sub, Ro, 0f32.to_le_bytes());
                }
            }
            od.insert(COMPENSATED_TEMPERATURE, 0, Ro, [2u8]);
            for sub in 1..=2 {
                od.insert(COMPENSATED_TEMPERATURE, sub, Ro, 0i16.to_le_bytes());
            }
            od.insert(COMPENSATION_STATUS, 0, Ro, [0u8]);
        }
        for k in 0..MAX_TPDOS {
            let index = TPDO_COMMUNICATION + k as u16;
            od.insert(index, 0, Ro, [5u8]);
            od.insert(
                index,
                1,
                Ro,
                u32::from(tpdo_cob_id(k, node_id)).to_le_bytes(),
            );
            od.insert(index, 2, Ro, [0xFEu8]);
            od.insert(index, 3, Ro, 0u16.to_le_bytes());
            od.insert(index, 5, Ro, 0u16.to_le_bytes());
            let index = TPDO_MAPPING + k as u16;
            od.insert(index, 0, Ro, [0u8]);
            for sub in 1..=4 {
                od.insert(index, sub, Ro, 0u32.to_le_bytes());
            }
        }
        od.insert(SAMPLE_COUNTER, 0, Ro, [0u8]);
        od.insert(CHANNEL_CODES, 0, Ro, [MAX_CHANNELS as u8]);
        for sub in 1..=MAX_CHANNELS as u8 {
            od.insert(CHANNEL_CODES, sub, Ro, [0u8; 3]);
        }
        let mut block = Self {
            device,
            od,
            staged: vec![None; usize::from(channels)],
            model_written: None,
            state: NmtState::BootUp,
            counter: 0,
        };
        block.map_tpdos(OutputMode::Raw);
        block
    }

    /// Sets the TPDO mapping objects to what the TPDOs carry in `mode`.
    fn map_tpdos(&mut self, mode: OutputMode) {
        for k in 0..MAX_TPDOS {
            let entries = match mode {
                OutputMode::Raw => tpdo_mapping(k).to_vec(),
                OutputMode::Compensated => tpdo_mapping_compensated(k),
            };
            let index = TPDO_MAPPING + k as u16;
            self.od.set(index, 0, [entries.len() as u8]);
            for sub in 1..=4u8 {
                let entry = entries.get(usize::from(sub) - 1).copied().unwrap_or(0);
                self.od.set(index, sub, entry.to_le_bytes());
            }
        }
    }

    /// The device behind the node (truth, NVM).
    pub fn device(&self) -> &SimDevice {
        &self.device
    }

    /// The object dictionary's static part (what `docs/strapcal-block.eds` describes).
    pub fn dictionary(&self) -> &ObjectDictionary {
        &self.od
    }

    /// The node's NMT state.
    pub fn state(&self) -> NmtState {
        self.state
    }

    /// Applies an NMT command; resets also stop the stream, and a node reset (the
    /// application's) brings the output back to raw codes, as at power-up.
    pub fn nmt(&mut self, command: NmtCommand) {
        self.state = self.state.after(command);
        if self.state != NmtState::Operational && self.device.is_streaming() {
            self.device.handle(Request::StopStream);
            self.od.set(STREAM_CONTROL, 0, [0u8]);
        }
        if command == NmtCommand::ResetNode && self.od.get(OUTPUT_MODE, 0).is_some() {
            self.device.handle(Request::SetOutput(OutputMode::Raw));
            self.od.set(OUTPUT_MODE, 0, [OutputMode::Raw as u8]);
            self.map_tpdos(OutputMode::Raw);
        }
    }

    fn run(&mut self, request: Request) -> std::result::Result<(), SdoAbort> {
        match self.device.handle(request) {
            Reply::Send(Response::Ack { .. }) => Ok(()),
            Reply::Send(Response::Nack { code, .. }) => Err(match code {
                NackCode::Busy | NackCode::NotConfigured => SdoAbort::DEVICE_STATE,
                NackCode::BadParameter | NackCode::BadLength | NackCode::BadImage => {
                    SdoAbort::INVALID_VALUE
                }
                NackCode::NoModel => SdoAbort::NO_DATA,
                _ => SdoAbort::GENERAL,
            }),
            _ => Err(SdoAbort::GENERAL),
        }
    }

    /// 0x2400:1 written: the image goes into the slot the block does not run on, in the
    /// firmware's chunks (`docs/protocol.md` §9.6).
    fn write_model(&mut self, image: &[u8]) -> std::result::Result<(), SdoAbort> {
        let slot = match self.device.model_status().active {
            Some(active) => 1 - active,
            None => 0,
        };
        self.model_written = None;
        for (k, chunk) in image.chunks(MAX_MODEL_CHUNK).enumerate() {
            self.run(Request::WriteModel {
                slot,
                offset: (k * MAX_MODEL_CHUNK) as u32,
                data: chunk.to_vec(),
            })?;
        }
        self.model_written = Some((slot, image.len()));
        Ok(())
    }

    /// 0x2400:1 (what the last write left in its slot), :3 (the active image), :4 (the
    /// MODEL_SLOTS body).
    fn read_model(&mut self, sub: u8) -> std::result::Result<Vec<u8>, SdoAbort> {
        let status = self.device.model_status();
        let slots = self.device.model_slots();
        match sub {
            MODEL_WRITE => {
                let (slot, len) = self.model_written.ok_or(SdoAbort::DEVICE_STATE)?;
                Ok(slots.read(slot, 0, len).to_vec())
            }
            MODEL_ACTIVE => {
                let slot = status.active.ok_or(SdoAbort::DEVICE_STATE)?;
                let len = status.slots[usize::from(slot)].image_len as usize;
                Ok(slots.read(slot, 0, len).to_vec())
            }
            _ => {
                let mut body = Vec::with_capacity(34);
                Response::ModelSlots(status).encode(&mut body);
                body.remove(0);
                Ok(body)
            }
        }
    }

    /// The next sample set as TPDOs (number, data), while operational and streaming: raw
    /// codes or, in compensated output, the compensated sample.
    pub fn next_tpdos(&mut self) -> Option<Vec<(usize, Vec<u8>)>> {
        if self.state != NmtState::Operational {
            return None;
        }
        let frames = match self.device.next_frame()? {
            Response::Samples(sample) => encode_set(self.counter, &sample.codes),
            Response::Compensated(sample) => encode_compensated(self.counter, &sample).to_vec(),
            _ => return None,
        };
        self.counter = self.counter.wrapping_add(1);
        Some(frames)
    }
}

impl ObjectAccess for CanopenBlock {
    fn read(&mut self, index: u16, sub: u8) -> std::result::Result<Vec<u8>, SdoAbort> {
        let nvm = self.device.nvm();
        match (index, sub) {
            (MODEL_IMAGE, MODEL_WRITE | MODEL_ACTIVE | MODEL_SLOTS)
                if self.od.get(index, sub).is_some() =>
            {
                self.read_model(sub)
            }
            (COEFFICIENTS, 0) => Ok(vec![nvm.len() as u8]),
            (COEFFICIENTS, 1..) if self.od.get(index, sub).is_some() => nvm
                .get(usize::from(sub) - 1)
                .map(|c| encode_coefficients(c).to_vec())
                .ok_or(SdoAbort::DEVICE_STATE),
            _ => self.od.read(index, sub),
        }
    }

    fn write(&mut self, index: u16, sub: u8, data: &[u8]) -> std::result::Result<(), SdoAbort> {
        self.od.check_write(index, sub, data)?;
        let value = u32_of(data);
        match (index, sub) {
            (CONFIGURATION, 2) => {
                let rate_hz = u32_of(
                    &self
                        .od
                        .get(CONFIGURATION, 1)
                        .map(|e| e.value.clone())
                        .unwrap_or_default(),
                );
                self.run(Request::Configure {
                    sample_rate_hz: rate_hz,
                    channel_mask: value,
                })?;
            }
            (INPUT_SELECTION, 2) => {
                let mask = u32_of(
                    &self
                        .od
                        .get(INPUT_SELECTION, 1)
                        .map(|e| e.value.clone())
                        .unwrap_or_default(),
                );
                let input = InputSource::from_code(data[0]).ok_or(SdoAbort::INVALID_VALUE)?;
                self.run(Request::SetInput {
                    channel_mask: mask,
                    input,
                })?;
            }
            (STREAM_CONTROL, 0) => match value {
                1 if self.state != NmtState::Operational => return Err(SdoAbort::DEVICE_STATE),
                1 => {
                    self.run(Request::StartStream)?;
                    self.counter = 0;
                }
                0 => self.run(Request::StopStream)?,
                _ => return Err(SdoAbort::INVALID_VALUE),
            },
            (COEFFICIENTS, 1..) => {
                let c = decode_coefficients(data).ok_or(SdoAbort::LENGTH_MISMATCH)?;
                self.staged[usize::from(sub) - 1] = Some(c);
                return Ok(());
            }
            (MODEL_IMAGE, MODEL_WRITE) => return self.write_model(data),
            (OUTPUT_MODE, 0) => {
                let mode = OutputMode::from_code(data[0]).ok_or(SdoAbort::INVALID_VALUE)?;
                self.run(Request::SetOutput(mode))?;
                self.map_tpdos(mode);
            }
            (MODEL_IMAGE, MODEL_ACTIVATE) => {
                let (slot, len) = self.model_written.ok_or(SdoAbort::DEVICE_STATE)?;
                self.run(Request::ActivateModel {
                    slot,
                    image_len: len as u32,
                    image_crc: value,
                })?;
                self.model_written = None;
                return Ok(());
            }
            (STORE_COEFFICIENTS, 0) => {
                if value != SAVE_SIGNATURE {
                    return Err(SdoAbort::INVALID_VALUE);
                }
                let staged: Option<Vec<_>> = self.staged.iter().copied().collect();
                let staged = staged.ok_or(SdoAbort::DEVICE_STATE)?;
                // Committed whole or not at all; the staging area empties either way.
                self.staged.iter_mut().for_each(|c| *c = None);
                self.run(Request::WriteCoefficients(staged))?;
                return Ok(());
            }
            _ => {}
        }
        self.od.write(index, sub, data)
    }
}

/// Runs the node with id `node_id` on `bus` until the bus goes away or a fault unplugs it.
pub async fn serve_canopen<B: CanBus>(device: SimDevice, node_id: u8, mut bus: B) -> Result<()> {
    let mut block = CanopenBlock::new(device, node_id);
    let mut sdo = SdoServer::new();
    let heartbeat_id = HEARTBEAT_BASE + u16::from(node_id);
    if block.device.is_streaming() {
        // faults.already_streaming: a host that vanished left the node operational and
        // streaming; it booted long ago.
        block.state = NmtState::Operational;
        block.od.set(STREAM_CONTROL, 0, [1u8]);
    } else {
        bus.send(&CanFrame::standard(
            heartbeat_id,
            &[NmtState::BootUp as u8],
        )?)
        .await?;
        block.state = NmtState::PreOperational;
    }
    let mut next_heartbeat = Instant::now();
    loop {
        if block.device.is_silent() || block.device.is_unplugged() {
            // Silent: nothing more on the bus; unplugged: gone. Either way, leave.
            return Ok(());
        }
        let streaming = block.state == NmtState::Operational && block.device.is_streaming();
        let wait = if streaming {
            Duration::ZERO
        } else {
            next_heartbeat.saturating_duration_since(Instant::now())
        };
        if let Some(CanEvent::Frame(frame)) = bus.recv(wait).await? {
            let raw = frame.id().raw();
            let data = frame.data();
            if raw == u32::from(NMT_COB_ID)
                && data.len() == 2
                && (data[1] == 0 || data[1] == node_id)
            {
                if let Some(command) = NmtCommand::from_code(data[0]) {
                    block.nmt(command);
                    if block.state == NmtState::BootUp {
                        sdo = SdoServer::new();
                        bus.send(&CanFrame::standard(heartbeat_id, &[0])?).await?;
                        block.state = NmtState::PreOperational;
                    }
                }
            } else if raw == u32::from(SDO_REQUEST_BASE + u16::from(node_id))
                && block.state != NmtState::Stopped
                && let Some(response) = sdo.handle(data, &mut block)
            {
                bus.send(&CanFrame::standard(
                    SDO_RESPONSE_BASE + u16::from(node_id),
                    &response,
                )?)
                .await?;
            }
        }
        if Instant::now() >= next_heartbeat {
            let period_ms = block
                .od
                .get(HEARTBEAT_TIME, 0)
                .map_or(0, |e| u32_of(&e.value));
            if period_ms > 0 {
                bus.send(&CanFrame::standard(heartbeat_id, &[block.state as u8])?)
                    .await?;
            }
            next_heartbeat = Instant::now() + Duration::from_millis(u64::from(period_ms.max(10)));
        }
        if streaming {
            // Sends to a roomy queue never wait; let the host and other nodes run.
            tokio::task::yield_now().await;
        }
        if streaming && let Some(frames) = block.next_tpdos() {
            for (k, data) in frames {
                bus.send(&CanFrame::standard(tpdo_cob_id(k, node_id), &data)?)
                    .await?;
            }
        }
    }
}
