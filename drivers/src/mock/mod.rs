//! The simulated sensor block.
