//! CANopen (CiA 301) subset: what strapcal needs to reach a sensor block on a CAN bus.
//!
//! - [`nmt`]: NMT commands and states, heartbeat consumer, SYNC;
//! - [`sdo`]: SDO server and abort codes; [`sdo_client`]: the client transfer, sans-I/O;
//! - [`pdo`]: the block's TPDOs (raw codes with a sample-set counter); [`pdo_compensated`]:
//!   the same TPDOs in compensated output (protocol v2);
//! - [`od`]: an object dictionary type; [`objects`]: the strapcal block's layout in it.
//!
//! Written here, not taken from a crate: the subset is small and the tests decide.

pub mod nmt;
pub mod objects;
pub mod od;
pub mod pdo;
pub mod pdo_compensated;
pub mod sdo;
pub mod sdo_client;

pub use sdo::{ObjectAccess, SdoAbort, SdoServer};
pub use sdo_client::{SdoFailure, SdoStep, SdoTransfer};
