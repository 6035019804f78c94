//! The block's calibrated model as it lives in the board's non-volatile memory: the NVM image
//! of `docs/nvm.md` (layout version 1), sans-I/O.
//!
//! - [`image`]: the model's contents ([`BlockModel`]) and its byte layout — header (magic,
//!   layout version, length, CRC-32C), then sections (channels, axes, accelerometers, gyros,
//!   thermal polynomials, temperature sensors, metadata); [`BlockModel::encode`] and
//!   [`decode`], strict, every error naming the section, field and byte offset;
//! - [`compensate`]: what a board computes from raw codes with a decoded model — calibrated
//!   specific force (m/s²), angular rate (rad/s) and temperatures (°C), the formulas of
//!   `docs/nvm.md` §5;
//! - [`slots`]: two image slots (A/B) with commit records, the rule that makes a power cut at
//!   any byte of a write leave the previous model active (`docs/nvm.md` §6);
//! - [`transfer`]: the host's side of protocol v2's model requests: write the inactive
//!   slot in chunks, read it back, activate it.
//!
//! The station builds a [`BlockModel`] from its stored sets; the simulated firmware
//! (`crate::mock`) stores images in [`slots::SlotStore`] and compensates with [`compensate`].

pub mod compensate;
mod decode;
pub mod image;
pub mod slots;
pub mod transfer;

pub use compensate::{Compensated, CompensationStatus, Compensator};
pub use decode::{MAX_THERMAL_ORDER, decode, image_len};
pub use image::{
    AccelSection, AxisMap, BlockModel, GyroSection, HEADER_LEN, ImageError, LAYOUT_VERSION, MAGIC,
    MAX_IMAGE_LEN, Metadata, Pendulosity, SetKind, SetReference, TemperatureRole,
    TemperatureTransfer, ThermalGroup, ThermalPolynomial, ThermalTarget, crc32c,
};
