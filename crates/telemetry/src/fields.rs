//! The one place a tick record is laid out as its `COLUMNS`: the CBOR writer and reader and
//! the CSV export all go through here.

use crate::{COLUMNS, TickRecord};

/// A field of a tick record: integer columns stay integers.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FieldValue {
    /// An integer column (tick, counts, flags, state, times in ns).
    Int(i128),
    /// A floating-point column.
    Float(f64),
}

impl FieldValue {
    /// As a float (integers converted).
    pub fn as_f64(self) -> f64 {
        match self {
            FieldValue::Int(i) => i as f64,
            FieldValue::Float(f) => f,
        }
    }
}

/// Number of columns that carry data (the rest are reserved zeros).
pub const DATA_COLUMNS: usize = 55;
/// Number of columns that carried data in versions 1 and 2 (no [`crate::TickInputs`]).
pub const DATA_COLUMNS_V2: usize = 37;

impl TickRecord {
    /// The record's fields in [`COLUMNS`] order (reserved columns are `Int(0)`).
    pub fn fields(&self) -> [FieldValue; COLUMNS.len()] {
        use FieldValue::{Float, Int};
        let mut v = [Int(0); COLUMNS.len()];
        v[0] = Int(i128::from(self.tick));
        v[1] = Float(self.time_s);
        for i in 0..3 {
            v[2 + i] = Int(i128::from(self.counts[i]));
            v[5 + i] = Float(self.measured[i]);
        }
        for i in 0..6 {
            v[8 + i] = Float(self.estimate[i]);
            v[14 + i] = Float(self.truth[i]);
        }
        for i in 0..4 {
            v[20 + i] = Float(self.reference[i]);
        }
        v[24] = Float(self.integrators[0]);
        v[25] = Float(self.integrators[1]);
        v[26] = Float(self.v_s);
        v[27] = Float(self.v_d);
        v[28] = Float(self.v_f);
        v[29] = Float(self.v_b);
        v[30] = Int(i128::from(self.flags));
        v[31] = Int(i128::from(self.state));
        for i in 0..5 {
            v[32 + i] = Int(i128::from(self.timing_ns[i]));
        }
        let n = &self.inputs;
        v[37] = Int(i128::from(n.periods));
        v[38] = Int(i128::from(n.overrun_streak));
        v[39] = Int(i128::from(n.stop_requests));
        v[40] = Int(i128::from(n.flags));
        v[41] = Float(n.joystick_xy[0]);
        v[42] = Float(n.joystick_xy[1]);
        v[43] = Int(i128::from(n.joystick_buttons));
        v[44] = Float(n.joystick_silence_s);
        v[45] = Int(i128::from(n.board_elapsed_us));
        for i in 0..3 {
            v[46 + i] = Float(f64::from(n.imu_accel_m_per_s2[i]));
            v[49 + i] = Float(f64::from(n.imu_gyro_rad_per_s[i]));
        }
        v[52] = Int(i128::from(n.read_error));
        v[53] = Int(i128::from(n.write_error));
        v[54] = Float(n.link_error_rate);
        v
    }

    /// The record as numbers in [`COLUMNS`] order.
    pub fn values(&self) -> [f64; COLUMNS.len()] {
        self.fields().map(FieldValue::as_f64)
    }

    /// A record from its fields; `get(i)` gives column `i` (`None`: missing). Integer columns
    /// must be integers in range; float columns accept integers. `data_columns` is how many
    /// columns the log's version fills: [`DATA_COLUMNS_V2`] leaves [`TickRecord::inputs`] at
    /// its default.
    ///
    /// # Errors
    /// A missing, mistyped or out-of-range field, named.
    pub fn from_fields(
        data_columns: usize,
        mut get: impl FnMut(usize) -> Option<FieldValue>,
    ) -> Result<Self, String> {
        let mut field = |i: usize| get(i).ok_or_else(|| format!("field {} is missing", COLUMNS[i]));
        let mut float = |i: usize| field(i).map(FieldValue::as_f64);
        let mut t = TickRecord {
            time_s: float(1)?,
            ..TickRecord::default()
        };
        for k in 0..3 {
            t.measured[k] = float(5 + k)?;
        }
        for k in 0..6 {
            t.estimate[k] = float(8 + k)?;
            t.truth[k] = float(14 + k)?;
        }
        for k in 0..4 {
            t.reference[k] = float(20 + k)?;
        }
        t.integrators = [float(24)?, float(25)?];
        t.v_s = float(26)?;
        t.v_d = float(27)?;
        t.v_f = float(28)?;
        t.v_b = float(29)?;
        fn int<T: TryFrom<i128>>(v: FieldValue, i: usize) -> Result<T, String> {
            match v {
                FieldValue::Int(n) => T::try_from(n)
                    .map_err(|_| format!("field {} = {n} is out of range", COLUMNS[i])),
                FieldValue::Float(f) => {
                    Err(format!("field {} = {f} is not an integer", COLUMNS[i]))
                }
            }
        }
        let mut field = |i: usize| get(i).ok_or_else(|| format!("field {} is missing", COLUMNS[i]));
        t.tick = int(field(0)?, 0)?;
        for k in 0..3 {
            t.counts[k] = int(field(2 + k)?, 2 + k)?;
        }
        t.flags = int(field(30)?, 30)?;
        t.state = int(field(31)?, 31)?;
        for k in 0..5 {
            t.timing_ns[k] = int(field(32 + k)?, 32 + k)?;
        }
        if data_columns >= DATA_COLUMNS {
            let n = &mut t.inputs;
            n.periods = int(field(37)?, 37)?;
            n.overrun_streak = int(field(38)?, 38)?;
            n.stop_requests = int(field(39)?, 39)?;
            n.flags = int(field(40)?, 40)?;
            n.joystick_xy = [field(41)?.as_f64(), field(42)?.as_f64()];
            n.joystick_buttons = int(field(43)?, 43)?;
            n.joystick_silence_s = field(44)?.as_f64();
            n.board_elapsed_us = int(field(45)?, 45)?;
            for k in 0..3 {
                // Written from f32s: narrowing gives them back exactly.
                n.imu_accel_m_per_s2[k] = field(46 + k)?.as_f64() as f32;
                n.imu_gyro_rad_per_s[k] = field(49 + k)?.as_f64() as f32;
            }
            n.read_error = int(field(52)?, 52)?;
            n.write_error = int(field(53)?, 53)?;
            n.link_error_rate = field(54)?.as_f64();
        }
        Ok(t)
    }
}
