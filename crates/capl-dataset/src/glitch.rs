//! Glitches of real recordings, found at import: repeated stamps, joint speeds above the
//! chain's limits, and position jumps far above the local step size (tracker dropouts, mirror
//! images, spikes). Thresholds come from the data (the local median step) and the chain (its
//! speed limits), never from fixed constants in the recording's units.

use rayon::prelude::*;

use crate::error::{DatasetError, Result};

/// What the import does with flagged samples.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum OutlierPolicy {
    /// Remove them (the default): the report lists what was removed, and velocities are
    /// never differentiated across a removed stretch.
    #[default]
    Drop,
    /// Keep every sample; the report still lists the glitches.
    Keep,
    /// Refuse the recording, naming the first glitch.
    Error,
    /// Do not look for glitches: every sample kept, none examined (for data filtered before,
    /// such as a capl dataset's demonstrations, which were filtered when imported).
    Off,
}

impl OutlierPolicy {
    /// `"drop"`, `"keep"`, `"error"` or `"off"`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Drop => "drop",
            Self::Keep => "keep",
            Self::Error => "error",
            Self::Off => "off",
        }
    }
}

/// How glitches are found.
#[derive(Debug, Clone, PartialEq)]
pub struct GlitchOptions {
    /// What to do with them.
    pub policy: OutlierPolicy,
    /// Speed limit of each joint in chain order (rad/s or m/s, from the URDF); `None` skips
    /// the speed check.
    pub speed_limits: Option<Vec<f64>>,
    /// A step of a joint whose rate `|q_k - q_{k-1}| / Δt` is larger than this many times its
    /// local median rate (over `window` samples on each side) is a jump. Default 25.
    pub jump_factor: f64,
    /// Half-width of the local median window, in samples. Default 25.
    pub window: usize,
    /// Longest run of displaced samples flagged as one glitch, in samples: a longer run of
    /// continuous motion after a jump is taken as real (e.g. the tracker re-homed). Default
    /// 1000.
    pub max_stretch: usize,
}

impl Default for GlitchOptions {
    fn default() -> Self {
        Self {
            policy: OutlierPolicy::Drop,
            speed_limits: None,
            jump_factor: 25.0,
            window: 25,
            max_stretch: 1000,
        }
    }
}

/// What kind of glitch a [`GlitchRange`] is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GlitchKind {
    /// A stamp equal to the previous one (a duplicated message).
    RepeatedStamp,
    /// A joint faster than its limit.
    OverSpeed,
    /// Positions displaced by a jump (and, for a stretch, back).
    Jump,
}

impl GlitchKind {
    /// A short name for reports.
    pub fn name(self) -> &'static str {
        match self {
            Self::RepeatedStamp => "repeated stamp",
            Self::OverSpeed => "speed above the limit",
            Self::Jump => "position jump",
        }
    }
}

/// A run of consecutive flagged samples of one kind.
#[derive(Debug, Clone, PartialEq)]
pub struct GlitchRange {
    /// Kind.
    pub kind: GlitchKind,
    /// First and last sample index (in the recording's order).
    pub first: usize,
    /// See `first`.
    pub last: usize,
    /// Time of the first and last sample (s from the first sample).
    pub start_s: f64,
    /// See `start_s`.
    pub end_s: f64,
    /// The joint (chain order) with the largest excess, if the kind is per joint.
    pub joint: Option<usize>,
    /// The largest value seen: speed (units/s) for over-speed, the jump's rate (units/s) for
    /// a jump.
    pub worst: f64,
}

/// What glitch detection found.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct GlitchReport {
    /// Samples flagged, by kind.
    pub repeated_stamps: usize,
    /// See `repeated_stamps`.
    pub over_speed: usize,
    /// See `repeated_stamps`.
    pub jumps: usize,
    /// Samples removed (with [`OutlierPolicy::Drop`]; also the too-short runs between removed
    /// stretches when velocities are differentiated).
    pub dropped: usize,
    /// The runs of flagged samples.
    pub ranges: Vec<GlitchRange>,
}

impl GlitchReport {
    /// Whether anything was flagged.
    pub fn is_empty(&self) -> bool {
        self.ranges.is_empty()
    }
}

/// The upper middle of `v`, the bit patterns of values with the sign bit clear (magnitudes,
/// intervals): those order as `f64::total_cmp` orders the values, and integers are selected
/// faster.
fn median(v: &mut [u64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    debug_assert!(v.iter().all(|b| b >> 63 == 0), "a negative value");
    let mid = v.len() / 2;
    f64::from_bits(*v.select_nth_unstable(mid).1)
}

/// Flags glitches in `T` samples of `n` joints (`q`, and `v` when measured, sample-major;
/// `stamps` in ns, non-decreasing). Returns the per-sample flags and the report (without
/// `dropped`); with [`OutlierPolicy::Off`], no flags and an empty report.
///
/// # Errors
/// [`DatasetError::InvalidOption`] for a speed-limit list of the wrong length or bad options.
pub fn find_glitches(
    stamps: &[u64],
    q: &[f64],
    v: Option<&[f64]>,
    n: usize,
    opts: &GlitchOptions,
) -> Result<(Vec<bool>, GlitchReport)> {
    if opts.policy == OutlierPolicy::Off {
        return Ok((vec![false; stamps.len()], GlitchReport::default()));
    }
    let scales = GlitchScales::of(stamps, q, n);
    find_glitches_scaled(stamps, q, v, n, opts, &scales)
}

/// The whole-recording scales glitch detection compares local steps with: the median sample
/// interval and each joint's floor (its median rate `|Δq| / Δt`, at least `1e-12 (1 + max |q|)`).
/// A streaming read computes them over a long stretch and detects on pieces of it.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct GlitchScales {
    median_dt: f64,
    floor: Vec<f64>,
}

impl GlitchScales {
    /// The scales of `T` samples of `n` joints.
    pub(crate) fn of(stamps: &[u64], q: &[f64], n: usize) -> Self {
        let t = stamps.len();
        let mut dts: Vec<f64> = stamps
            .windows(2)
            .map(|w| (w[1] - w[0]) as f64 * 1e-9)
            .collect();
        let median_dt = median(&mut dts.iter().map(|d| d.to_bits()).collect::<Vec<_>>()).max(1e-12);
        for d in &mut dts {
            if *d <= 0.0 {
                *d = median_dt;
            }
        }
        // One median per joint, the joints in parallel (each on its own).
        let floor = (0..n)
            .into_par_iter()
            .map(|j| {
                let mut all: Vec<u64> = (1..t)
                    .map(|k| {
                        ((q[k * n + j] - q[(k - 1) * n + j]) / dts[k - 1])
                            .abs()
                            .to_bits()
                    })
                    .collect();
                let global = median(&mut all);
                let range = (0..t)
                    .map(|k| q[k * n + j])
                    .fold(0.0f64, |a, x| a.max(x.abs()));
                global.max(1e-12 * (1.0 + range))
            })
            .collect();
        Self { median_dt, floor }
    }
}

/// [`find_glitches`] with given [`GlitchScales`] (those of `stamps` and `q` themselves there).
pub(crate) fn find_glitches_scaled(
    stamps: &[u64],
    q: &[f64],
    v: Option<&[f64]>,
    n: usize,
    opts: &GlitchOptions,
    scales: &GlitchScales,
) -> Result<(Vec<bool>, GlitchReport)> {
    let t = stamps.len();
    if let Some(l) = &opts.speed_limits {
        if l.len() != n {
            return Err(DatasetError::InvalidOption {
                name: "speed limits",
                value: format!("{} limits", l.len()),
                hint: "give one speed limit per joint, in chain order",
            });
        }
    }
    if !(opts.jump_factor.is_finite() && opts.jump_factor > 1.0) || opts.window == 0 {
        return Err(DatasetError::InvalidOption {
            name: "jump factor / window",
            value: format!("{} / {}", opts.jump_factor, opts.window),
            hint: "a jump factor above 1 and a window of at least one sample",
        });
    }
    let mut kind: Vec<Option<GlitchKind>> = vec![None; t];
    let mut joint: Vec<Option<usize>> = vec![None; t];
    let mut worst = vec![0.0f64; t];
    // Repeated stamps.
    for k in 1..t {
        if stamps[k] == stamps[k - 1] {
            kind[k] = Some(GlitchKind::RepeatedStamp);
        }
    }
    // Jumps: steps far above the local median step of that joint, paired with the step back.
    // Steps as rates (per second), so a gap in the stamps (a dropout) is no jump; a repeated
    // stamp counts as one median interval.
    let mut dts: Vec<f64> = stamps
        .windows(2)
        .map(|w| (w[1] - w[0]) as f64 * 1e-9)
        .collect();
    let median_dt = scales.median_dt;
    for d in &mut dts {
        if *d <= 0.0 {
            *d = median_dt;
        }
    }
    let mut steps = vec![0.0; t * n];
    for k in 1..t {
        for j in 0..n {
            steps[k * n + j] = (q[k * n + j] - q[(k - 1) * n + j]) / dts[k - 1];
        }
    }
    let elapsed = |a: usize, b: usize| -> f64 {
        let (a, b) = (a.min(b), a.max(b));
        dts[a..b].iter().sum()
    };
    // The local scale of joint `j` at step `k`: the median rate over `window` steps on each
    // side, at least the joint's floor. Computed only where needed: a step within
    // `jump_factor` floors is no jump whatever the median (scale ≥ floor), which is almost
    // every step of a recording.
    let floors: Vec<f64> = (0..n)
        .map(|j| scales.floor.get(j).copied().unwrap_or(0.0))
        .collect();
    let scale = |k: usize, j: usize| -> f64 {
        let lo = k.saturating_sub(opts.window).max(1);
        let hi = (k + opts.window).min(t - 1);
        let mut buf: Vec<u64> = (lo..=hi)
            .map(|i| steps[i * n + j].abs().to_bits())
            .collect();
        median(&mut buf).max(floors[j])
    };
    let is_jump = |k: usize| -> Option<(usize, f64)> {
        (0..n)
            .filter(|&j| steps[k * n + j].abs() > opts.jump_factor * floors[j])
            .filter_map(|j| {
                let sc = scale(k, j);
                let step = steps[k * n + j].abs();
                (step > opts.jump_factor * sc).then_some((j, step / sc))
            })
            .max_by(|a, b| a.1.total_cmp(&b.1))
    };
    // The recording split at every jump into pieces of continuous motion; the longest piece
    // is good, and a neighbouring piece is good when it continues the good track (each joint
    // within `jump_factor` local steps per sample of the last good sample), else displaced.
    // The floors' test first, in one plain loop over the steps (the same products as
    // `is_jump`'s first filter): almost every sample stops there.
    let thresholds: Vec<f64> = floors.iter().map(|f| opts.jump_factor * f).collect();
    let jumps: Vec<usize> = (1..t)
        .filter(|&k| {
            steps[k * n..(k + 1) * n]
                .iter()
                .zip(&thresholds)
                .any(|(s, &th)| s.abs() > th)
                && is_jump(k).is_some()
        })
        .collect();
    let mut bounds = Vec::with_capacity(jumps.len() + 2);
    bounds.push(0);
    bounds.extend(&jumps);
    bounds.push(t);
    let pieces: Vec<(usize, usize)> = bounds.windows(2).map(|w| (w[0], w[1])).collect();
    let continues = |from: usize, to: usize| -> bool {
        let gap = elapsed(from, to);
        (0..n).all(|j| {
            let s = scale(from.max(to).min(t - 1).max(1), j);
            (q[to * n + j] - q[from * n + j]).abs() <= opts.jump_factor * s * gap
        })
    };
    if let Some(main) = (0..pieces.len()).max_by_key(|&i| pieces[i].1 - pieces[i].0) {
        let mut good = vec![false; pieces.len()];
        good[main] = true;
        // Forward from the main piece, then backward.
        let mut last = pieces[main].1 - 1;
        for (i, &(a, b)) in pieces.iter().enumerate().skip(main + 1) {
            if b - a > opts.max_stretch || continues(last, a) {
                good[i] = true;
                last = b - 1;
            }
        }
        let mut first = pieces[main].0;
        for i in (0..main).rev() {
            let (a, b) = pieces[i];
            if b - a > opts.max_stretch || continues(first, b - 1) {
                good[i] = true;
                first = a;
            }
        }
        for (i, &(a, b)) in pieces.iter().enumerate() {
            if good[i] {
                continue;
            }
            let (j, _) = is_jump(a).unwrap_or((0, 0.0));
            for k in a..b {
                if kind[k].is_none() {
                    kind[k] = Some(GlitchKind::Jump);
                    joint[k] = Some(j);
                    worst[k] = steps[a * n + j].abs();
                }
            }
        }
    }
    // Speeds above the chain's limits (measured velocities).
    if let (Some(limits), Some(v)) = (&opts.speed_limits, v) {
        for k in 0..t {
            let over = (0..n)
                .filter(|&j| limits[j] > 0.0 && v[k * n + j].abs() > limits[j])
                .max_by(|&a, &b| {
                    (v[k * n + a].abs() / limits[a]).total_cmp(&(v[k * n + b].abs() / limits[b]))
                });
            if let Some(j) = over {
                if kind[k].is_none() {
                    kind[k] = Some(GlitchKind::OverSpeed);
                    joint[k] = Some(j);
                    worst[k] = v[k * n + j].abs();
                }
            }
        }
    }
    let t0 = stamps.first().copied().unwrap_or(0);
    let secs = |k: usize| (stamps[k] - t0) as f64 * 1e-9;
    let mut report = GlitchReport::default();
    let mut k = 0;
    while k < t {
        let Some(kd) = kind[k] else {
            k += 1;
            continue;
        };
        let first = k;
        let (mut w, mut jw) = (worst[k], joint[k]);
        while k + 1 < t && kind[k + 1] == Some(kd) {
            k += 1;
            if worst[k] > w {
                w = worst[k];
                jw = joint[k];
            }
        }
        let count = k - first + 1;
        match kd {
            GlitchKind::RepeatedStamp => report.repeated_stamps += count,
            GlitchKind::OverSpeed => report.over_speed += count,
            GlitchKind::Jump => report.jumps += count,
        }
        report.ranges.push(GlitchRange {
            kind: kd,
            first,
            last: k,
            start_s: secs(first),
            end_s: secs(k),
            joint: jw,
            worst: w,
        });
        k += 1;
    }
    Ok((kind.iter().map(Option::is_some).collect(), report))
}
