//! A small deterministic generator (xorshift) for the crate's bit-for-bit comparisons.

/// Xorshift64; the state must not be zero.
pub(crate) struct Rng(pub(crate) u64);

impl Rng {
    pub(crate) fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }

    /// Mostly ordinary values in (-1, 1), one in `special` of them a signed zero, a value
    /// times `tiny` or one times `huge` (a quarter each of those, from the same draw).
    pub(crate) fn value_with(&mut self, special: u64, tiny: f64, huge: f64) -> f64 {
        let r = self.next();
        let x = (r >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0;
        match r % special {
            0 => 0.0,
            1 => -0.0,
            2 => x * tiny,
            3 => x * huge,
            _ => x,
        }
    }
}
