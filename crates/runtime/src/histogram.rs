//! A fixed-bucket latency histogram: recording allocates nothing and takes constant time.
//!
//! Buckets are log-linear (like HdrHistogram): each power of two from 2^10 ns up is split into
//! 64 equal buckets, and values below 1024 ns fall into 16 ns wide linear buckets. So any value is resolved to within 1/64 (1.6 %)
//! of itself, up to 2^36 ns (69 s); larger values land in the last bucket. Percentiles report
//! the upper edge of the bucket they fall in; min and max are exact.

pub use heli_telemetry::Percentiles;

const SUB_BUCKETS: usize = 64;
const LINEAR_LIMIT_NS: u64 = 1024;
const LINEAR_WIDTH_NS: u64 = LINEAR_LIMIT_NS / SUB_BUCKETS as u64;
const OCTAVES: usize = 26; // 2^10 .. 2^36 ns
const BUCKETS: usize = SUB_BUCKETS * (OCTAVES + 1);

/// The histogram.
#[derive(Debug, Clone)]
pub struct Histogram {
    counts: Box<[u64; BUCKETS]>,
    total: u64,
    min: u64,
    max: u64,
}

impl Default for Histogram {
    fn default() -> Self {
        Self::new()
    }
}

impl Histogram {
    /// An empty histogram (the one allocation, at construction).
    pub fn new() -> Self {
        Self {
            counts: Box::new([0; BUCKETS]),
            total: 0,
            min: u64::MAX,
            max: 0,
        }
    }

    fn index(v: u64) -> usize {
        if v < LINEAR_LIMIT_NS {
            return (v / LINEAR_WIDTH_NS) as usize;
        }
        let octave = (63 - v.leading_zeros()) as usize; // >= 10
        if octave >= 10 + OCTAVES {
            return BUCKETS - 1;
        }
        // `(v - 2^octave) * 64 / 2^octave` as a shift: a division by a power of two the
        // compiler cannot see is one (a divide on the tick path).
        let sub =
            ((v - (1u64 << octave)) >> (octave - SUB_BUCKETS.trailing_zeros() as usize)) as usize;
        SUB_BUCKETS * (octave - 9) + sub
    }

    fn upper_edge(index: usize) -> u64 {
        if index < SUB_BUCKETS {
            return (index as u64 + 1) * LINEAR_WIDTH_NS - 1;
        }
        let octave = index / SUB_BUCKETS + 9;
        let sub = (index % SUB_BUCKETS) as u64;
        let base = 1u64 << octave;
        base + (sub + 1) * base / SUB_BUCKETS as u64 - 1
    }

    /// Records one value, ns.
    #[inline]
    pub fn record(&mut self, ns: u64) {
        self.counts[Self::index(ns)] += 1;
        self.total += 1;
        self.min = self.min.min(ns);
        self.max = self.max.max(ns);
    }

    /// Forgets every value (no allocation).
    pub fn clear(&mut self) {
        // Only the buckets between the least and the greatest value can be non-zero (the
        // bucket index grows with the value): a window of a few hundred ticks clears a few
        // buckets, not all 1,728 (69 instructions a tick at the daemon's 200-tick window).
        if self.total > 0 {
            self.counts[Self::index(self.min)..=Self::index(self.max)].fill(0);
        }
        self.total = 0;
        self.min = u64::MAX;
        self.max = 0;
    }

    /// Values recorded.
    pub fn len(&self) -> u64 {
        self.total
    }

    /// Whether nothing was recorded.
    pub fn is_empty(&self) -> bool {
        self.total == 0
    }

    /// The value below which a fraction `q` (0..=1) of the records fall, ns (bucket upper
    /// edge, capped by the exact maximum); 0 when empty.
    pub fn quantile_ns(&self, q: f64) -> u64 {
        if self.total == 0 {
            return 0;
        }
        let rank = ((q.clamp(0.0, 1.0) * self.total as f64).ceil() as u64).max(1);
        let mut seen = 0;
        for (i, &c) in self.counts.iter().enumerate() {
            seen += c;
            if seen >= rank {
                return Self::upper_edge(i).min(self.max).max(self.min);
            }
        }
        self.max
    }

    /// min / p50 / p99 / p99.9 / max in microseconds.
    pub fn percentiles(&self) -> Percentiles {
        let us = |ns: u64| ns as f64 / 1000.0;
        Percentiles {
            min: if self.total == 0 { 0.0 } else { us(self.min) },
            p50: us(self.quantile_ns(0.5)),
            p99: us(self.quantile_ns(0.99)),
            p999: us(self.quantile_ns(0.999)),
            max: us(self.max),
            samples: self.total,
        }
    }

    /// Non-empty buckets as `(upper edge ns, count)`, for text histograms.
    pub fn buckets(&self) -> impl Iterator<Item = (u64, u64)> + '_ {
        self.counts
            .iter()
            .enumerate()
            .filter(|(_, c)| **c > 0)
            .map(|(i, c)| (Self::upper_edge(i), *c))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_value_lands_in_a_bucket_that_holds_it() {
        for v in [
            0u64,
            1,
            15,
            16,
            1023,
            1024,
            1025,
            2047,
            2048,
            5000,
            1_000_000,
            123_456_789,
            1 << 35,
        ] {
            let i = Histogram::index(v);
            assert!(Histogram::upper_edge(i) >= v, "{v}");
            if i > 0 {
                assert!(Histogram::upper_edge(i - 1) < v, "{v}");
            }
            // 1.6 % resolution above the linear range.
            if v >= 1024 {
                assert!(
                    (Histogram::upper_edge(i) - v) as f64 <= v as f64 / 64.0 + 1.0,
                    "{v}"
                );
            }
        }
    }

    #[test]
    fn percentiles_of_a_known_distribution() {
        let mut h = Histogram::new();
        for v in 1..=1000u64 {
            h.record(v * 1000); // 1 us .. 1 ms
        }
        let p = h.percentiles();
        assert_eq!(p.samples, 1000);
        assert_eq!(p.min, 1.0);
        assert_eq!(p.max, 1000.0);
        assert!((p.p50 - 500.0).abs() <= 500.0 / 64.0 + 0.001, "{p:?}");
        assert!((p.p99 - 990.0).abs() <= 990.0 / 64.0 + 0.001, "{p:?}");
        assert!(p.p999 <= 1000.0 && p.p999 >= 999.0 - 16.0, "{p:?}");
    }

    #[test]
    fn the_bucket_index_is_the_log_linear_formula() {
        let formula = |v: u64| -> usize {
            if v < LINEAR_LIMIT_NS {
                return (v / LINEAR_WIDTH_NS) as usize;
            }
            let octave = (63 - v.leading_zeros()) as usize;
            if octave >= 10 + OCTAVES {
                return BUCKETS - 1;
            }
            let base = 1u64 << octave;
            SUB_BUCKETS * (octave - 9) + ((v - base) * SUB_BUCKETS as u64 / base) as usize
        };
        let mut x = 99u64;
        for _ in 0..200_000 {
            x = x
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            let v = (x >> 24) >> (x % 41);
            assert_eq!(Histogram::index(v), formula(v), "{v}");
        }
        for shift in 0..64 {
            for v in [(1u64 << shift) - 1, 1u64 << shift, (1u64 << shift) | 1] {
                assert_eq!(Histogram::index(v), formula(v), "{v}");
            }
        }
    }

    #[test]
    fn clearing_forgets_every_bucket_it_recorded() {
        // clear() zeroes only the buckets from min's to max's: that holds because the bucket
        // index never decreases with the value.
        let mut previous = 0;
        for shift in 0..40 {
            for v in [
                (1u64 << shift).saturating_sub(1),
                1u64 << shift,
                (1u64 << shift) + 7,
            ] {
                let i = Histogram::index(v);
                assert!(i >= previous, "index({v}) = {i} < {previous}");
                previous = i;
            }
        }
        let mut h = Histogram::new();
        let mut x = 12_345u64;
        for round in 0..5 {
            for _ in 0..1000 {
                x = x.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
                h.record((x >> 20) >> (x % 40));
            }
            h.record(u64::MAX >> round);
            h.clear();
            assert!(h.counts.iter().all(|&c| c == 0), "round {round}");
            assert!(h.is_empty());
            assert_eq!(h.quantile_ns(0.99), 0);
        }
        h.record(5_000);
        assert_eq!(h.len(), 1);
        assert_eq!(h.buckets().count(), 1);
    }

    #[test]
    fn an_empty_histogram_says_zero() {
        let p = Histogram::new().percentiles();
        assert_eq!((p.min, p.p50, p.max, p.samples), (0.0, 0.0, 0.0, 0));
    }
}
