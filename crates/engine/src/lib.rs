//! One control period: read, convert, estimate, control, mix, write, record
