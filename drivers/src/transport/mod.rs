//! Transports: byte streams that carry protocol v1, and the host-side board over them.
