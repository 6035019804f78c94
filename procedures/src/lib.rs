//! strapcal-procedures: calibration math and procedure steps. No I/O, no async, no SQL.
