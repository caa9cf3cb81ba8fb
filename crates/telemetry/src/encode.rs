//! A tick record's CBOR bytes, written straight into the block: the layout of
//! [`TickRecord::fields`](crate::TickRecord::fields), field by field, with no array of fields
//! in between (the tests check the two agree byte for byte).
//!
//! Every item is stored as its head byte and 8 argument bytes, however long it is; the cursor
//! then moves by the item's length, so the bytes past a short item are written over by the
//! next one (or lie past the record's end). One store per item whatever its width, and no
//! bounds check: the cursor is masked to [`ROOM_MASK`], which a record never reaches, and the
//! room is 9 bytes longer.

use crate::{COLUMNS, TickRecord, fields};

/// The longest tick record: its array header (2 bytes) and at most 9 bytes per item.
pub(crate) const TICK_MAX: usize = 2 + 9 * COLUMNS.len();
/// A power of two past [`TICK_MAX`]: where the cursor wraps (it never does).
const ROOM_MASK: usize = 1023;
/// Bytes a tick record is encoded into: past [`ROOM_MASK`] the 9 of one item.
pub(crate) const TICK_ROOM: usize = ROOM_MASK + 1 + 9;
const _: () = assert!(TICK_MAX <= ROOM_MASK);

/// The cursor over a record's room.
struct Cursor<'a> {
    out: &'a mut [u8; TICK_ROOM],
    at: usize,
}

impl Cursor<'_> {
    /// An item: its head byte, then its argument, the bytes of `arg` from the most
    /// significant (`len - 1` of them count).
    #[inline(always)]
    fn put(&mut self, head: u8, arg: u64, len: usize) {
        self.at = put(self.out, self.at, head, arg, len);
    }

    /// A major type's head with argument `v` in the shortest form (RFC 8949 section 3).
    #[inline(always)]
    fn head(&mut self, major: u8, v: u64) {
        if v < 24 {
            let at = self.at & ROOM_MASK;
            self.out[at] = major << 5 | v as u8;
            self.at = at + 1;
        } else {
            // Most of a record's integers are small: the others out of line.
            self.at = long_head(self.out, self.at, major, v);
        }
    }

    /// [`Cursor::head`] with every width inline, for the items that are rarely below 24
    /// (the tick number): no call.
    #[inline(always)]
    fn head_inline(&mut self, major: u8, v: u64) {
        let m = major << 5;
        self.at = if v < 24 {
            put(self.out, self.at, m | v as u8, 0, 1)
        } else if v <= 0xff {
            put(self.out, self.at, m | 24, v << 56, 2)
        } else if v <= 0xffff {
            put(self.out, self.at, m | 25, v << 48, 3)
        } else if v <= 0xffff_ffff {
            put(self.out, self.at, m | 26, v << 32, 5)
        } else {
            put(self.out, self.at, m | 27, v, 9)
        };
    }

    #[inline(always)]
    fn u32(&mut self, v: u32) {
        self.head(0, u64::from(v));
    }

    #[inline(always)]
    fn int(&mut self, v: i32) {
        if v >= 0 {
            self.head(0, v as u64);
        } else {
            // -1 - v, which is !v.
            self.head(1, u64::from(!v as u32));
        }
    }

    /// The shortest of half, single and double precision that holds `v` bit for bit (as
    /// ciborium writes floats; NaN: a quiet one whose payload fits, as a conversion gives
    /// back bit for bit). Decided on the bits alone.
    #[inline(always)]
    fn float(&mut self, v: f64) {
        let b = v.to_bits();
        if b & NOT_SINGLE != 0 {
            self.put(0xfb, b, 9);
        } else if b << 1 == 0 {
            // Zero, a half whose bits are the double's top 16.
            self.put(0xf9, b, 3);
        } else if b == QUIET_NAN {
            // The NaN of a record's unset fields (`f64::NAN`, an elevation reference the
            // controller has not), every tick: the half 0x7e00, as `narrower` makes it.
            self.put(0xf9, HALF_QUIET_NAN << 48, 3);
        } else {
            // Bar zero, few of a record's floats may be narrower: out of line.
            self.at = narrower(self.out, self.at, b);
        }
    }

    #[inline(always)]
    fn floats(&mut self, v: &[f64]) {
        for &x in v {
            self.float(x);
        }
    }
}

/// Stores an item at `at` (see [`Cursor::put`]); returns where the next one goes.
#[inline(always)]
fn put(out: &mut [u8; TICK_ROOM], at: usize, head: u8, arg: u64, len: usize) -> usize {
    let at = at & ROOM_MASK;
    out[at] = head;
    out[at + 1..at + 9].copy_from_slice(&arg.to_be_bytes());
    at + len
}

/// Writes `t` as a CBOR array in [`COLUMNS`] order at the start of `out`; returns its length
/// (at most [`TICK_MAX`]). Bytes of `out` past it may have been written too.
pub(crate) fn tick(out: &mut [u8; TICK_ROOM], t: &TickRecord) -> usize {
    let mut c = Cursor { out, at: 0 };
    // The array's header: 59 items, 0x98 0x3b.
    const _: () = assert!(COLUMNS.len() >= 24 && COLUMNS.len() < 256);
    c.put(0x98, (COLUMNS.len() as u64) << 56, 2);
    c.head_inline(0, t.tick);
    c.float(t.time_s);
    for v in t.counts {
        c.int(v);
    }
    c.floats(&t.measured);
    c.floats(&t.estimate);
    c.floats(&t.truth);
    c.floats(&t.reference);
    c.floats(&t.integrators);
    c.floats(&[t.v_s, t.v_d, t.v_f, t.v_b]);
    c.u32(t.flags);
    c.u32(u32::from(t.state));
    for v in t.timing_ns {
        c.u32(v);
    }
    let n = &t.inputs;
    c.u32(n.periods);
    c.u32(n.overrun_streak);
    c.u32(n.stop_requests);
    c.u32(n.flags);
    c.floats(&n.joystick_xy);
    c.u32(n.joystick_buttons);
    c.float(n.joystick_silence_s);
    c.u32(n.board_elapsed_us);
    for v in n.imu_accel_m_per_s2 {
        c.float(f64::from(v));
    }
    for v in n.imu_gyro_rad_per_s {
        c.float(f64::from(v));
    }
    c.u32(u32::from(n.read_error));
    c.u32(u32::from(n.write_error));
    c.float(n.link_error_rate);
    // The reserved columns: integer 0, one byte each (all of them in one item's store).
    const RESERVED: usize = COLUMNS.len() - fields::DATA_COLUMNS;
    const _: () = assert!(RESERVED <= 8);
    c.put(0, 0, RESERVED);
    c.at
}

/// [`Cursor::head`] past 23.
#[inline(never)]
fn long_head(out: &mut [u8; TICK_ROOM], at: usize, major: u8, v: u64) -> usize {
    let m = major << 5;
    if v <= 0xff {
        put(out, at, m | 24, v << 56, 2)
    } else if v <= 0xffff {
        put(out, at, m | 25, v << 48, 3)
    } else if v <= 0xffff_ffff {
        put(out, at, m | 26, v << 32, 5)
    } else {
        put(out, at, m | 27, v, 9)
    }
}

/// `f64::NAN`'s bits, and its half's (the sign clear, the quiet bit set, no payload).
const QUIET_NAN: u64 = 0x7ff8_0000_0000_0000;
const HALF_QUIET_NAN: u64 = 0x7e00;
const _: () = assert!(QUIET_NAN == f64::NAN.to_bits());

/// Mantissa bits a double has and a single lacks: a double with any of them set is not a
/// single (nor a half).
const NOT_SINGLE: u64 = (1 << 29) - 1;

/// [`Cursor::float`] for a double `b` without the mantissa bits a single lacks: a half, a
/// single or a double after all.
#[inline(never)]
fn narrower(out: &mut [u8; TICK_ROOM], at: usize, b: u64) -> usize {
    let sign = b & (1 << 63);
    let magnitude = b ^ sign;
    if let Some(h) = narrow::<10, -14, 15>(magnitude) {
        put(out, at, 0xf9, sign | h << 48, 3)
    } else if let Some(s) = narrow::<23, -126, 127>(magnitude) {
        put(out, at, 0xfa, sign | s << 32, 5)
    } else {
        put(out, at, 0xfb, b, 9)
    }
}

/// A float's item alone, as a record holds it.
#[cfg(test)]
pub(crate) fn float_bytes(v: f64) -> Vec<u8> {
    let mut room = [0; TICK_ROOM];
    let mut c = Cursor {
        out: &mut room,
        at: 0,
    };
    c.float(v);
    let n = c.at;
    room[..n].to_vec()
}

/// The bits of the non-negative double `magnitude` in the binary format of `P` mantissa bits
/// and normal exponents `EMIN..=EMAX` (half: 10, -14, 15; single: 23, -126, 127), if it is
/// exactly one of that format's values: its sign bit clear, in the low bits of the result.
#[inline(always)]
fn narrow<const P: u32, const EMIN: i32, const EMAX: i32>(magnitude: u64) -> Option<u64> {
    let exp = (magnitude >> 52) as i32;
    let man = magnitude & ((1 << 52) - 1);
    // The double's mantissa bits the format lacks.
    let drop = 52 - P;
    let lost = |bits: u32| man & ((1u64 << bits) - 1) != 0;
    if exp == 0 {
        // Zero; the double's subnormals are below every narrower format's.
        return (man == 0).then_some(0);
    }
    if exp == 0x7ff {
        // Infinity, and quiet NaNs whose payload fits (a signalling NaN comes back quiet).
        let quiet = man & (1 << 51) != 0;
        return (!lost(drop) && (man == 0 || quiet))
            .then(|| ((2 * EMAX + 1) as u64) << P | man >> drop);
    }
    let e = exp - 1023;
    if e > EMAX {
        None
    } else if e >= EMIN {
        (!lost(drop)).then(|| ((e + EMAX) as u64) << P | man >> drop)
    } else if e >= EMIN - P as i32 {
        // A subnormal of the format, a multiple of its smallest: the significand with its
        // leading one, shifted right by what the exponent lacks too, must lose no bits.
        let shift = drop + (EMIN - e) as u32;
        (!lost(shift)).then(|| (man | 1 << 52) >> shift)
    } else {
        None
    }
}
