//! Helpers shared by the workspace's tests (a dev-dependency only; never a dependency of a
//! library): [`Rng`], a small seeded generator, [`mutate`], the structure-blind damage the
//! parsers' fuzz tests apply to real files, and [`counting`], the allocator of the `no_alloc`
//! tests.

pub mod counting;

use std::path::PathBuf;

/// xorshift64*: a small seeded generator, so a test's data follows from its seed alone.
#[derive(Debug, Clone)]
pub struct Rng(pub u64);

impl Rng {
    /// A generator for `seed` (any value; mixed so that nearby seeds give unrelated streams).
    pub fn seeded(seed: u64) -> Self {
        Self(seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1)
    }

    /// The next 64 random bits.
    pub fn bits(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }

    /// Uniform in [-1, 1).
    pub fn symmetric(&mut self) -> f64 {
        (self.bits() >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }

    /// Uniform in `0..n` (`n > 0`).
    pub fn below(&mut self, n: usize) -> usize {
        (self.bits() % n.max(1) as u64) as usize
    }
}

/// Applies 1 to 4 random mutations to `bytes`: bit flips, bytes set to 0x00/0xff/random,
/// 4- or 8-byte fields overwritten with extreme integers (what forged length fields look
/// like), ranges deleted, duplicated or filled with random bytes, numbers in text replaced by
/// extreme or non-finite ones, and cuts. Deterministic in `seed`.
pub fn mutate(bytes: &[u8], seed: u64) -> Vec<u8> {
    let mut rng = Rng::seeded(seed);
    let mut b = bytes.to_vec();
    let count = 1 + rng.below(4);
    for _ in 0..count {
        if b.is_empty() {
            b.push(rng.bits() as u8);
            continue;
        }
        let at = rng.below(b.len());
        match rng.below(9) {
            0 => b[at] ^= 1 << rng.below(8),
            1 => b[at] = [0x00, 0xff, rng.bits() as u8][rng.below(3)],
            2 => {
                let v: u64 = [0, 1, u64::from(u32::MAX), u64::MAX, 1 << 31, 1 << 40][rng.below(6)];
                let width = if rng.below(2) == 0 { 4 } else { 8 };
                for (k, byte) in v.to_le_bytes().iter().take(width).enumerate() {
                    if let Some(x) = b.get_mut(at + k) {
                        *x = *byte;
                    }
                }
            }
            3 => {
                let end = (at + 1 + rng.below(64)).min(b.len());
                b.drain(at..end);
            }
            4 => {
                let end = (at + 1 + rng.below(256)).min(b.len());
                let copy = b[at..end].to_vec();
                b.splice(at..at, copy);
            }
            5 => {
                let end = (at + 1 + rng.below(32)).min(b.len());
                for x in &mut b[at..end] {
                    *x = rng.bits() as u8;
                }
            }
            6 => b.truncate(at),
            7 => {
                let inserted: Vec<u8> = (0..1 + rng.below(16)).map(|_| rng.bits() as u8).collect();
                b.splice(at..at, inserted);
            }
            _ => replace_number(&mut b, at, &mut rng),
        }
    }
    b
}

/// Replaces the first decimal number at or after `at` (text files) by an extreme one.
fn replace_number(b: &mut Vec<u8>, at: usize, rng: &mut Rng) {
    let Some(start) = (at..b.len()).find(|&i| b[i].is_ascii_digit()) else {
        return;
    };
    let end = (start..b.len())
        .find(|&i| !(b[i].is_ascii_digit() || b[i] == b'.' || b[i] == b'e' || b[i] == b'-'))
        .unwrap_or(b.len());
    let with = [
        "1e308",
        "1e999",
        "NaN",
        "inf",
        "-0",
        "0",
        "1e-320",
        "99999999999999999999",
    ][rng.below(8)];
    b.splice(start..end, with.bytes());
}

/// How many cases a fuzz test runs: `CAPL_FUZZ_CASES` if set, else `default` (what CI runs,
/// a few seconds per parser).
pub fn fuzz_cases(default: u32) -> u32 {
    std::env::var("CAPL_FUZZ_CASES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(default)
}

/// A scratch directory for one test, unique to this process.
///
/// # Panics
/// When the system's temporary directory is not writable.
pub fn scratch_dir(test: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("capl-{test}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("the temporary directory is writable");
    dir
}

/// The workspace's root directory (for the shipped `datasets/`).
pub fn workspace_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mutations_change_the_bytes_and_follow_the_seed() {
        let text = b"<robot name=\"r\"><joint name=\"j\"><limit lower=\"-1.5\"/></joint></robot>";
        let mut changed = 0;
        for seed in 0..200 {
            let a = mutate(text, seed);
            assert_eq!(a, mutate(text, seed));
            if a != text {
                changed += 1;
            }
        }
        assert!(changed > 180, "{changed} of 200 changed");
    }

    #[test]
    fn the_generator_is_uniform_enough() {
        let mut r = Rng::seeded(3);
        let v: Vec<f64> = (0..10_000).map(|_| r.symmetric()).collect();
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        assert!(mean.abs() < 0.03, "{mean}");
        assert!(v.iter().all(|x| (-1.0..1.0).contains(x)));
    }
}
