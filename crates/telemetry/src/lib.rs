//! Telemetry records and the CBOR flight-log format
