//! The simulated firmware's protocol v2 part: the model image slots in NVM, the model loaded
//! from them at power-up, and the stream's output mode (`docs/protocol.md` §10).
//!
//! The NVM ([`SlotStore`]) survives [`super::SimDevice::power_cycle`]; the loaded model and the
//! output mode do not (the board boots whichever valid slot is newest, and streams raw codes).
//! An injected power cut (`faults.power_cut_after_nvm_bytes`) stops the NVM after that many
//! programmed bytes and leaves the board dead until it is power-cycled.

use crate::board::{ModelStatus, OutputMode, SlotStatus};
use crate::nvm::slots::{ActivateError, SlotStore};
use crate::nvm::{Compensator, MAX_IMAGE_LEN};
use crate::protocol::{MAX_MODEL_CHUNK, NackCode, Request, Response};

/// Slots, loaded model, output mode.
#[derive(Debug, Clone)]
pub(super) struct ModelMemory {
    slots: SlotStore,
    loaded: Option<Compensator>,
    output: OutputMode,
    power_lost: bool,
    adc_bits: u8,
    adc_full_scale_v: f64,
}

impl ModelMemory {
    /// Erased NVM on a board with this ADC; `power_cut_after` arms the injected cut.
    pub(super) fn new(adc_bits: u8, adc_full_scale_v: f64, power_cut_after: Option<u64>) -> Self {
        let mut slots = SlotStore::new();
        if let Some(bytes) = power_cut_after {
            slots.cut_power_after(bytes);
        }
        Self {
            slots,
            loaded: None,
            output: OutputMode::Raw,
            power_lost: false,
            adc_bits,
            adc_full_scale_v,
        }
    }

    /// Power off and on: the NVM stays, the newest valid slot is loaded, the stream is raw,
    /// and no power cut is pending any more.
    pub(super) fn power_cycle(&mut self) {
        self.slots.restore_power();
        self.power_lost = false;
        self.output = OutputMode::Raw;
        self.loaded = self.boot();
    }

    fn boot(&self) -> Option<Compensator> {
        let (_, _, model) = self.slots.boot()?;
        Compensator::new(model, self.adc_bits, self.adc_full_scale_v).ok()
    }

    /// Whether an injected power cut struck (the board is dead until power-cycled).
    pub(super) fn power_lost(&self) -> bool {
        self.power_lost
    }

    /// The NVM.
    pub(super) fn slots(&self) -> &SlotStore {
        &self.slots
    }

    /// The model the board runs on.
    pub(super) fn loaded(&self) -> Option<&Compensator> {
        self.loaded.as_ref()
    }

    /// What the stream carries.
    pub(super) fn output(&self) -> OutputMode {
        self.output
    }

    /// The slots as MODEL_STATUS reports them.
    pub(super) fn status(&self) -> ModelStatus {
        let mut slots = [SlotStatus::default(); 2];
        let booted = self.slots.boot();
        for (k, slot) in slots.iter_mut().enumerate() {
            let k = k as u8;
            // A slot is valid when its record verifies and its image is the committed one;
            // the rule of `SlotStore::boot`, applied to each slot on its own.
            let valid = self.slots.commit(k).filter(|c| {
                let image = self.slots.read(k, 0, c.image_len as usize);
                crate::nvm::decode(image).is_ok()
                    && image.get(12..16) == Some(&c.image_crc.to_le_bytes()[..])
            });
            if let Some(c) = valid {
                *slot = SlotStatus {
                    valid: true,
                    generation: c.generation,
                    image_len: c.image_len,
                    image_crc: c.image_crc,
                };
            }
        }
        ModelStatus {
            active: booted.map(|(slot, _, _)| slot),
            slot_capacity: MAX_IMAGE_LEN as u32,
            max_chunk: MAX_MODEL_CHUNK as u16,
            slots,
        }
    }

    /// Handles a v2 request (`None` for any other); `streaming` refuses what needs an idle
    /// board. The answer is `None` too when the power went during the request.
    pub(super) fn handle(
        &mut self,
        request: &Request,
        streaming: bool,
    ) -> Option<Option<Response>> {
        let kind = request.message_type();
        let nack = |code| {
            Some(Response::Nack {
                request: kind,
                code,
            })
        };
        let ack = Some(Response::Ack { request: kind });
        let active = self.slots.active_slot();
        let answer = match request {
            Request::ModelStatus => Some(Response::ModelSlots(self.status())),
            Request::WriteModel { slot, offset, data } => {
                let end = *offset as usize + data.len();
                if streaming {
                    nack(NackCode::Busy)
                } else if Some(*slot) == active || end > MAX_IMAGE_LEN {
                    // Never the slot the board runs on; never past the slot.
                    nack(NackCode::BadParameter)
                } else {
                    match self.slots.write(*slot, *offset as usize, data) {
                        Ok(()) => ack,
                        Err(_) => {
                            self.power_lost = true;
                            None
                        }
                    }
                }
            }
            Request::ReadModel { slot, offset, len } => {
                if *offset as usize + usize::from(*len) > MAX_IMAGE_LEN {
                    nack(NackCode::BadParameter)
                } else {
                    Some(Response::ModelData {
                        slot: *slot,
                        offset: *offset,
                        data: self
                            .slots
                            .read(*slot, *offset as usize, usize::from(*len))
                            .to_vec(),
                    })
                }
            }
            Request::ActivateModel {
                slot,
                image_len,
                image_crc,
            } => {
                if streaming {
                    nack(NackCode::Busy)
                } else if Some(*slot) == active {
                    // Already the active one: nothing to do (activation is idempotent).
                    let c = self.slots.commit(*slot);
                    if c.is_some_and(|c| c.image_crc == *image_crc && c.image_len == *image_len) {
                        ack
                    } else {
                        nack(NackCode::BadParameter)
                    }
                } else {
                    // A model the board could not run on (a singular S or M) is refused
                    // before its commit record is written (docs/nvm.md §4).
                    let len = (*image_len as usize).min(MAX_IMAGE_LEN);
                    let usable = crate::nvm::decode(self.slots.read(*slot, 0, len))
                        .ok()
                        .and_then(|m| {
                            Compensator::new(m, self.adc_bits, self.adc_full_scale_v).ok()
                        });
                    match usable {
                        None => nack(NackCode::BadImage),
                        Some(c) => match self.slots.activate(*slot, *image_len, *image_crc) {
                            Ok(_) => {
                                self.loaded = Some(c);
                                ack
                            }
                            Err(ActivateError::BadImage { .. }) => nack(NackCode::BadImage),
                            Err(ActivateError::PowerCut(_)) => {
                                self.power_lost = true;
                                None
                            }
                        },
                    }
                }
            }
            Request::SetOutput(mode) => {
                if streaming {
                    nack(NackCode::Busy)
                } else if *mode == OutputMode::Compensated && self.loaded.is_none() {
                    nack(NackCode::NoModel)
                } else {
                    self.output = *mode;
                    ack
                }
            }
            _ => return None,
        };
        Some(answer)
    }
}
