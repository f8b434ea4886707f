//! The default seeded random number generator: PCG32 (XSH-RR 64/32) of
//! M. E. O'Neill, checked against the reference output of her `pcg32-demo`.
//!
//! Any `rand_core::Rng` can drive the core; this one is the default because
//! it is tiny (16 bytes), fast on 32-bit parts and fully specified, so a port
//! in C or Python reproduces a plan bit for bit.

use core::convert::Infallible;
use rand_core::{SeedableRng, TryRng};
use serde::{Deserialize, Serialize};

const MULTIPLIER: u64 = 6_364_136_223_846_793_005;
/// The stream used by [`Pcg32::seed_from_u64`] (the reference demo's 54).
const DEFAULT_STREAM: u64 = 54;

/// PCG32: 64-bit state, 32-bit output, one of 2^63 streams.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Pcg32 {
    state: u64,
    increment: u64,
}

impl Pcg32 {
    /// Seeds as the reference `pcg32_srandom_r(initstate, initseq)` does.
    #[must_use]
    pub fn new(init_state: u64, stream: u64) -> Self {
        let mut rng = Pcg32 {
            state: 0,
            increment: (stream << 1) | 1,
        };
        rng.step();
        rng.state = rng.state.wrapping_add(init_state);
        rng.step();
        rng
    }

    fn step(&mut self) {
        self.state = self
            .state
            .wrapping_mul(MULTIPLIER)
            .wrapping_add(self.increment);
    }

    /// The next 32-bit output.
    pub fn next_word(&mut self) -> u32 {
        let old = self.state;
        self.step();
        // Truncations are the algorithm: XSH-RR keeps bits 27..59 and the
        // top five bits choose the rotation.
        let xorshifted = (((old >> 18) ^ old) >> 27) as u32;
        let rotation = (old >> 59) as u32;
        xorshifted.rotate_right(rotation)
    }
}

impl TryRng for Pcg32 {
    type Error = Infallible;

    fn try_next_u32(&mut self) -> Result<u32, Infallible> {
        Ok(self.next_word())
    }

    fn try_next_u64(&mut self) -> Result<u64, Infallible> {
        let low = u64::from(self.next_word());
        let high = u64::from(self.next_word());
        Ok((high << 32) | low)
    }

    fn try_fill_bytes(&mut self, dst: &mut [u8]) -> Result<(), Infallible> {
        for chunk in dst.chunks_mut(4) {
            let word = self.next_word().to_le_bytes();
            for (d, s) in chunk.iter_mut().zip(word) {
                *d = s;
            }
        }
        Ok(())
    }
}

impl SeedableRng for Pcg32 {
    type Seed = [u8; 16];

    /// Little-endian: the first 8 bytes are the initial state, the last 8 the
    /// stream.
    fn from_seed(seed: [u8; 16]) -> Self {
        let mut state = [0u8; 8];
        let mut stream = [0u8; 8];
        for (i, b) in seed.iter().enumerate() {
            if let Some(slot) = state.get_mut(i) {
                *slot = *b;
            } else if let Some(slot) = stream.get_mut(i - 8) {
                *slot = *b;
            }
        }
        Pcg32::new(u64::from_le_bytes(state), u64::from_le_bytes(stream))
    }

    /// The seed is the initial state on the reference demo's stream 54, so
    /// `seed_from_u64(42)` is the demo's generator.
    fn seed_from_u64(seed: u64) -> Self {
        Pcg32::new(seed, DEFAULT_STREAM)
    }
}

/// A uniform `f32` in `[0, 1)` from 24 random bits (every value exact).
pub fn uniform01<R: rand_core::Rng + ?Sized>(rng: &mut R) -> f32 {
    const SCALE: f32 = 1.0 / (1u32 << 24) as f32;
    (rng.next_u32() >> 8) as f32 * SCALE
}

/// A uniform `f32` in `(0, 1]`, safe to take the logarithm of.
pub fn uniform_open01<R: rand_core::Rng + ?Sized>(rng: &mut R) -> f32 {
    const SCALE: f32 = 1.0 / (1u32 << 24) as f32;
    ((rng.next_u32() >> 8) + 1) as f32 * SCALE
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand_core::Rng;

    #[test]
    fn matches_the_reference_demo() {
        let mut rng = Pcg32::new(42, 54);
        let want = [
            0xa15c_02b7,
            0x7b47_f409,
            0xba1d_3330,
            0x83d2_f293,
            0xbfa4_784b,
            0xcbed_606e,
        ];
        for w in want {
            assert_eq!(rng.next_u32(), w);
        }
        assert_eq!(Pcg32::seed_from_u64(42), Pcg32::new(42, 54));
    }

    #[test]
    fn uniforms_stay_in_range() {
        let mut rng = Pcg32::seed_from_u64(1);
        for _ in 0..10_000 {
            let u = uniform01(&mut rng);
            assert!((0.0..1.0).contains(&u));
            let v = uniform_open01(&mut rng);
            assert!(v > 0.0 && v <= 1.0);
        }
    }

    #[test]
    fn seed_bytes_round_trip() {
        let mut seed = [0u8; 16];
        seed[..8].copy_from_slice(&42u64.to_le_bytes());
        seed[8..].copy_from_slice(&54u64.to_le_bytes());
        assert_eq!(Pcg32::from_seed(seed), Pcg32::new(42, 54));
    }
}
