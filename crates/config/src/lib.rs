//! The heli TOML configuration: schema, defaults, validation with file and key in every error
