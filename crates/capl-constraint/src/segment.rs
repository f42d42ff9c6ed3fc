//! Automatic segmentation of a stream into constant-constraint segments, from the window
//! similarity of §7.2 (the paper separated its demonstrations by hand; this goes beyond it).
//!
//! # Algorithm
//!
//! With `Ĵ_{k,l}` the normalised window similarity ([`crate::WindowSimilarity`]):
//!
//! 1. A window is **static** when its mean squared action is below
//!    [`SegmentOptions::static_fraction`] times the median over all windows (the robot stood
//!    still, e.g. while the table was re-oriented).
//! 2. A moving window is a **transition** when no `s`-row constraint clearly explains it: its
//!    fit failed, its eigenvalues show no clear gap at `s` (with
//!    [`SegmentOptions::require_clear_gap`]; a window straddling two constraints, or covering
//!    unconstrained motion, has no `s` eigenvalues well below the rest), or its own residual
//!    `Ĵ_{k,k}` exceeds [`SegmentOptions::max_own_residual`].
//! 3. Two windows **share a constraint** when `max(Ĵ_{k,l}, Ĵ_{l,k}) ≤ τ_{k,l}` with
//!    `τ_{k,l} = max(threshold, relative · max(Ĵ_{k,k}, Ĵ_{l,l}))`: each one's constraint
//!    explains the other's data about as well as its own (the own residuals measure the noise).
//! 4. Walking the windows in order, a run grows while the next window shares a constraint with
//!    both the run's first window (its anchor, so slow drift cannot chain unrelated windows)
//!    and the previous one; static or transition windows end a run. Runs shorter than
//!    [`SegmentOptions::min_windows`] become transitions.
//! 5. Each run is a [`Segment`] covering the samples of its windows, less any leading or
//!    trailing static blocks (standstill satisfies every constraint, so a window half on a
//!    table and half standing still is consistent with the table). Segments whose anchors
//!    share a constraint get the same [`Segment::group`] (the stream returned to an earlier
//!    constraint).
//!
//! Windows only see a few seconds of motion: on a demonstration that wipes one circle per
//! window, windows far apart on the same table can disagree (each under-excited), and step 4
//! then splits one table into several segments. [`merge_segments`] revisits the proposal with
//! constraints fitted on **whole segments** (much better excited):
//!
//! 6. Adjacent segments `i`, `i + 1` are joined when each one's constraint explains the other's
//!    data (`max(Ĵ_{i,i+1}, Ĵ_{i+1,i}) ≤ τ`, `τ` as in step 3 with the segments' own residuals)
//!    and, when samples lie between them, both constraints explain those samples too (their
//!    `J_1` relative to the two segments' mean squared action: a standstill passes, free motion
//!    between two tables does not). The most similar pair is joined first, and its neighbours
//!    are compared again with the joined segment, until no pair qualifies.
//! 7. Segments of fewer than [`SegmentOptions::min_windows`] windows *after* joining are
//!    transitions ([`segment_and_merge`] runs [`segment`] with `min_windows: 1` first, so a
//!    table's fragments count together).
//! 8. Each end is trimmed up to the innermost statistics block, within one window of the end,
//!    that is static or that the segment's constraint does not explain (a window is accepted
//!    whole, so the last one may reach through a standstill into the next free motion).
//! 9. Groups are recomputed from the segment constraints (step 3's rule between segments,
//!    and within [`GROUP_RELATIVE`] times their own residuals).

use capl_linalg::Parametrisation;

use crate::error::{ConstraintError, Result};
use crate::model::EstimationOptions;
use crate::regressor::ConstraintRegressor;
use crate::samples::Samples;
use crate::similarity::{WindowSimilarity, similarity_matrix};

/// Thresholds of [`segment`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SegmentOptions {
    /// Absolute floor of `τ_{k,l}` (default 1e-3: 0.1 % of the action energy).
    pub threshold: f64,
    /// `τ_{k,l}` is at least this multiple of the two windows' own residuals (default 20).
    pub relative: f64,
    /// Largest own residual `Ĵ_{k,k}` of a usable window (default 0.01).
    pub max_own_residual: f64,
    /// Windows whose eigenvalues do not show a clear gap at `s` are transitions (default true).
    pub require_clear_gap: bool,
    /// A window is static below this fraction of the median mean squared action (default 0.01,
    /// i.e. 10 % of the median speed).
    pub static_fraction: f64,
    /// Shortest run of windows reported as a segment (default 2).
    pub min_windows: usize,
    /// For whole segments (joining and groups), `τ` is also at most this multiple of the two
    /// segments' own residuals (default `None`: `τ` alone). Whole segments are much better
    /// excited than windows, so a bound set by the windows' scatter is too loose for them.
    pub segment_relative: Option<f64>,
}

impl Default for SegmentOptions {
    fn default() -> Self {
        Self {
            threshold: 1e-3,
            relative: 20.0,
            max_own_residual: 0.01,
            require_clear_gap: true,
            static_fraction: 0.01,
            min_windows: 2,
            segment_relative: None,
        }
    }
}

/// Thresholds of [`SegmentOptions`] estimated from a stream's own windows
/// ([`SegmentOptions::from_stream`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StreamThresholds {
    /// `τ`: the split of the similarities of nearby window pairs into "one constraint" and
    /// "two constraints" (Otsu's two-class split of their logarithms).
    pub threshold: f64,
    /// Largest own residual of a usable window: Tukey's far-out fence of the moving
    /// windows' own residuals (in logarithms, `Q3 + 3 IQR`).
    pub max_own_residual: f64,
    /// How well the split separates two populations: the between-class share of the
    /// variance of the log similarities (Otsu's `η`, in `[0, 1]`; a single log-normal
    /// population gives about `2/π`).
    pub separation: f64,
    /// Ratio of the geometric means of the two classes of the split (upper over lower).
    pub class_ratio: f64,
    /// Whether two populations were found (`class_ratio ≥` [`Self::MIN_CLASS_RATIO`]); if not,
    /// the stream holds one constraint and `threshold` is the far-out fence of the pair
    /// similarities, so that every moving window joins.
    pub two_populations: bool,
    /// Nearby window pairs the split was computed from.
    pub pairs: usize,
}

impl StreamThresholds {
    /// Class ratio below which the pair similarities are read as one population: splitting
    /// one population of similarities leaves its two halves within a small factor of each
    /// other, while windows under different constraints differ by more than their noise.
    pub const MIN_CLASS_RATIO: f64 = 2.0;
}

impl SegmentOptions {
    /// The options with `threshold` and `max_own_residual` estimated from the stream's own
    /// windows (`relative` 1, so `τ` alone decides, and no clear-gap requirement: a window of
    /// about one wiping circle rarely shows exactly `s` small eigenvalues), instead of fixed
    /// numbers that hold for one noise level only. Two windows less than two window lengths
    /// apart mostly lie under one constraint, and the pairs across a boundary are much less
    /// similar: `τ` is the two-class split of the logarithms of those pairs' similarities
    /// (Otsu), and a window whose own residual is far out from the rest (Tukey's far-out
    /// fence) explains its own data worse than windows under one constraint do. `static_fraction`
    /// and `min_windows` are kept from `self`.
    ///
    /// # Errors
    /// [`ConstraintError::Empty`] with fewer than 3 moving windows with finite residuals.
    pub fn from_stream(self, ws: &WindowSimilarity) -> Result<(Self, StreamThresholds)> {
        let m = &ws.matrix;
        let k = ws.starts.len();
        let mut energies: Vec<f64> = m.mean_action_sq.clone();
        energies.sort_by(f64::total_cmp);
        let median = energies.get(k / 2).copied().unwrap_or(0.0);
        let moving: Vec<usize> = (0..k)
            .filter(|&w| {
                m.mean_action_sq[w] >= self.static_fraction * median
                    && m.mean_action_sq[w] > 0.0
                    && m.failures[w].is_none()
                    && m.normalised[(w, w)].is_finite()
            })
            .collect();
        if moving.len() < 3 {
            return Err(ConstraintError::Empty {
                what: "moving windows with a learnt constraint (at least 3 to estimate the \
                       segmentation thresholds from the stream; give them instead)",
            });
        }
        let log = |v: f64| v.max(f64::MIN_POSITIVE).ln();
        let own: Vec<f64> = moving.iter().map(|&w| log(m.normalised[(w, w)])).collect();
        let max_own_residual = far_out_fence(&own).exp();
        let reach = (2 * ws.size).div_ceil(ws.step.max(1)).max(1);
        let mut pairs = Vec::new();
        for (i, &a) in moving.iter().enumerate() {
            for &b in moving[i + 1..].iter().take_while(|&&b| b - a < reach) {
                let v = m.normalised[(a, b)].max(m.normalised[(b, a)]);
                if v.is_finite() {
                    pairs.push(log(v));
                }
            }
        }
        if pairs.len() < 3 {
            return Err(ConstraintError::Empty {
                what: "nearby window pairs with finite similarities (at least 3 to estimate the \
                       segmentation threshold from the stream; give it instead)",
            });
        }
        let (split, separation, class_ratio) = otsu(&pairs);
        let two_populations = class_ratio >= StreamThresholds::MIN_CLASS_RATIO;
        let threshold = if two_populations {
            split.exp()
        } else {
            far_out_fence(&pairs).exp()
        };
        let est = StreamThresholds {
            threshold,
            max_own_residual,
            separation,
            class_ratio,
            two_populations,
            pairs: pairs.len(),
        };
        Ok((
            Self {
                threshold,
                max_own_residual,
                relative: 1.0,
                require_clear_gap: false,
                // Between segments: the geometric middle of the two classes' ratio above the
                // segments' own residuals.
                segment_relative: two_populations.then(|| class_ratio.sqrt()),
                ..self
            },
            est,
        ))
    }
}

/// Tukey's far-out fence `Q3 + 3 (Q3 - Q1)` of `v` (not empty).
fn far_out_fence(v: &[f64]) -> f64 {
    let mut v = v.to_vec();
    v.sort_by(f64::total_cmp);
    let q = |p: f64| v[((v.len() - 1) as f64 * p).round() as usize];
    let (q1, q3) = (q(0.25), q(0.75));
    q3 + 3.0 * (q3 - q1)
}

/// Otsu's two-class split of `v` (at least 2 values): the threshold maximising the
/// between-class variance, that variance's share of the total (`η`; 0 when all values are
/// equal), and `exp` of the difference of the class means.
fn otsu(v: &[f64]) -> (f64, f64, f64) {
    let mut v = v.to_vec();
    v.sort_by(f64::total_cmp);
    let n = v.len() as f64;
    let total: f64 = v.iter().sum();
    let mean = total / n;
    let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
    let (mut best, mut split, mut sum0, mut gap) = (0.0, v[v.len() - 1], 0.0, 0.0);
    for i in 0..v.len() - 1 {
        sum0 += v[i];
        if v[i + 1] <= v[i] {
            continue;
        }
        let n0 = (i + 1) as f64;
        let (w0, w1) = (n0 / n, 1.0 - n0 / n);
        let (m0, m1) = (sum0 / n0, (total - sum0) / (n - n0));
        let between = w0 * w1 * (m0 - m1).powi(2);
        if between > best {
            best = between;
            split = 0.5 * (v[i] + v[i + 1]);
            gap = m1 - m0;
        }
    }
    (split, if var > 0.0 { best / var } else { 0.0 }, gap.exp())
}

/// Why a window got its [`WindowLabel`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum WindowReason {
    /// In a segment.
    InSegment,
    /// Mean squared action below `static_fraction` times the median (`bound`).
    Static {
        /// The window's mean squared action.
        mean_action_sq: f64,
        /// The bound.
        bound: f64,
    },
    /// No constraint could be learnt on the window.
    FitFailed,
    /// Its eigenvalues show no clear gap at `s` (with `require_clear_gap`).
    NoClearGap,
    /// Its own residual is above `max_own_residual`.
    OwnResidual {
        /// `Ĵ_{k,k}`.
        own: f64,
        /// The bound.
        bound: f64,
    },
    /// Usable, but in a run (after joining) of fewer than `min_windows` windows.
    ShortRun {
        /// Windows in the run.
        windows: usize,
        /// `min_windows`.
        min: usize,
    },
}

impl WindowReason {
    /// A short name: `segment`, `static`, `fit-failed`, `no-clear-gap`, `own-residual`,
    /// `short-run`.
    pub fn name(&self) -> &'static str {
        match self {
            Self::InSegment => "segment",
            Self::Static { .. } => "static",
            Self::FitFailed => "fit-failed",
            Self::NoClearGap => "no-clear-gap",
            Self::OwnResidual { .. } => "own-residual",
            Self::ShortRun { .. } => "short-run",
        }
    }
}

impl std::fmt::Display for WindowReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::InSegment => write!(f, "in a segment"),
            Self::Static {
                mean_action_sq,
                bound,
            } => write!(
                f,
                "static: mean squared action {mean_action_sq:.3e} below {bound:.3e}"
            ),
            Self::FitFailed => write!(f, "no constraint could be learnt on the window"),
            Self::NoClearGap => write!(f, "its eigenvalues show no clear gap at s"),
            Self::OwnResidual { own, bound } => write!(
                f,
                "its own constraint leaves a residual {own:.3e} above {bound:.3e}"
            ),
            Self::ShortRun { windows, min } => write!(
                f,
                "in a run of {windows} window(s), fewer than the {min} a segment needs"
            ),
        }
    }
}

/// Why each window of `seg` got its label under `opts` (the options `seg` was computed
/// with), one entry per window of `ws`.
pub fn window_reasons(
    ws: &WindowSimilarity,
    seg: &Segmentation,
    opts: SegmentOptions,
) -> Vec<WindowReason> {
    let m = &ws.matrix;
    let k = ws.starts.len();
    let mut energies: Vec<f64> = m.mean_action_sq.clone();
    energies.sort_by(f64::total_cmp);
    let bound = opts.static_fraction * energies.get(k / 2).copied().unwrap_or(0.0);
    let usable = |w: usize| {
        let own = m.normalised[(w, w)];
        if m.mean_action_sq[w] < bound || m.mean_action_sq[w] == 0.0 {
            Err(WindowReason::Static {
                mean_action_sq: m.mean_action_sq[w],
                bound,
            })
        } else if m.failures[w].is_some() {
            Err(WindowReason::FitFailed)
        } else if opts.require_clear_gap && m.readings[w] != Some(Parametrisation::Consistent) {
            Err(WindowReason::NoClearGap)
        } else if !(own.is_finite() && own <= opts.max_own_residual) {
            Err(WindowReason::OwnResidual {
                own,
                bound: opts.max_own_residual,
            })
        } else {
            Ok(())
        }
    };
    let n = k.min(seg.labels.len());
    let mut reasons = Vec::with_capacity(n);
    let mut w = 0;
    while w < n {
        match (seg.labels[w], usable(w)) {
            (WindowLabel::Segment(_), _) => {
                reasons.push(WindowReason::InSegment);
                w += 1;
            }
            (_, Err(r)) => {
                reasons.push(r);
                w += 1;
            }
            (_, Ok(())) => {
                // A run of usable windows outside every segment.
                let start = w;
                while w < n
                    && seg.labels[w] != WindowLabel::Static
                    && usable(w).is_ok()
                    && !matches!(seg.labels[w], WindowLabel::Segment(_))
                {
                    w += 1;
                }
                let windows = (w - start).max(1);
                w = w.max(start + 1);
                reasons.extend((0..windows).map(|_| WindowReason::ShortRun {
                    windows,
                    min: opts.min_windows,
                }));
            }
        }
    }
    reasons
}

/// What a window was classified as.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WindowLabel {
    /// Part of segment `i` (index into [`Segmentation::segments`]).
    Segment(usize),
    /// Near-zero motion.
    Static,
    /// Moving, but not consistent with one constraint (a boundary, or unconstrained motion).
    Transition,
}

/// A run of windows consistent with one constraint.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Segment {
    /// First sample (start of the first window).
    pub start: usize,
    /// One past the last sample (end of the last window).
    pub end: usize,
    /// First window index.
    pub first_window: usize,
    /// Last window index (inclusive).
    pub last_window: usize,
    /// Constraint group: segments with the same group share a constraint.
    pub group: usize,
}

/// The result of [`segment`].
#[derive(Debug, Clone, PartialEq)]
pub struct Segmentation {
    /// One label per window.
    pub labels: Vec<WindowLabel>,
    /// The segments, in stream order.
    pub segments: Vec<Segment>,
}

/// Segments a stream from its window similarity (see the module docs for the algorithm).
pub fn segment(ws: &WindowSimilarity, opts: SegmentOptions) -> Segmentation {
    let m = &ws.matrix;
    let k = ws.starts.len();
    let rho = |a: usize, b: usize| m.normalised[(a, b)];
    let mut energies: Vec<f64> = m.mean_action_sq.clone();
    energies.sort_by(f64::total_cmp);
    let median = energies.get(k / 2).copied().unwrap_or(0.0);
    let same = |a: usize, b: usize| {
        let v = rho(a, b).max(rho(b, a));
        let tau = opts.threshold.max(opts.relative * rho(a, a).max(rho(b, b)));
        v.is_finite() && v <= tau
    };
    let mut labels = vec![WindowLabel::Transition; k];
    for (w, label) in labels.iter_mut().enumerate() {
        if m.mean_action_sq[w] < opts.static_fraction * median || m.mean_action_sq[w] == 0.0 {
            *label = WindowLabel::Static;
        }
    }
    let usable = |w: usize, labels: &[WindowLabel]| {
        labels[w] != WindowLabel::Static
            && m.failures[w].is_none()
            && (!opts.require_clear_gap || m.readings[w] == Some(Parametrisation::Consistent))
            && {
                let own = rho(w, w);
                own.is_finite() && own <= opts.max_own_residual
            }
    };
    // Runs of windows.
    let mut runs: Vec<(usize, usize)> = Vec::new();
    let mut current: Option<(usize, usize)> = None;
    for w in 0..k {
        if !usable(w, &labels) {
            if let Some(r) = current.take() {
                runs.push(r);
            }
            continue;
        }
        current = match current {
            Some((a, p)) if same(w, a) && same(w, p) => Some((a, w)),
            Some(r) => {
                runs.push(r);
                Some((w, w))
            }
            None => Some((w, w)),
        };
    }
    runs.extend(current);
    let runs: Vec<(usize, usize)> = runs
        .into_iter()
        .filter(|(a, b)| b - a + 1 >= opts.min_windows.max(1))
        .collect();
    // Groups by anchor similarity.
    let mut groups: Vec<usize> = Vec::with_capacity(runs.len());
    let mut next_group = 0;
    for (i, &(a, _)) in runs.iter().enumerate() {
        let g = (0..i).find(|&j| same(runs[j].0, a)).map(|j| groups[j]);
        groups.push(g.unwrap_or_else(|| {
            next_group += 1;
            next_group - 1
        }));
    }
    let is_static_block = static_blocks(ws, opts);
    let segments: Vec<Segment> = runs
        .iter()
        .zip(&groups)
        .map(|(&(a, b), &group)| {
            let (mut start, mut end) = (ws.starts[a], ws.starts[b] + ws.size);
            while end - start > ws.block && is_static_block(start / ws.block.max(1)) {
                start += ws.block;
            }
            while end - start > ws.block && is_static_block((end - 1) / ws.block.max(1)) {
                end -= ws.block;
            }
            Segment {
                start,
                end,
                first_window: a,
                last_window: b,
                group,
            }
        })
        .collect();
    for (i, sg) in segments.iter().enumerate() {
        for l in &mut labels[sg.first_window..=sg.last_window] {
            *l = WindowLabel::Segment(i);
        }
    }
    Segmentation { labels, segments }
}

/// Whether statistics block `b` of `ws` is static (step 1's rule on blocks).
fn static_blocks(ws: &WindowSimilarity, opts: SegmentOptions) -> impl Fn(usize) -> bool + '_ {
    let mut blocks: Vec<f64> = ws.block_mean_action_sq.clone();
    blocks.sort_by(f64::total_cmp);
    let block_median = blocks.get(blocks.len() / 2).copied().unwrap_or(0.0);
    move |b: usize| {
        ws.block_mean_action_sq
            .get(b)
            .is_some_and(|&e| e < opts.static_fraction * block_median || e == 0.0)
    }
}

/// Joins adjacent segments of `seg` that one constraint explains, judged on whole segments
/// (steps 6-9 of the module docs), and regroups them. `stream` and `ws` are those `seg` was
/// computed from; `estimation` gives the constraint count `s` (as for the windows). Uses
/// `opts.threshold`, `opts.relative`, `opts.min_windows` and `opts.static_fraction`.
///
/// # Errors
/// [`ConstraintError::DimensionMismatch`] when a segment reaches past the end of `stream` or
/// `seg` has not one label per window of `ws` (a segmentation of another stream),
/// [`ConstraintError::InvalidOption`] without a constraint count, or the regressor's error on
/// the samples.
pub fn merge_segments<R: ConstraintRegressor>(
    reg: &R,
    stream: &Samples<'_>,
    ws: &WindowSimilarity,
    seg: &Segmentation,
    opts: SegmentOptions,
    estimation: EstimationOptions,
) -> Result<Segmentation> {
    if seg.labels.len() != ws.starts.len() {
        return Err(ConstraintError::DimensionMismatch {
            what: "segmentation labels against the windows (a segmentation of another stream?)",
            expected: ws.starts.len(),
            found: seg.labels.len(),
        });
    }
    if let Some(bad) = seg.segments.iter().find(|g| {
        g.end > stream.len()
            || g.start >= g.end
            || g.first_window > g.last_window
            || g.last_window >= ws.starts.len()
    }) {
        return Err(ConstraintError::DimensionMismatch {
            what: "segment end against the stream length (each segment needs start < end ≤ \
                   stream length and first_window ≤ last_window < windows: a segmentation of \
                   another stream?)",
            expected: stream.len(),
            found: bad.end,
        });
    }
    let mut segs: Vec<Segment> = seg.segments.clone();
    let pair = |a: &Segment, b: &Segment| pair_cost(reg, stream, a, b, opts, estimation);
    let mut costs: Vec<Option<f64>> = segs
        .windows(2)
        .map(|w| pair(&w[0], &w[1]))
        .collect::<Result<_>>()?;
    while let Some(i) = costs
        .iter()
        .enumerate()
        .filter_map(|(i, c)| c.map(|c| (i, c)))
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(i, _)| i)
    {
        let right = segs.remove(i + 1);
        segs[i].end = segs[i].end.max(right.end);
        segs[i].last_window = right.last_window;
        costs.remove(i);
        if i > 0 {
            costs[i - 1] = pair(&segs[i - 1], &segs[i])?;
        }
        if i + 1 < segs.len() {
            costs[i] = pair(&segs[i], &segs[i + 1])?;
        }
    }
    // Short segments are transitions (after joining: fragments of one table count together).
    segs.retain(|g| g.last_window - g.first_window + 1 >= opts.min_windows.max(1));
    let is_static = static_blocks(ws, opts);
    for g in &mut segs {
        trim_edges(reg, stream, ws, g, opts, estimation, &is_static)?;
    }
    // ... and so are segments that trimming left shorter than `min_windows` windows span.
    let min_len = ws.size + opts.min_windows.max(1).saturating_sub(1) * ws.step;
    segs.retain(|g| g.end - g.start >= min_len.min(stream.len()));
    // Groups from the segments' own constraints.
    if !segs.is_empty() {
        let parts: Vec<Samples<'_>> = segs.iter().map(|g| stream.slice(g.start, g.end)).collect();
        let m = similarity_matrix(reg, &parts, estimation)?;
        let nrm = |a: usize, b: usize| m.normalised[(a, b)];
        let same = |a: usize, b: usize| {
            let v = nrm(a, b).max(nrm(b, a));
            let own = nrm(a, a).max(nrm(b, b));
            let tau = segment_tau(opts, own).min(GROUP_RELATIVE * own);
            v.is_finite() && v <= tau
        };
        let mut next_group = 0;
        for i in 0..segs.len() {
            segs[i].group = match (0..i).find(|&j| same(j, i)) {
                Some(j) => segs[j].group,
                None => {
                    next_group += 1;
                    next_group - 1
                }
            };
        }
    }
    let mut labels: Vec<WindowLabel> = seg
        .labels
        .iter()
        .map(|l| match l {
            // Windows of a joined segment are relabelled below.
            WindowLabel::Segment(_) => WindowLabel::Transition,
            other => *other,
        })
        .collect();
    for (i, g) in segs.iter().enumerate() {
        for l in &mut labels[g.first_window..=g.last_window] {
            // Static windows inside a joined segment (a pause on the table) stay static.
            if *l != WindowLabel::Static {
                *l = WindowLabel::Segment(i);
            }
        }
    }
    Ok(Segmentation {
        labels,
        segments: segs,
    })
}

/// Step 8: trims either end of `g` up to the innermost statistics block, within one window of
/// the end (and less than half the segment), that is static or that the segment's own
/// constraint does not explain (the block's `Ĵ` under it above `τ`): a window is accepted as a
/// whole, so the last one may reach through a standstill into the free motion after a table.
fn trim_edges<R: ConstraintRegressor>(
    reg: &R,
    stream: &Samples<'_>,
    ws: &WindowSimilarity,
    g: &mut Segment,
    opts: SegmentOptions,
    estimation: EstimationOptions,
    is_static: &impl Fn(usize) -> bool,
) -> Result<()> {
    let b = ws.block.max(1);
    let edge = (ws.size / b).min((g.end - g.start) / b / 2);
    if edge == 0 {
        return Ok(());
    }
    let head = |k: usize| g.start + k * b;
    let tail = |k: usize| g.end - (k + 1) * b;
    let mut parts = vec![stream.slice(g.start, g.end)];
    parts.extend((0..edge).map(|k| stream.slice(head(k), head(k) + b)));
    parts.extend((0..edge).map(|k| stream.slice(tail(k), tail(k) + b)));
    let m = similarity_matrix(reg, &parts, estimation)?;
    let tau = opts.threshold.max(opts.relative * m.normalised[(0, 0)]);
    let drop = |part: usize, first: usize| {
        let v = m.normalised[(0, part)];
        is_static(first / b) || v.is_nan() || v > tau
    };
    // Up to the innermost dropped block: free motion starting from rest can be slow enough to
    // pass, with the standstill between it and the table.
    let front = (0..edge)
        .rev()
        .find(|&k| drop(1 + k, head(k)))
        .map_or(0, |k| k + 1);
    let back = (0..edge)
        .rev()
        .find(|&k| drop(1 + edge + k, tail(k)))
        .map_or(0, |k| k + 1);
    g.start += front * b;
    g.end -= back * b;
    Ok(())
}

/// Steps 1-9: [`segment`] keeping runs of any length, then [`merge_segments`] (which applies
/// `opts.min_windows` to the joined segments). `stream` and `estimation` are those `ws` was
/// computed from.
///
/// # Errors
/// As [`merge_segments`].
pub fn segment_and_merge<R: ConstraintRegressor>(
    reg: &R,
    stream: &Samples<'_>,
    ws: &WindowSimilarity,
    opts: SegmentOptions,
    estimation: EstimationOptions,
) -> Result<Segmentation> {
    let runs = segment(
        ws,
        SegmentOptions {
            min_windows: 1,
            ..opts
        },
    );
    merge_segments(reg, stream, ws, &runs, opts, estimation)
}

/// How well segments `a` and `b` (in stream order) share one constraint: `Some(cost / τ)` when
/// they qualify for joining (step 6), `None` otherwise.
fn pair_cost<R: ConstraintRegressor>(
    reg: &R,
    stream: &Samples<'_>,
    a: &Segment,
    b: &Segment,
    opts: SegmentOptions,
    estimation: EstimationOptions,
) -> Result<Option<f64>> {
    let mut parts = vec![stream.slice(a.start, a.end), stream.slice(b.start, b.end)];
    let gap = a.end < b.start;
    if gap {
        parts.push(stream.slice(a.end, b.start));
    }
    let m = similarity_matrix(reg, &parts, estimation)?;
    let nrm = |i: usize, j: usize| m.normalised[(i, j)];
    let tau = segment_tau(opts, nrm(0, 0).max(nrm(1, 1)));
    let mut cost = nrm(0, 1).max(nrm(1, 0));
    if gap {
        let energy = 0.5 * (m.mean_action_sq[0] + m.mean_action_sq[1]);
        cost = cost.max(m.j1[(0, 2)] / energy).max(m.j1[(1, 2)] / energy);
    }
    Ok((cost.is_finite() && tau > 0.0 && cost <= tau).then_some(cost / tau))
}

/// Two segments are in one group (step 9) only when each one's constraint explains the
/// other's data within this factor of their own residuals, whatever `τ`: whole segments are
/// well excited, so a larger ratio is a different constraint (for example two tables 4° apart),
/// even where joining fragments of one table needs the looser `τ`.
pub const GROUP_RELATIVE: f64 = 20.0;

/// `τ` between whole segments whose larger own residual is `own`.
fn segment_tau(opts: SegmentOptions, own: f64) -> f64 {
    let tau = opts.threshold.max(opts.relative * own);
    match opts.segment_relative {
        Some(r) => tau.min(r * own),
        None => tau,
    }
}

/// Precision and recall of proposed segment boundaries against the true ones.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoundaryScore {
    /// Matched proposed boundaries / proposed boundaries (1 when nothing was proposed).
    pub precision: f64,
    /// Matched true boundaries / true boundaries (1 when there are none).
    pub recall: f64,
    /// Boundaries matched one-to-one within the tolerance.
    pub matched: usize,
    /// Proposed boundaries (a start and an end per segment).
    pub proposed: usize,
    /// True boundaries (a start and an end per true segment).
    pub actual: usize,
    /// The tolerance used, in samples.
    pub tolerance: usize,
}

/// Scores `segments` against the true constant-constraint segments `truth` (`(start, end)`
/// sample ranges): every segment contributes its start and its end as boundaries, and a
/// proposed boundary matches an unmatched true one of the same kind (start or end) at most
/// `tolerance` samples away (greedy, closest pairs first). A window cannot resolve a boundary
/// better than its step, so a tolerance of one or two steps is the natural choice.
pub fn boundary_score(
    segments: &[Segment],
    truth: &[(usize, usize)],
    tolerance: usize,
) -> BoundaryScore {
    let mut matched = 0;
    for pick in [0, 1] {
        let prop: Vec<usize> = segments
            .iter()
            .map(|s| if pick == 0 { s.start } else { s.end })
            .collect();
        let act: Vec<usize> = truth
            .iter()
            .map(|&(a, b)| if pick == 0 { a } else { b })
            .collect();
        let mut pairs: Vec<(usize, usize, usize)> = Vec::new();
        for (i, &p) in prop.iter().enumerate() {
            for (j, &a) in act.iter().enumerate() {
                let d = p.abs_diff(a);
                if d <= tolerance {
                    pairs.push((d, i, j));
                }
            }
        }
        pairs.sort_unstable();
        let (mut used_p, mut used_a) = (vec![false; prop.len()], vec![false; act.len()]);
        for (_, i, j) in pairs {
            if !used_p[i] && !used_a[j] {
                used_p[i] = true;
                used_a[j] = true;
                matched += 1;
            }
        }
    }
    let proposed = 2 * segments.len();
    let actual = 2 * truth.len();
    let ratio = |num: usize, den: usize| {
        if den == 0 {
            1.0
        } else {
            num as f64 / den as f64
        }
    };
    BoundaryScore {
        precision: ratio(matched, proposed),
        recall: ratio(matched, actual),
        matched,
        proposed,
        actual,
        tolerance,
    }
}
