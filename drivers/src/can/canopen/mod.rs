//! CANopen (CiA 301) subset: what strapcal needs to reach a sensor block on a CAN bus.
//!
//! - [`sdo`]: SDO server and abort codes; [`sdo_client`]: the client transfer, sans-I/O;
//!
//! Written here, not taken from a crate: the subset is small and the tests decide.

pub mod sdo;
pub mod sdo_client;

pub use sdo::{ObjectAccess, SdoAbort, SdoServer};
pub use sdo_client::{SdoFailure, SdoStep, SdoTransfer};
