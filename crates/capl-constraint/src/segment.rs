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
//! 9. Groups are recomputed from the segment constraints (step 3's rule between segments).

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
        }
    }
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
    // Groups from the segments' own constraints.
    if !segs.is_empty() {
        let parts: Vec<Samples<'_>> = segs.iter().map(|g| stream.slice(g.start, g.end)).collect();
        let m = similarity_matrix(reg, &parts, estimation)?;
        let nrm = |a: usize, b: usize| m.normalised[(a, b)];
        let same = |a: usize, b: usize| {
            let v = nrm(a, b).max(nrm(b, a));
            let tau = opts.threshold.max(opts.relative * nrm(a, a).max(nrm(b, b)));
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
    let tau = opts.threshold.max(opts.relative * nrm(0, 0).max(nrm(1, 1)));
    let mut cost = nrm(0, 1).max(nrm(1, 0));
    if gap {
        let energy = 0.5 * (m.mean_action_sq[0] + m.mean_action_sq[1]);
        cost = cost.max(m.j1[(0, 2)] / energy).max(m.j1[(1, 2)] / energy);
    }
    Ok((cost.is_finite() && tau > 0.0 && cost <= tau).then_some(cost / tau))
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
