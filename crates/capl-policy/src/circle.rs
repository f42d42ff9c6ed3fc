//! The circle of eq 39 from sums: the plane-coordinate moments behind
//! [`PlanarTaskFeatures::fit_circle`](crate::PlanarTaskFeatures::fit_circle), the check that
//! the path goes round it, and the wander statistics that make it attract. Each is a sum over
//! samples, or over consecutive samples, so blocks of a recording read in parallel merge into
//! what one pass over all samples gives: the planar-task policy of streaming learning.

use std::f64::consts::{FRAC_PI_4, PI, TAU};

use capl_kinematics::nalgebra::{Matrix3, Vector3};

use crate::error::{PolicyError, Result};
use crate::planar::KappaBasis;

/// Monomials `a^i b^j` with `i + j ≤ 3`, in storage order.
const POWERS: [(usize, usize); 10] = [
    (0, 0),
    (1, 0),
    (0, 1),
    (2, 0),
    (1, 1),
    (0, 2),
    (3, 0),
    (2, 1),
    (1, 2),
    (0, 3),
];

fn slot(i: usize, j: usize) -> usize {
    POWERS
        .iter()
        .position(|&p| p == (i, j))
        .expect("a monomial of order at most 3")
}

fn binomial(n: usize, k: usize) -> f64 {
    match (n, k) {
        (_, 0) => 1.0,
        (n, k) if k == n => 1.0,
        (2, 1) => 2.0,
        (3, _) => 3.0,
        _ => 0.0,
    }
}

/// The moments `Σ dₓ^i d_y^j` (`i + j ≤ 3`) of plane coordinates `v` about a reference point
/// `c` (`d = v - c`): what the algebraic circle fit of eq 39's circle needs. Partial moments
/// of blocks merge exactly (a merge moves the other's moments to this reference by the
/// binomial expansion); the reference is the first point pushed, so the sums stay of the size
/// of the path, not of its distance from the origin.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CircleMoments {
    reference: [f64; 2],
    m: [f64; 10],
    count: usize,
}

impl Default for CircleMoments {
    fn default() -> Self {
        Self::new()
    }
}

impl CircleMoments {
    /// No points.
    pub fn new() -> Self {
        Self {
            reference: [0.0; 2],
            m: [0.0; 10],
            count: 0,
        }
    }

    /// Points pushed or merged.
    pub fn count(&self) -> usize {
        self.count
    }

    /// Adds the point `v`.
    pub fn push(&mut self, v: [f64; 2]) {
        if self.count == 0 {
            self.reference = v;
        }
        let (a, b) = (v[0] - self.reference[0], v[1] - self.reference[1]);
        let (a2, b2) = (a * a, b * b);
        let terms = [1.0, a, b, a2, a * b, b2, a2 * a, a2 * b, a * b2, b2 * b];
        for (m, t) in self.m.iter_mut().zip(terms) {
            *m += t;
        }
        self.count += 1;
    }

    /// The moments about `to` instead of the reference.
    fn shifted(&self, to: [f64; 2]) -> [f64; 10] {
        let (dx, dy) = (to[0] - self.reference[0], to[1] - self.reference[1]);
        let pow = |x: f64, k: usize| (0..k).fold(1.0, |p, _| p * -x);
        let mut out = [0.0; 10];
        for (o, &(i, j)) in out.iter_mut().zip(&POWERS) {
            for k in 0..=i {
                for l in 0..=j {
                    *o += binomial(i, k)
                        * binomial(j, l)
                        * pow(dx, i - k)
                        * pow(dy, j - l)
                        * self.m[slot(k, l)];
                }
            }
        }
        out
    }

    /// Adds `other`'s points.
    pub fn merge(&mut self, other: &Self) {
        if other.count == 0 {
            return;
        }
        if self.count == 0 {
            *self = other.clone();
            return;
        }
        let moved = other.shifted(self.reference);
        for (m, o) in self.m.iter_mut().zip(moved) {
            *m += o;
        }
        self.count += other.count;
    }

    /// The algebraic least-squares circle of the points (`min Σ (‖v‖² - 2cᵀv - d)²`,
    /// `ρ² = d + ‖c‖²`, solved about the points' mean for conditioning), before
    /// [`CircleCoverage`] checks that the path goes round it.
    ///
    /// # Errors
    /// [`PolicyError::Empty`] without points; [`PolicyError::InvalidOption`] when the points
    /// are not a loop (a point or a line: singular normal equations or no positive radius).
    pub fn circle(&self) -> Result<KappaBasis> {
        if self.count == 0 {
            return Err(PolicyError::Empty {
                what: "circle fit of the demonstrated tool path",
            });
        }
        let t = self.count as f64;
        let mean = [
            self.reference[0] + self.m[1] / t,
            self.reference[1] + self.m[2] / t,
        ];
        let c = self.shifted(mean);
        let m = |i, j| c[slot(i, j)];
        // Normal equations in (2c_x, 2c_y, d) for rows [x, y, 1] and targets x² + y².
        let g = Matrix3::new(
            m(2, 0),
            m(1, 1),
            m(1, 0),
            m(1, 1),
            m(0, 2),
            m(0, 1),
            m(1, 0),
            m(0, 1),
            t,
        ) / t;
        let rhs = Vector3::new(m(3, 0) + m(1, 2), m(2, 1) + m(0, 3), m(2, 0) + m(0, 2)) / t;
        let not_a_loop = || PolicyError::InvalidOption {
            name: "κ circle radius",
            value: 0.0,
            hint: "the demonstrated tool path is not a loop in the plane (a point or a line); \
                   use the cubic or linear κ basis",
        };
        let sol = g.lu().solve(&rhs).ok_or_else(not_a_loop)?;
        let centre = [sol[0] / 2.0, sol[1] / 2.0];
        let rho2 = sol[2] + centre[0] * centre[0] + centre[1] * centre[1];
        if !(rho2.is_finite() && rho2 > 0.0) {
            return Err(not_a_loop());
        }
        let basis = KappaBasis::Circle {
            centre: [centre[0] + mean[0], centre[1] + mean[1]],
            radius: rho2.sqrt(),
        };
        basis.check()?;
        Ok(basis)
    }
}

/// Which of 8 directions about a circle's centre a path visits: a loop goes round its centre,
/// so it must visit at least [`CircleCoverage::REQUIRED`] (a stroke along a line fits a huge
/// circle seen from one direction). Blocks merge by union.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CircleCoverage {
    centre: [f64; 2],
    sectors: u8,
}

impl CircleCoverage {
    /// Directions of 8 a loop must visit.
    pub const REQUIRED: usize = 6;

    /// No points yet, about `centre`.
    pub fn new(centre: [f64; 2]) -> Self {
        Self { centre, sectors: 0 }
    }

    /// Marks the direction of `v`.
    pub fn push(&mut self, v: [f64; 2]) {
        let a = (v[1] - self.centre[1]).atan2(v[0] - self.centre[0]);
        let k = ((a + PI) / FRAC_PI_4) as usize;
        self.sectors |= 1 << k.min(7);
    }

    /// Adds `other`'s directions.
    pub fn merge(&mut self, other: &Self) {
        self.sectors |= other.sectors;
    }

    /// Directions visited.
    pub fn covered(&self) -> usize {
        self.sectors.count_ones() as usize
    }

    /// Errors unless the path visited [`REQUIRED`](Self::REQUIRED) directions.
    ///
    /// # Errors
    /// [`PolicyError::InvalidOption`] naming the count.
    pub fn check(&self) -> Result<()> {
        let covered = self.covered();
        if covered < Self::REQUIRED {
            return Err(PolicyError::InvalidOption {
                name: "directions (of 8) around the circle's centre that the path covers",
                value: covered as f64,
                hint: "the demonstrated tool path is not a loop in the plane (it stays on one \
                       side of its best-fitting circle's centre); use the cubic or linear κ basis",
            });
        }
        Ok(())
    }
}

/// How one demonstration wanders off its own circle: the autocorrelation of its distance to
/// the circle `f` (mean removed) at lags `0, 1, …` up to where it first falls below half of
/// `1/e`, and the loop phase it travels per sample. What
/// [`PlanarTaskPolicy::attract`](crate::PlanarTaskPolicy::attract) needs of it.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct DemoWander {
    /// `(Σ_k f_k f_{k+l}, Σ f² (T - l) / T)` per lag `l` (mean removed).
    pub(crate) lags: Vec<(f64, f64)>,
    /// `Σ |Δθ|` over consecutive samples (rad), `θ` the phase about the circle's centre.
    pub(crate) phase: f64,
    /// Consecutive pairs in `phase`.
    pub(crate) steps: usize,
    /// No more lags are needed (the autocorrelation fell, or half the length was reached).
    pub(crate) complete: bool,
}

impl DemoWander {
    /// The wander of the distances `f` (not centred) and phases `theta` of one demonstration's
    /// consecutive samples: the lags computed until the autocorrelation falls.
    pub(crate) fn of_sequence(f: &mut [f64], theta: &[f64]) -> Self {
        let mut phase = 0.0;
        for w in theta.windows(2) {
            phase += wrapped(w[1] - w[0]).abs();
        }
        let steps = theta.len().saturating_sub(1);
        let mean = f.iter().sum::<f64>() / f.len().max(1) as f64;
        f.iter_mut().for_each(|x| *x -= mean);
        let var: f64 = f.iter().map(|x| x * x).sum();
        let mut lags = Vec::new();
        let mut c = [0.0; LANES];
        'lags: for l0 in (0..f.len() / 2).step_by(LANES) {
            let w = LANES.min(f.len() / 2 - l0);
            lag_sums(f, l0, &mut c[..w]);
            for (i, &c) in c[..w].iter().enumerate() {
                let l = l0 + i;
                lags.push((c, var * (f.len() - l) as f64 / f.len() as f64));
                if decorrelated(c, var) {
                    break 'lags;
                }
            }
        }
        Self {
            lags,
            phase,
            steps,
            complete: true,
        }
    }

    /// `true` when no more lags are needed.
    pub fn is_complete(&self) -> bool {
        self.complete
    }

    /// Lags computed so far (the next window starts here).
    pub fn lags(&self) -> usize {
        self.lags.len()
    }

    /// The loop phase `Θ_c` over which the pooled autocorrelation of `wanders` falls below
    /// `1/e` (the decorrelation lag times the mean phase per sample), or `None` without
    /// phase or lags.
    pub(crate) fn decorrelation_phase(wanders: &[DemoWander]) -> Option<f64> {
        let (mut phase, mut steps) = (0.0, 0usize);
        let mut lags: Vec<(f64, f64)> = Vec::new();
        for w in wanders {
            phase += w.phase;
            steps += w.steps;
            for (l, &(c, v)) in w.lags.iter().enumerate() {
                if lags.len() <= l {
                    lags.push((0.0, 0.0));
                }
                lags[l].0 += c;
                lags[l].1 += v;
            }
        }
        if steps == 0 || lags.is_empty() {
            return None;
        }
        let decorrelation = lags
            .iter()
            .position(|&(c, v)| v > 0.0 && c / v < (-1.0f64).exp())
            .unwrap_or(lags.len())
            .max(1);
        let theta_c = decorrelation as f64 * phase / steps as f64;
        (theta_c.is_finite() && theta_c > 0.0).then_some(theta_c)
    }
}

/// Lags summed together by [`lag_sums`] and [`cross_lag_sums`]: independent accumulators, so
/// the sums vectorise and pipeline while each lag is still added in sample order (the same
/// bits as one lag at a time).
const LANES: usize = 8;

/// `out[i] = Σ_k f[k] f[k + l]` with `l = from + i` over the pairs inside `f` (0 for a lag as
/// long as `f`), each lag summed in the order of `k`.
fn lag_sums(f: &[f64], from: usize, out: &mut [f64]) {
    let n = f.len();
    for (g, out) in out.chunks_mut(LANES).enumerate() {
        let l0 = from + g * LANES;
        if out.len() < LANES || l0 + LANES > n {
            for (i, o) in out.iter_mut().enumerate() {
                let l = l0 + i;
                *o = 0.0;
                for k in 0..n.saturating_sub(l) {
                    *o += f[k] * f[k + l];
                }
            }
            continue;
        }
        // Every lane has the pairs k < m; lane i also k in m..n - l0 - i.
        let m = n - (l0 + LANES - 1);
        let mut acc = [0.0; LANES];
        for (a, g) in f[..m].iter().zip(f[l0..].windows(LANES)) {
            for i in 0..LANES {
                acc[i] += a * g[i];
            }
        }
        for (i, o) in out.iter_mut().enumerate() {
            for k in m..n - l0 - i {
                acc[i] += f[k] * f[k + l0 + i];
            }
            *o = acc[i];
        }
    }
}

/// Adds to `s[i]` the pairs of lag `l = from + i` across a boundary:
/// `Σ_{j=1..l} tail[T - j] head[l - j]` over the indices inside `tail` (its last `T` values
/// before the boundary) and `head` (the first values after it), in the order of `j`.
fn cross_lag_sums(tail: &[f64], head: &[f64], from: usize, s: &mut [f64]) {
    let t = tail.len();
    for (g, s) in s.chunks_mut(LANES).enumerate() {
        let l0 = from + g * LANES;
        if s.len() < LANES || head.len() + 1 < l0 + LANES {
            for (i, s) in s.iter_mut().enumerate() {
                let l = l0 + i;
                for j in 1..=l.min(t) {
                    if l - j < head.len() {
                        *s += tail[t - j] * head[l - j];
                    }
                }
            }
            continue;
        }
        // Every lane has j ≤ min(l0, T) (head indices l0 + i - j < head.len()); lane i also
        // j in l0 + 1..=min(l0 + i, T).
        let mut acc = [0.0; LANES];
        acc.copy_from_slice(s);
        for j in 1..=l0.min(t) {
            let a = tail[t - j];
            let h = &head[l0 - j..l0 - j + LANES];
            for i in 0..LANES {
                acc[i] += a * h[i];
            }
        }
        for (i, s) in s.iter_mut().enumerate() {
            for j in l0 + 1..=(l0 + i).min(t) {
                acc[i] += tail[t - j] * head[l0 + i - j];
            }
            *s = acc[i];
        }
    }
}

/// A demonstration's own lag stops when its autocorrelation falls below half of `1/e`.
fn decorrelated(c: f64, var: f64) -> bool {
    c < var * (-1.0f64).exp() * 0.5
}

fn wrapped(dt: f64) -> f64 {
    dt - TAU * (dt / TAU).round()
}

/// [`DemoWander`] from consecutive blocks of one demonstration: per block the distances `f`
/// and phases `θ` of its samples ([`block`](Self::block)), the lag sums `Σ f_k f_{k+l}` for a
/// window of lags within it, and its first and last values, so that merging consecutive
/// blocks adds the pairs across their boundary. The mean is removed at the end from the
/// plain sums (`Σ (f_k - μ)(f_{k+l} - μ)` from `Σ f_k f_{k+l}`, `Σ f` and the sums of the
/// first and last `l` values). A window that ends before the autocorrelation falls leaves the
/// demonstration incomplete: another pass with the next window continues it.
#[derive(Debug, Clone, PartialEq)]
pub struct CircleWander {
    centre: [f64; 2],
    radius: f64,
    /// Lags `from..from + width`.
    from: usize,
    width: usize,
    start: usize,
    len: usize,
    sum: f64,
    sum_sq: f64,
    /// The first and last `from + width` values of `f`.
    head: Vec<f64>,
    tail: Vec<f64>,
    /// `Σ f_k f_{k+l}` per lag of the window.
    s: Vec<f64>,
    phase: f64,
    steps: usize,
    first_theta: f64,
    last_theta: f64,
    /// A merge of blocks that were not consecutive.
    gap: bool,
}

impl CircleWander {
    /// Empty statistics about the circle `basis` (a [`KappaBasis::Circle`]; other bases give
    /// no wander) for the lags `from..from + width`.
    pub fn new(basis: KappaBasis, from: usize, width: usize) -> Self {
        let (centre, radius) = match basis {
            KappaBasis::Circle { centre, radius } => (centre, radius),
            _ => ([0.0; 2], 0.0),
        };
        Self {
            centre,
            radius,
            from,
            width,
            start: 0,
            len: 0,
            sum: 0.0,
            sum_sq: 0.0,
            head: Vec::new(),
            tail: Vec::new(),
            s: vec![0.0; width],
            phase: 0.0,
            steps: 0,
            first_theta: 0.0,
            last_theta: 0.0,
            gap: false,
        }
    }

    /// The first lag of this window.
    pub fn from(&self) -> usize {
        self.from
    }

    /// Statistics of the consecutive samples `first, first + 1, …` of the demonstration with
    /// plane coordinates `v` (a fresh `empty`'s window and circle).
    pub fn block(empty: &Self, first: usize, v: &[[f64; 2]]) -> Self {
        let mut out = empty.clone();
        out.start = first;
        out.len = v.len();
        let f: Vec<f64> = v
            .iter()
            .map(|p| (p[0] - out.centre[0]).hypot(p[1] - out.centre[1]) - out.radius)
            .collect();
        let theta: Vec<f64> = v
            .iter()
            .map(|p| (p[1] - out.centre[1]).atan2(p[0] - out.centre[0]))
            .collect();
        for w in theta.windows(2) {
            out.phase += wrapped(w[1] - w[0]).abs();
        }
        out.steps = theta.len().saturating_sub(1);
        if let (Some(a), Some(b)) = (theta.first(), theta.last()) {
            (out.first_theta, out.last_theta) = (*a, *b);
        }
        out.sum = f.iter().sum();
        out.sum_sq = f.iter().map(|x| x * x).sum();
        lag_sums(&f, out.from, &mut out.s);
        let h = out.from + out.width;
        out.head = f[..f.len().min(h)].to_vec();
        out.tail = f[f.len().saturating_sub(h)..].to_vec();
        out
    }

    /// Appends the consecutive samples of `next` (the blocks that follow this one).
    pub fn merge(&mut self, next: Self) {
        if next.len == 0 {
            return;
        }
        if self.len == 0 {
            let gap = self.gap;
            *self = next;
            self.gap |= gap;
            return;
        }
        if next.start != self.start + self.len || next.width != self.width {
            self.gap = true;
        }
        // Pairs (k, k + l) with k here and k + l in `next`.
        cross_lag_sums(&self.tail, &next.head, self.from, &mut self.s);
        for (s, n) in self.s.iter_mut().zip(&next.s) {
            *s += n;
        }
        self.phase += next.phase + wrapped(next.first_theta - self.last_theta).abs();
        self.steps += next.steps + 1;
        self.last_theta = next.last_theta;
        self.sum += next.sum;
        self.sum_sq += next.sum_sq;
        let h = self.from + self.width;
        if self.head.len() < h {
            let more = (h - self.head.len()).min(next.head.len());
            self.head.extend_from_slice(&next.head[..more]);
        }
        let mut tail = std::mem::take(&mut self.tail);
        tail.extend_from_slice(&next.tail);
        let cut = tail.len().saturating_sub(h);
        self.tail = tail.split_off(cut);
        self.len += next.len;
        self.gap |= next.gap;
    }

    /// Continues `earlier` (the lags of the windows before this one, empty for the first)
    /// with this window's lags, until the autocorrelation falls below half of `1/e` or half
    /// the length is reached.
    ///
    /// # Errors
    /// [`PolicyError::InvalidOption`] when the blocks merged were not consecutive samples, or
    /// the window does not start where `earlier` ends.
    pub fn finish(&self, earlier: DemoWander) -> Result<DemoWander> {
        if self.gap || earlier.lags.len() != self.from {
            return Err(PolicyError::InvalidOption {
                name: "wander window (consecutive blocks from the lag where the last ended)",
                value: self.from as f64,
                hint: "merge the blocks of one demonstration in order, each window from the \
                       lag the previous one ended at",
            });
        }
        let t = self.len as f64;
        let mut out = earlier;
        if self.from == 0 {
            out.phase = self.phase;
            out.steps = self.steps;
        }
        out.complete = true;
        if self.len == 0 {
            return Ok(out);
        }
        let mu = self.sum / t;
        let var = self.sum_sq - t * mu * mu;
        let (mut first, mut last) = (0.0, 0.0);
        for l in 0..self.from {
            first += self.head.get(l).copied().unwrap_or(0.0);
            last += self
                .tail
                .len()
                .checked_sub(l + 1)
                .map_or(0.0, |i| self.tail[i]);
        }
        // At lag l, `first` and `last` are the sums of the first and last l values.
        for (i, &s) in self.s.iter().enumerate() {
            let l = self.from + i;
            if l >= self.len / 2 {
                return Ok(out);
            }
            let c = s - mu * ((self.sum - last) + (self.sum - first)) + (t - l as f64) * mu * mu;
            out.lags.push((c, var * (t - l as f64) / t));
            if decorrelated(c, var) {
                return Ok(out);
            }
            first += self.head[l];
            last += self.tail[self.tail.len() - 1 - l];
        }
        out.complete = self.from + self.width >= self.len / 2;
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn path(seed: u64, len: usize) -> Vec<[f64; 2]> {
        // A wobbly loop about (0.3, -0.2), radius 0.1, with a slow radial wander.
        let mut s = seed | 1;
        let mut noise = move || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        let mut r = 0.0;
        (0..len)
            .map(|k| {
                r = 0.97 * r + 0.002 * noise();
                let a = k as f64 * 0.05;
                [0.3 + (0.1 + r) * a.cos(), -0.2 + (0.1 + r) * a.sin()]
            })
            .collect()
    }

    fn split(len: usize, cuts: &[usize]) -> Vec<(usize, usize)> {
        let mut at: Vec<usize> = cuts.iter().map(|c| c % (len + 1)).collect();
        at.push(0);
        at.push(len);
        at.sort_unstable();
        at.dedup();
        at.windows(2).map(|w| (w[0], w[1])).collect()
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(24))]

        /// Moments of blocks merged in any grouping give the circle of all points at once.
        #[test]
        fn merged_moments_fit_the_circle_of_all_points(
            seed in any::<u64>(), len in 40usize..400, cuts in prop::collection::vec(any::<usize>(), 0..5)
        ) {
            let v = path(seed, len);
            let mut all = CircleMoments::new();
            v.iter().for_each(|p| all.push(*p));
            let mut merged = CircleMoments::new();
            for (a, b) in split(len, &cuts) {
                let mut part = CircleMoments::new();
                v[a..b].iter().for_each(|p| part.push(*p));
                merged.merge(&part);
            }
            let (KappaBasis::Circle { centre: c1, radius: r1 }, KappaBasis::Circle { centre: c2, radius: r2 }) =
                (all.circle().unwrap(), merged.circle().unwrap()) else { panic!("a circle") };
            prop_assert!((c1[0] - 0.3).abs() < 0.02 && (c1[1] + 0.2).abs() < 0.02 && (r1 - 0.1).abs() < 0.02);
            prop_assert!((c1[0] - c2[0]).abs() < 1e-12 && (c1[1] - c2[1]).abs() < 1e-12);
            prop_assert!((r1 - r2).abs() < 1e-12);
        }

        /// Consecutive blocks' wander statistics, merged and finished window by window, give the
        /// lags of the whole sequence.
        #[test]
        fn merged_wander_is_the_wander_of_the_sequence(
            seed in any::<u64>(), len in 20usize..600, cuts in prop::collection::vec(any::<usize>(), 0..6),
            width in 1usize..40,
        ) {
            let v = path(seed, len);
            let basis = CircleMoments::new();
            let mut m = basis.clone();
            v.iter().for_each(|p| m.push(*p));
            let basis = m.circle().unwrap();
            let KappaBasis::Circle { centre, radius } = basis else { panic!("a circle") };
            let mut f: Vec<f64> = v.iter().map(|p| (p[0] - centre[0]).hypot(p[1] - centre[1]) - radius).collect();
            let theta: Vec<f64> = v.iter().map(|p| (p[1] - centre[1]).atan2(p[0] - centre[0])).collect();
            let whole = DemoWander::of_sequence(&mut f, &theta);
            let mut got = DemoWander::default();
            let mut from = 0;
            while !got.is_complete() {
                let empty = CircleWander::new(basis, from, width);
                let mut acc = empty.clone();
                for (a, b) in split(len, &cuts) {
                    acc.merge(CircleWander::block(&empty, a, &v[a..b]));
                }
                got = acc.finish(got).unwrap();
                from += width;
            }
            prop_assert_eq!(got.lags.len(), whole.lags.len());
            prop_assert_eq!(got.steps, whole.steps);
            prop_assert!((got.phase - whole.phase).abs() < 1e-9 * whole.phase.max(1.0));
            let scale = whole.lags.first().map_or(1.0, |l| l.1.abs().max(1e-300));
            for (a, b) in got.lags.iter().zip(&whole.lags) {
                prop_assert!((a.0 - b.0).abs() < 1e-9 * scale, "{:?} {:?}", a, b);
                prop_assert!((a.1 - b.1).abs() < 1e-9 * scale);
            }
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        /// The lag kernels give the bits of one lag at a time, on the vector and the edge paths.
        #[test]
        fn lag_kernels_are_the_plain_sums(
            seed in any::<u64>(), n in 0usize..90, from in 0usize..40, width in 0usize..30,
            t in 0usize..60, h in 0usize..60,
        ) {
            let f: Vec<f64> = path(seed, n.max(t).max(h)).iter().map(|p| p[0] - 0.3).collect();
            let mut got = vec![f64::NAN; width];
            lag_sums(&f[..n], from, &mut got);
            for (i, g) in got.iter().enumerate() {
                let l = from + i;
                let mut want = 0.0;
                for k in 0..n.saturating_sub(l) {
                    want += f[k] * f[k + l];
                }
                prop_assert_eq!(g.to_bits(), want.to_bits(), "lag {}", l);
            }
            let (tail, head) = (&f[..t], &f[f.len() - h..]);
            let start: Vec<f64> = (0..width).map(|i| i as f64 * 0.1).collect();
            let mut got = start.clone();
            cross_lag_sums(tail, head, from, &mut got);
            for (i, g) in got.iter().enumerate() {
                let l = from + i;
                let mut want = start[i];
                for j in 1..=l.min(t) {
                    if l - j < h {
                        want += tail[t - j] * head[l - j];
                    }
                }
                prop_assert_eq!(g.to_bits(), want.to_bits(), "lag {}", l);
            }
        }
    }

    #[test]
    fn coverage_needs_six_directions() {
        let mut c = CircleCoverage::new([0.0, 0.0]);
        for k in 0..3 {
            let a = -PI + (k as f64 + 0.5) * FRAC_PI_4;
            c.push([a.cos(), a.sin()]);
        }
        assert!(c.check().is_err());
        let mut d = CircleCoverage::new([0.0, 0.0]);
        for k in 3..8 {
            let a = -PI + (k as f64 + 0.5) * FRAC_PI_4;
            d.push([a.cos(), a.sin()]);
        }
        c.merge(&d);
        assert_eq!(c.covered(), 8);
        assert!(c.check().is_ok());
    }

    #[test]
    fn a_line_is_not_a_circle() {
        let mut m = CircleMoments::new();
        for k in 0..50 {
            m.push([k as f64 * 0.01, 0.5]);
        }
        assert!(matches!(m.circle(), Err(PolicyError::InvalidOption { .. })));
        assert!(matches!(
            CircleMoments::new().circle(),
            Err(PolicyError::Empty { .. })
        ));
    }
}
