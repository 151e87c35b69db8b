//! SplitMix64 (Steele, Lea and Flood, 2014): a tiny deterministic generator, so that seeded
//! inputs (the self-test's, the tests') are the same on every run and every machine.

/// The generator's state; `SplitMix64(seed)` starts it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SplitMix64(pub u64);

impl SplitMix64 {
    /// The next 64 random bits.
    #[expect(
        clippy::should_implement_trait,
        reason = "an endless generator, not an Iterator of Options"
    )]
    pub fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in `0..n` (with the small modulo bias of `% n`); `n` must not be 0.
    pub fn below(&mut self, n: u64) -> u64 {
        self.next() % n
    }

    /// Uniform in `lo..hi` (`hi > lo`).
    pub fn range(&mut self, lo: i64, hi: i64) -> i64 {
        lo + (self.next() % (hi - lo) as u64) as i64
    }

    /// Uniform in [0, 1), 24 bits.
    pub fn unit(&mut self) -> f32 {
        (self.next() >> 40) as f32 / (1u64 << 24) as f32
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The reference sequence of SplitMix64 from seed 0 (as in Vigna's `splitmix64.c`).
    #[test]
    fn the_sequence_is_splitmix64() {
        let mut r = SplitMix64(0);
        assert_eq!(r.next(), 0xe220_a839_7b1d_cdaf);
        assert_eq!(r.next(), 0x6e78_9e6a_a1b9_65f4);
        assert_eq!(r.next(), 0x06c4_5d18_8009_454f);
        let u = SplitMix64(1).unit();
        assert!((0.0..1.0).contains(&u));
        assert!(SplitMix64(5).below(3) < 3);
        assert!((-4..9).contains(&SplitMix64(6).range(-4, 9)));
    }
}
