//! SplitMix64 (Steele, Lea, Flood 2014): the one pseudo-random generator of the program. Its
//! output is fixed by its definition, not by a crate's version, which is what reproducible
//! sampling needs (design samples, CMA-ES generations, initial-condition ensembles).

/// The generator's state; the same seed gives the same sequence on every machine.
#[derive(Debug, Clone)]
pub struct SplitMix64(u64);

impl SplitMix64 {
    pub fn new(seed: u64) -> Self {
        SplitMix64(seed)
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in (0, 1): 53 random bits, never 0.
    pub fn uniform(&mut self) -> f64 {
        ((self.next_u64() >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }

    /// Uniform in [0, 1) with 53 random bits.
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform in 0..n (n > 0); the modulo bias is below 2^-40 for n below 2^24.
    pub fn below(&mut self, n: u64) -> u64 {
        self.next_u64() % n
    }

    /// Standard normal by the Box–Muller transform (one of the pair; the other is dropped so
    /// that each draw consumes exactly two uniforms).
    pub fn normal(&mut self) -> f64 {
        let (u1, u2) = (self.uniform(), self.uniform());
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

/// One 64-bit value from several (a seed and indices): each word stirred into the state by a
/// SplitMix64 step, so that neighbouring indices give unrelated streams.
pub fn stream(words: &[u64]) -> u64 {
    words.iter().fold(0x6a09_e667_f3bc_c908, |h, &w| {
        SplitMix64::new(h ^ w).next_u64()
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_sequence_is_the_published_one() {
        // SplitMix64 from seed 0: the reference values of the algorithm's definition.
        let mut r = SplitMix64::new(0);
        assert_eq!(r.next_u64(), 0xe220_a839_7b1d_cdaf);
        assert_eq!(r.next_u64(), 0x6e78_9e6a_a1b9_65f4);
    }

    #[test]
    fn streams_of_neighbouring_indices_differ_in_about_half_their_bits() {
        let a = stream(&[1, 7, 3]);
        let b = stream(&[1, 7, 4]);
        let c = stream(&[1, 8, 3]);
        for (x, y) in [(a, b), (a, c), (b, c)] {
            let d = (x ^ y).count_ones();
            assert!((16..=48).contains(&d), "{x:x} {y:x}: {d} bits differ");
        }
        assert_eq!(a, stream(&[1, 7, 3]));
    }
}
