//! The per-shape random stream: SplitMix64, cheap enough to give every shape its own.
//!
//! A child's stream is derived from its parent's current state and the child's index, so a
//! shape's randomness depends only on its path from the root, and parallel derivations are
//! bit-identical to serial ones (rules/README.md, "Determinism and limits").

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Rng(u64);

const GOLDEN: u64 = 0x9E37_79B9_7F4A_7C15;

pub fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl Rng {
    pub fn new(seed: u64) -> Rng {
        Rng(mix64(seed ^ 0x005E_ED0F_C6A0))
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(GOLDEN);
        mix64(self.0)
    }

    /// Uniform in [0, 1), 53 bits.
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    pub fn child(&self, index: u64) -> Rng {
        Rng(mix64(self.0 ^ mix64(index.wrapping_add(1).wrapping_mul(GOLDEN))))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn children_differ_and_are_reproducible() {
        let r = Rng::new(7);
        assert_eq!(r.child(3), Rng::new(7).child(3));
        assert_ne!(r.child(0), r.child(1));
        let mut a = r;
        let x = a.next_f64();
        assert!((0.0..1.0).contains(&x));
    }
}
