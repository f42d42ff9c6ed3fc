//! The Gram matrices `Σ ρ (N Ψ)ᵀ (N Ψ)` of the policy fit's normal equations: in parallel over
//! datasets, by runs of equal projectors, and through the Kronecker structure of locally
//! weighted features (the fast paths of [`LinearPolicy`](super::LinearPolicy)'s fits).

use capl_linalg::faer::linalg::matmul::matmul;
use capl_linalg::faer::{Accum, Mat, MatMut, MatRef, Par};
use rayon::prelude::*;

use super::Normal;
use crate::features::PolicyFeatures;
use crate::projected::ProjectedSamples;

/// `Σ` of per-dataset Grams, computed in parallel (features with a Kronecker structure go
/// through [`gram_kronecker`]).
pub(super) fn gram<F: PolicyFeatures>(
    features: &F,
    data: &[ProjectedSamples],
    weight: impl Fn(&[f64]) -> f64 + Sync,
) -> (Vec<f64>, Vec<f64>) {
    let (n, p) = (features.action_dim(), features.num_params());
    if let Some(m) = features.kronecker_len() {
        return gram_kronecker(features, data, &weight, n, m);
    }
    let parts: Vec<(Vec<f64>, Vec<f64>)> = data
        .par_iter()
        .map(|d| {
            let mut ws = features.workspace();
            let mut psi = vec![0.0; n * p];
            let mut normal = Normal::new(n, p).sparse(features.is_sparse());
            for k in 0..d.len() {
                let w = weight(d.x(k));
                if w == 0.0 {
                    continue;
                }
                features.psi(&mut ws, d.x(k), &mut psi);
                normal.add(&psi, d.projector(k), d.u(k), w);
            }
            normal.into_parts()
        })
        .collect();
    let (mut g, mut r) = (vec![0.0; p * p], vec![0.0; p]);
    for (pg, pr) in parts {
        g.iter_mut().zip(&pg).for_each(|(a, b)| *a += b);
        r.iter_mut().zip(&pr).for_each(|(a, b)| *a += b);
    }
    (g, r)
}

/// Column `col` of [`gram_kronecker`]'s right factor for one sample: the `n(n+1)/2` pair
/// coefficients `ρ (NᵀN)_ij` (`i ≤ j`) each times `φ` (length `m`), then `ρ NᵀN u`. `np` is
/// `N` (`n x n`, row-major), `ntn` scratch of `n²`.
#[inline(always)]
fn right_column(
    n: usize,
    np: &[f64],
    u: &[f64],
    w: f64,
    phi: &[f64],
    ntn: &mut [f64],
    col: &mut [f64],
) {
    let m = phi.len();
    for i in 0..n {
        for j in i..n {
            let v: f64 = (0..n).map(|l| np[l * n + i] * np[l * n + j]).sum();
            ntn[i * n + j] = w * v;
            ntn[j * n + i] = w * v;
        }
    }
    let (blocks_out, task_out) = col.split_at_mut(n * (n + 1) / 2 * m);
    let mut chunks = blocks_out.chunks_exact_mut(m);
    for i in 0..n {
        for j in i..n {
            let c = ntn[i * n + j];
            if let Some(dst) = chunks.next() {
                for (o, &v) in dst.iter_mut().zip(phi) {
                    *o = c * v;
                }
            }
        }
    }
    for (i, o) in task_out.iter_mut().enumerate() {
        *o = (0..n).map(|j| ntn[i * n + j] * u[j]).sum::<f64>();
    }
}

/// [`right_column`] for every kept sample `(dataset, index, ρ)` (`m` features each, in
/// `phi_all`) at the compile-time action dimension `N` (the loops unrolled, no bounds checks
/// on `N` and `u`): the same operations in the same order, so the same bits.
fn right_columns<const N: usize>(
    data: &[ProjectedSamples],
    kept: &[(usize, usize, f64)],
    m: usize,
    phi_all: &[f64],
    right: &mut [f64],
) {
    if m == 0 {
        return;
    }
    let cols = N * (N + 1) / 2 * m + N;
    let mut ntn = [[0.0f64; N]; N];
    for ((&(di, t, w), phi), col) in kept
        .iter()
        .zip(phi_all.chunks_exact(m))
        .zip(right.chunks_exact_mut(cols))
    {
        let d = &data[di];
        let (np, u) = (&d.projector(t)[..N * N], &d.u(t)[..N]);
        for i in 0..N {
            for j in i..N {
                let v: f64 = (0..N).map(|l| np[l * N + i] * np[l * N + j]).sum();
                ntn[i][j] = w * v;
                ntn[j][i] = w * v;
            }
        }
        let (blocks_out, task_out) = col.split_at_mut(N * (N + 1) / 2 * m);
        let mut chunks = blocks_out.chunks_exact_mut(m);
        for i in 0..N {
            for j in i..N {
                let c = ntn[i][j];
                if let Some(dst) = chunks.next() {
                    for (o, &v) in dst.iter_mut().zip(phi) {
                        *o = c * v;
                    }
                }
            }
        }
        for (o, row) in task_out.iter_mut().zip(&ntn) {
            *o = (0..N).map(|j| row[j] * u[j]).sum::<f64>();
        }
    }
}

/// Mean samples per run of one projector above which [`gram_kronecker`] takes [`gram_runs`]
/// (its one `m x m` product per run then costs less than `n(n+1)/2 · m` columns per sample).
const RUN_MIN: usize = 16;

/// [`gram_kronecker`]'s block sums when its `k` kept samples come in `runs` (ranges of `kept`)
/// under one projector `N` each: a run's Gram blocks are `(NᵀN)_ij · Φ_run diag(ρ) Φ_runᵀ`,
/// one `m x m` product per run (`s`) instead of a right factor of `n(n+1)/2 · m` columns per
/// sample, and the task columns are `Φ [ρ NᵀN u]ᵀ`. Fills `g` (`m x cols`, zero on entry) with
/// the same sums as the general path, to rounding. `scaled` (`m x k`) and `task` (`n x k`) are
/// scratch, `ntn` `n x n`.
#[allow(clippy::too_many_arguments)]
fn gram_runs(
    data: &[ProjectedSamples],
    kept: &[(usize, usize, f64)],
    runs: &[(usize, usize)],
    n: usize,
    phi_all: &[f64],
    scaled: &mut [f64],
    task: &mut [f64],
    ntn: &mut [f64],
    s: &mut Mat<f64>,
    mut g: MatMut<'_, f64>,
) {
    let (m, k) = (g.nrows(), kept.len());
    let pairs = n * (n + 1) / 2;
    let phi = MatRef::from_column_major_slice(phi_all, m, k);
    // `ρ φ`; the global fit's weights are all 1 (no copy then).
    let scaled = if kept.iter().all(|&(_, _, w)| w == 1.0) {
        phi
    } else {
        for ((&(_, _, w), phi), sc) in kept
            .iter()
            .zip(phi_all.chunks_exact(m))
            .zip(scaled.chunks_exact_mut(m))
        {
            for (o, &v) in sc.iter_mut().zip(phi) {
                *o = w * v;
            }
        }
        MatRef::from_column_major_slice(&scaled[..m * k], m, k)
    };
    for &(a, b) in runs {
        let (di, t0, _) = kept[a];
        let np = data[di].projector(t0);
        for i in 0..n {
            for j in i..n {
                let v: f64 = (0..n).map(|l| np[l * n + i] * np[l * n + j]).sum();
                ntn[i * n + j] = v;
                ntn[j * n + i] = v;
            }
        }
        matmul(
            s.as_mut(),
            Accum::Replace,
            phi.subcols(a, b - a),
            scaled.subcols(a, b - a).transpose(),
            1.0,
            Par::Seq,
        );
        let mut pair = 0;
        for i in 0..n {
            for j in i..n {
                let c = ntn[i * n + j];
                for col in 0..m {
                    let src = s.col(col);
                    let mut dst = g.as_mut().col_mut(pair * m + col);
                    match (src.try_as_col_major(), dst.as_mut().try_as_col_major_mut()) {
                        (Some(src), Some(dst)) => {
                            for (o, &v) in dst.as_slice_mut().iter_mut().zip(src.as_slice()) {
                                *o += c * v;
                            }
                        }
                        _ => {
                            for row in 0..m {
                                dst[row] += c * src[row];
                            }
                        }
                    }
                }
                pair += 1;
            }
        }
        for (&(di, t, w), out) in kept[a..b]
            .iter()
            .zip(task[a * n..b * n].chunks_exact_mut(n))
        {
            let u = data[di].u(t);
            for (i, o) in out.iter_mut().enumerate() {
                *o = w * (0..n).map(|j| ntn[i * n + j] * u[j]).sum::<f64>();
            }
        }
    }
    matmul(
        g.subcols_mut(pairs * m, n),
        Accum::Replace,
        phi,
        MatRef::from_column_major_slice(&task[..n * k], n, k).transpose(),
        1.0,
        Par::Seq,
    );
}

/// Samples per block of [`gram_kronecker`]: a fixed size, so the sums do not depend on the
/// thread count.
const GRAM_BLOCK: usize = 512;

/// The normal equations for `Ψ = I_n ⊗ φᵀ` (parameters `w = [w_1; …; w_n]`, `w_i` of length
/// `m`): `G = Σ ρ (NᵀN) ⊗ φφᵀ`, `r = Σ ρ (NᵀN u) ⊗ φ` — the same matrices as forming `N Ψ`.
///
/// Each of the `n(n+1)/2` distinct blocks of `G` is a weighted Gram `Φ diag(ρ (NᵀN)_ij) Φᵀ` of
/// the feature matrix `Φ` (`m x T`), and `r`'s blocks are `Φ (ρ NᵀN u)_i`: per block of
/// [`GRAM_BLOCK`] samples one matrix product `Φ [C_11 Φᵀ … C_nn Φᵀ, ρ NᵀN u]` (faer's SIMD
/// kernel), blocks in parallel, merged in order. When a block's samples come in long runs under
/// one projector (a constant constraint per trajectory), [`gram_runs`] takes one `m x m`
/// product per run instead.
fn gram_kronecker<F: PolicyFeatures>(
    features: &F,
    data: &[ProjectedSamples],
    weight: &(impl Fn(&[f64]) -> f64 + Sync),
    n: usize,
    m: usize,
) -> (Vec<f64>, Vec<f64>) {
    let p = n * m;
    let pairs = n * (n + 1) / 2;
    let cols = pairs * m + n;
    // Blocks of consecutive samples, possibly spanning datasets: (dataset, start, end).
    let mut blocks: Vec<Vec<(usize, usize, usize)>> = Vec::new();
    let mut current = Vec::new();
    let mut filled = 0;
    for (di, d) in data.iter().enumerate() {
        let mut start = 0;
        while start < d.len() {
            let end = d.len().min(start + GRAM_BLOCK - filled);
            current.push((di, start, end));
            filled += end - start;
            start = end;
            if filled == GRAM_BLOCK {
                blocks.push(std::mem::take(&mut current));
                filled = 0;
            }
        }
    }
    if !current.is_empty() {
        blocks.push(current);
    }
    // One contiguous run of blocks per thread: `map_init`'s buffers are then allocated once
    // per thread, not once per work-stealing split.
    let per_thread = blocks.len().div_ceil(rayon::current_num_threads().max(1));
    let partial: Vec<Mat<f64>> = blocks
        .par_iter()
        .with_min_len(per_thread.max(1))
        .map_init(
            // Per thread: the states and weights of one block's kept samples, Φ (m x block,
            // column-major) and the right factor (cols x block, column-major): column k holds
            // sample k's pair coefficients times φ, then ρ NᵀN u. Every column used is
            // overwritten first, so the buffers are zeroed only once per thread.
            || {
                (
                    Vec::<(usize, usize, f64)>::with_capacity(GRAM_BLOCK),
                    Vec::<&[f64]>::with_capacity(GRAM_BLOCK),
                    vec![0.0; m * GRAM_BLOCK],
                    vec![0.0; cols * GRAM_BLOCK],
                    vec![0.0; n * n],
                    Vec::<(usize, usize)>::with_capacity(GRAM_BLOCK),
                    Mat::<f64>::zeros(m, m),
                )
            },
            |(kept, xs, phi_buf, right_buf, ntn, runs, s_buf), segments| {
                kept.clear();
                xs.clear();
                for &(di, a, b) in segments {
                    let d = &data[di];
                    for t in a..b {
                        let w = weight(d.x(t));
                        if w != 0.0 {
                            kept.push((di, t, w));
                            xs.push(d.x(t));
                        }
                    }
                }
                let k = kept.len();
                let phi_all = &mut phi_buf[..m * k];
                features.kronecker_phi_many(xs, phi_all);
                // Runs of consecutive samples of one dataset under one projector (bit for
                // bit): a constant constraint per trajectory, as the comparison protocol's.
                runs.clear();
                let mut start = 0;
                for t in 1..=k {
                    let split = t == k || {
                        let ((da, ta, _), (db, tb, _)) = (kept[t - 1], kept[t]);
                        da != db || data[da].projector(ta) != data[db].projector(tb)
                    };
                    if split {
                        runs.push((start, t));
                        start = t;
                    }
                }
                let mut g = Mat::<f64>::zeros(m, cols);
                if k > 0 && k >= RUN_MIN * runs.len() {
                    let (scaled, task) = right_buf[..(m + n) * k].split_at_mut(m * k);
                    gram_runs(
                        data,
                        kept,
                        runs,
                        n,
                        phi_all,
                        scaled,
                        task,
                        ntn,
                        s_buf,
                        g.as_mut(),
                    );
                    capl_linalg::clear_upper_simd_state();
                    return g;
                }
                let right = &mut right_buf[..cols * k];
                match n {
                    1 => right_columns::<1>(data, kept, m, phi_all, right),
                    2 => right_columns::<2>(data, kept, m, phi_all, right),
                    3 => right_columns::<3>(data, kept, m, phi_all, right),
                    _ => {
                        for ((&(di, t, w), phi), col) in kept
                            .iter()
                            .zip(phi_all.chunks_exact(m))
                            .zip(right.chunks_exact_mut(cols))
                        {
                            let d = &data[di];
                            right_column(n, d.projector(t), d.u(t), w, phi, ntn, col);
                        }
                    }
                }
                matmul(
                    g.as_mut(),
                    Accum::Replace,
                    MatRef::from_column_major_slice(&phi_buf[..m * k], m, k),
                    MatRef::from_column_major_slice(&right_buf[..cols * k], cols, k).transpose(),
                    1.0,
                    Par::Seq,
                );
                capl_linalg::clear_upper_simd_state();
                g
            },
        )
        .collect();
    let mut sum = Mat::<f64>::zeros(m, cols);
    for g in &partial {
        sum += g;
    }
    // Unpack into the upper triangle of G (p x p, row-major) and r.
    let (mut g, mut r) = (vec![0.0; p * p], vec![0.0; p]);
    let mut pair = 0;
    for i in 0..n {
        for j in i..n {
            for a in 0..m {
                let b0 = if i == j { a } else { 0 };
                for b in b0..m {
                    g[(i * m + a) * p + j * m + b] = sum[(a, pair * m + b)];
                }
            }
            pair += 1;
        }
    }
    for i in 0..n {
        for a in 0..m {
            r[i * m + a] = sum[(a, pairs * m + i)];
        }
    }
    (g, r)
}
