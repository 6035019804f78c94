//! whole-station integration tests
