//! MATLAB export: a MAT-file of version 4, the format the lab's Simulink "To File" blocks
//! write and every MATLAB (and `scipy.io.loadmat`, Octave) reads, with one variable per
//! signal, each an N x 1 column of doubles, named as the lab's scripts name them (`t`, `p`,
//! `p_ref`, `e_dot`, `e_dot_ref`, `lambda`, `V_f`, `V_b`, ...). [`MAT_VARIABLES`] lists them.
//!
//! The format: per variable a header of five little-endian `int32` (type 0: little-endian
//! IEEE doubles, a full real matrix; rows; columns; 0: no imaginary part; the name's length
//! with its NUL), the name and its NUL, then the values column by column.

use std::fmt;
use std::io::{self, Write};

use heli_telemetry::{Log, TickRecord};

/// The variables of [`write_mat`], in file order: name and what it holds.
pub const MAT_VARIABLES: [(&str, &str); 30] = [
    ("t", "loop time, s"),
    ("tick", "tick number"),
    ("p", "pitch, measured, rad"),
    ("e", "elevation, measured, rad"),
    ("lambda", "travel, measured, rad"),
    ("p_hat", "pitch, estimated, rad"),
    ("p_dot", "pitch rate, estimated, rad/s"),
    ("e_hat", "elevation, estimated, rad"),
    ("e_dot", "elevation rate, estimated, rad/s"),
    ("lambda_hat", "travel, estimated, rad"),
    ("lambda_dot", "travel rate, estimated, rad/s"),
    (
        "p_true",
        "pitch, true (simulated rig; NaN on a real one), rad",
    ),
    ("p_dot_true", "pitch rate, true, rad/s"),
    ("e_true", "elevation, true, rad"),
    ("e_dot_true", "elevation rate, true, rad/s"),
    ("lambda_true", "travel, true, rad"),
    ("lambda_dot_true", "travel rate, true, rad/s"),
    ("p_ref", "pitch reference, rad"),
    ("e_dot_ref", "elevation-rate reference, rad/s"),
    (
        "e_ref",
        "elevation reference of the angle loop (NaN when none), rad",
    ),
    ("lambda_dot_ref", "travel-rate reference, rad/s"),
    ("gamma", "integrator of the pitch error (LQR-I), rad s"),
    (
        "zeta",
        "integrator of the elevation-rate error (LQR-I), rad",
    ),
    ("V_s", "sum voltage, controller output, V"),
    ("V_d", "difference voltage, controller output, V"),
    ("V_f", "front motor, as commanded, V"),
    ("V_b", "back motor, as commanded, V"),
    (
        "state",
        "supervisor state code (0 disarmed, 1 armed, 2 flying, 3 landing, 4 fault)",
    ),
    (
        "flags",
        "tick flags (bit set: docs/protocol.md and heli_telemetry::flags)",
    ),
    ("counts_lambda", "travel encoder counts"),
];

fn value(t: &TickRecord, variable: usize) -> f64 {
    match variable {
        0 => t.time_s,
        1 => t.tick as f64,
        2..=4 => t.measured[variable - 2],
        5..=10 => t.estimate[variable - 5],
        11..=16 => t.truth[variable - 11],
        17..=20 => t.reference[variable - 17],
        21 | 22 => t.integrators[variable - 21],
        23 => t.v_s,
        24 => t.v_d,
        25 => t.v_f,
        26 => t.v_b,
        27 => f64::from(t.state),
        28 => f64::from(t.flags),
        _ => f64::from(t.counts[0]),
    }
}

/// Writes every tick of `log` as a MAT-file v4 ([`MAT_VARIABLES`], each N x 1).
///
/// # Errors
/// Writing fails, or the log has more ticks than a v4 matrix can hold (2^31 - 1 rows).
pub fn write_mat(log: &Log, out: impl Write) -> io::Result<()> {
    write_mat_ticks(&log.ticks, out)
}

/// [`write_mat`] of the ticks alone.
///
/// # Errors
/// As [`write_mat`].
pub fn write_mat_ticks(ticks: &[TickRecord], out: impl Write) -> io::Result<()> {
    let rows = i32::try_from(ticks.len()).map_err(|_| {
        io::Error::new(
            io::ErrorKind::InvalidInput,
            "too many ticks for a MAT-file v4",
        )
    })?;
    let mut out = io::BufWriter::with_capacity(1 << 16, out);
    for (k, (name, _)) in MAT_VARIABLES.iter().enumerate() {
        let header = [0i32, rows, 1, 0, name.len() as i32 + 1];
        for h in header {
            out.write_all(&h.to_le_bytes())?;
        }
        out.write_all(name.as_bytes())?;
        out.write_all(&[0])?;
        for t in ticks {
            out.write_all(&value(t, k).to_le_bytes())?;
        }
    }
    out.flush()
}

/// Why bytes are not a MAT-file v4 of doubles.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MatError {
    /// Byte offset of the problem.
    pub offset: usize,
    /// What is wrong.
    pub message: String,
}

impl fmt::Display for MatError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "at byte {}: {}", self.offset, self.message)
    }
}

impl std::error::Error for MatError {}

/// One variable of a MAT-file v4: its name, rows, columns and values (column-major).
#[derive(Debug, Clone, PartialEq)]
pub struct MatVariable {
    /// The name.
    pub name: String,
    /// Rows.
    pub rows: usize,
    /// Columns.
    pub cols: usize,
    /// The values, column by column.
    pub values: Vec<f64>,
}

/// Reads a MAT-file v4 of real double matrices (what [`write_mat`] writes; other element
/// types, big-endian files and complex matrices are refused).
///
/// # Errors
/// The bytes are not such a file; never panics on any input.
pub fn read_mat(bytes: &[u8]) -> Result<Vec<MatVariable>, MatError> {
    let mut at = 0usize;
    let mut vars = Vec::new();
    let fail = |offset: usize, message: &str| MatError {
        offset,
        message: message.to_owned(),
    };
    while at < bytes.len() {
        let header = bytes
            .get(at..at + 20)
            .ok_or_else(|| fail(at, "a variable's header is cut short"))?;
        let field = |i: usize| {
            let mut b = [0u8; 4];
            b.copy_from_slice(&header[4 * i..4 * i + 4]);
            i32::from_le_bytes(b)
        };
        let (ty, rows, cols, imag, namlen) = (field(0), field(1), field(2), field(3), field(4));
        if ty != 0 {
            return Err(fail(
                at,
                &format!("type {ty}: only little-endian full double matrices (0) are read"),
            ));
        }
        if imag != 0 {
            return Err(fail(at, "complex matrices are not read"));
        }
        let (Ok(rows), Ok(cols), Ok(namlen)) = (
            usize::try_from(rows),
            usize::try_from(cols),
            usize::try_from(namlen),
        ) else {
            return Err(fail(at, "a negative size"));
        };
        at += 20;
        let name = bytes
            .get(at..at.saturating_add(namlen))
            .filter(|n| n.last() == Some(&0))
            .ok_or_else(|| fail(at, "the name is cut short or not NUL-terminated"))?;
        let name = std::str::from_utf8(&name[..namlen - 1])
            .map_err(|_| fail(at, "the name is not UTF-8"))?
            .to_owned();
        at += namlen;
        let n = rows
            .checked_mul(cols)
            .and_then(|n| n.checked_mul(8))
            .ok_or_else(|| fail(at, "the matrix is too large"))?;
        let data = bytes
            .get(at..at.saturating_add(n))
            .ok_or_else(|| fail(at, "the values are cut short"))?;
        let values = data
            .chunks_exact(8)
            .map(|c| {
                let mut b = [0u8; 8];
                b.copy_from_slice(c);
                f64::from_le_bytes(b)
            })
            .collect();
        at += n;
        vars.push(MatVariable {
            name,
            rows,
            cols,
            values,
        });
    }
    Ok(vars)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn log_of(n: usize) -> Vec<TickRecord> {
        let mut log = Vec::new();
        for k in 0..n {
            let mut t = TickRecord {
                tick: k as u64,
                time_s: k as f64 * 1e-3,
                measured: [0.1 * k as f64, -0.5, 1e-7],
                v_f: 3.5,
                v_b: f64::NAN,
                state: 2,
                ..TickRecord::default()
            };
            t.estimate[3] = -(k as f64);
            t.reference[0] = 0.3;
            t.counts[0] = -17;
            log.push(t);
        }
        log
    }

    #[test]
    fn every_variable_reads_back_bit_for_bit() {
        let log = log_of(50);
        let mut bytes = Vec::new();
        write_mat_ticks(&log, &mut bytes).unwrap();
        let vars = read_mat(&bytes).unwrap();
        assert_eq!(vars.len(), MAT_VARIABLES.len());
        for (k, v) in vars.iter().enumerate() {
            assert_eq!(v.name, MAT_VARIABLES[k].0);
            assert_eq!((v.rows, v.cols), (50, 1));
            for (t, x) in log.iter().zip(&v.values) {
                assert_eq!(value(t, k).to_bits(), x.to_bits(), "{}", v.name);
            }
        }
        let by = |n: &str| vars.iter().find(|v| v.name == n).unwrap();
        assert_eq!(by("p").values[10], 1.0);
        assert_eq!(by("e_dot").values[3], -3.0);
        assert_eq!(by("p_ref").values[0], 0.3);
        assert_eq!(by("counts_lambda").values[0], -17.0);
        assert!(by("V_b").values[0].is_nan());
        // An empty log is a file of empty columns.
        let mut empty = Vec::new();
        write_mat_ticks(&[], &mut empty).unwrap();
        assert!(read_mat(&empty).unwrap().iter().all(|v| v.rows == 0));
    }

    #[test]
    fn the_reader_refuses_what_is_not_a_v4_file_and_never_panics() {
        let mut bytes = Vec::new();
        write_mat_ticks(&log_of(3), &mut bytes).unwrap();
        for cut in 0..bytes.len() {
            let _ = read_mat(&bytes[..cut]);
        }
        for i in 0..120 {
            let mut b = bytes.clone();
            b[i] ^= 0xff;
            let _ = read_mat(&b);
        }
        let mut big_endian = bytes.clone();
        big_endian[..4].copy_from_slice(&1000i32.to_le_bytes());
        assert!(
            read_mat(&big_endian)
                .unwrap_err()
                .message
                .contains("type 1000")
        );
        assert!(read_mat(b"MATLAB 5.0 MAT-file").is_err());
    }
}
