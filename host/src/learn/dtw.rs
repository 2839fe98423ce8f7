//! Dynamic Time Warping (Sakoe & Chiba 1978; paper §II-B): aligning demonstrations
//! performed at different speeds.
//!
//! Sequences are multi-dimensional, stored row-major (`n` rows of `dim` values).
//! There is one warping path over the vector cost `|a_i − b_j|²` (not one path per
//! channel), and channels should be standardised first ([`standardise`]) so that
//! newtons and metres per second weigh alike. The cost is
//! `sqrt(Σ_path |a_i − b_j|²)`, the convention of dtaidistance.
//!
//! Exact DTW is the band `None`; a Sakoe–Chiba band `Some(w)` allows only cells with
//! `|i − j| ≤ max(w, |n − m|)` (widened to the length difference so that a path
//! always exists). Exact banded DTW is both faster and more accurate than
//! approximations such as FastDTW (Wu & Keogh 2020).

/// Why two sequences cannot be aligned.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum DtwError {
    /// A sequence has no rows, or a dimension of zero.
    #[error("DTW needs non-empty sequences of at least one channel")]
    Empty,
    /// A sequence's length is not a multiple of its dimension.
    #[error("sequence of {len} values is not a whole number of {dim}-value rows")]
    Ragged {
        /// Values given.
        len: usize,
        /// Channels per row.
        dim: usize,
    },
    /// A value is NaN or infinite.
    #[error("row {row} of sequence {sequence} is not finite")]
    NonFinite {
        /// 0 for the first sequence, 1 for the second.
        sequence: usize,
        /// The offending row.
        row: usize,
    },
}

/// The result of aligning `a` (rows `i`) with `b` (rows `j`).
#[derive(Clone, Debug, PartialEq)]
pub struct Alignment {
    /// `sqrt(Σ_path |a_i − b_j|²)`.
    pub cost: f64,
    /// Matched pairs `(i, j)` from `(0, 0)` to `(n − 1, m − 1)`, each step advancing `i`,
    /// `j` or both by one.
    pub path: Vec<(usize, usize)>,
}

fn rows(seq: &[f64], dim: usize, sequence: usize) -> Result<usize, DtwError> {
    if dim == 0 || seq.is_empty() {
        return Err(DtwError::Empty);
    }
    if !seq.len().is_multiple_of(dim) {
        return Err(DtwError::Ragged {
            len: seq.len(),
            dim,
        });
    }
    if let Some(row) = seq
        .chunks_exact(dim)
        .position(|r| !r.iter().all(|x| x.is_finite()))
    {
        return Err(DtwError::NonFinite { sequence, row });
    }
    Ok(seq.len() / dim)
}

/// Aligns `a` and `b` (row-major, `dim` channels) within an optional Sakoe–Chiba band.
/// Time and memory are proportional to the cells inside the band (`n · (2w + 1)`; exact
/// DTW of two 2,500-row sequences holds 6.25 M cells, 50 MB).
pub fn dtw(a: &[f64], b: &[f64], dim: usize, band: Option<usize>) -> Result<Alignment, DtwError> {
    let n = rows(a, dim, 0)?;
    let m = rows(b, dim, 1)?;
    let w = band.map_or(n.max(m), |w| w.max(n.abs_diff(m)));
    // Row i holds columns lo(i)..=hi(i); both bounds never decrease with i.
    let lo = |i: usize| i.saturating_sub(w);
    let hi = |i: usize| (i + w).min(m - 1);
    let mut start = Vec::with_capacity(n + 1);
    start.push(0);
    for i in 0..n {
        start.push(start[i] + hi(i) + 1 - lo(i));
    }
    let mut acc = vec![f64::INFINITY; start[n]];
    // Accumulated cost at (i, j), infinite outside the band.
    let at = |acc: &[f64], i: usize, j: usize| -> f64 {
        if j < lo(i) || j > hi(i) {
            f64::INFINITY
        } else {
            acc[start[i] + j - lo(i)]
        }
    };
    for i in 0..n {
        let ai = &a[i * dim..(i + 1) * dim];
        for j in lo(i)..=hi(i) {
            let bj = &b[j * dim..(j + 1) * dim];
            let d: f64 = ai.iter().zip(bj).map(|(x, y)| (x - y) * (x - y)).sum();
            let best = match (i, j) {
                (0, 0) => 0.0,
                (0, _) => acc[start[i] + j - 1 - lo(i)],
                (_, 0) => at(&acc, i - 1, 0),
                _ => {
                    let left = if j > lo(i) {
                        acc[start[i] + j - 1 - lo(i)]
                    } else {
                        f64::INFINITY
                    };
                    at(&acc, i - 1, j - 1).min(at(&acc, i - 1, j)).min(left)
                }
            };
            acc[start[i] + j - lo(i)] = d + best;
        }
    }
    // Back from the end, preferring the diagonal on ties (the shortest such path).
    let mut path = vec![(n - 1, m - 1)];
    let (mut i, mut j) = (n - 1, m - 1);
    while (i, j) != (0, 0) {
        (i, j) = if i == 0 {
            (0, j - 1)
        } else if j == 0 {
            (i - 1, 0)
        } else {
            let diag = at(&acc, i - 1, j - 1);
            let up = at(&acc, i - 1, j);
            let left = at(&acc, i, j - 1);
            if diag <= up && diag <= left {
                (i - 1, j - 1)
            } else if up <= left {
                (i - 1, j)
            } else {
                (i, j - 1)
            }
        };
        path.push((i, j));
    }
    path.reverse();
    Ok(Alignment {
        cost: at(&acc, n - 1, m - 1).sqrt(),
        path,
    })
}

/// The sequences with every channel centred and scaled to unit standard deviation,
/// using the mean and deviation pooled over all of them (so they stay comparable).
/// A channel constant over all sequences is only centred: it is zero everywhere and
/// adds nothing to any distance.
pub fn standardise(seqs: &[&[f64]], dim: usize) -> Result<Vec<Vec<f64>>, DtwError> {
    let mut total = 0usize;
    for (s, seq) in seqs.iter().enumerate() {
        total += rows(seq, dim, s)?;
    }
    let mut mean = vec![0.0; dim];
    for row in seqs.iter().flat_map(|s| s.chunks_exact(dim)) {
        for (m, x) in mean.iter_mut().zip(row) {
            *m += x / total as f64;
        }
    }
    let mut var = vec![0.0; dim];
    for row in seqs.iter().flat_map(|s| s.chunks_exact(dim)) {
        for ((v, x), m) in var.iter_mut().zip(row).zip(&mean) {
            *v += (x - m) * (x - m) / total as f64;
        }
    }
    let scale: Vec<f64> = var
        .iter()
        .map(|v| if *v > 0.0 { 1.0 / v.sqrt() } else { 1.0 })
        .collect();
    Ok(seqs
        .iter()
        .map(|s| {
            s.chunks_exact(dim)
                .flat_map(|row| (0..dim).map(|c| (row[c] - mean[c]) * scale[c]))
                .collect()
        })
        .collect())
}

/// Puts `seq` (rows `j`, `dim` channels) onto the time base of the reference it was
/// aligned with (rows `i`, `ref_len` of them): row `i` of the result is the mean of the
/// rows of `seq` the path matches with reference row `i`. Every aligned demonstration
/// then has the reference's length, so a slow demonstration does not outweigh a fast
/// one in the fit merely by having more samples.
pub fn warp_onto(path: &[(usize, usize)], seq: &[f64], dim: usize, ref_len: usize) -> Vec<f64> {
    let mut out = vec![0.0; ref_len * dim];
    let mut count = vec![0usize; ref_len];
    for &(i, j) in path {
        if i < ref_len && (j + 1) * dim <= seq.len() {
            count[i] += 1;
            for c in 0..dim {
                out[i * dim + c] += seq[j * dim + c];
            }
        }
    }
    for (row, n) in out.chunks_exact_mut(dim).zip(&count) {
        if *n > 0 {
            row.iter_mut().for_each(|x| *x /= *n as f64);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::rngs::StdRng;
    use rand::{Rng, SeedableRng};

    /// The independent reference: the minimum over every monotone path, by plain
    /// recursion from the end, of the summed squared distances (within the band).
    fn brute_force(a: &[f64], b: &[f64], dim: usize, w: usize, i: usize, j: usize) -> f64 {
        if i.abs_diff(j) > w {
            return f64::INFINITY;
        }
        let d: f64 = (0..dim)
            .map(|c| (a[i * dim + c] - b[j * dim + c]).powi(2))
            .sum();
        if i == 0 && j == 0 {
            return d;
        }
        let mut best = f64::INFINITY;
        if i > 0 {
            best = best.min(brute_force(a, b, dim, w, i - 1, j));
        }
        if j > 0 {
            best = best.min(brute_force(a, b, dim, w, i, j - 1));
        }
        if i > 0 && j > 0 {
            best = best.min(brute_force(a, b, dim, w, i - 1, j - 1));
        }
        d + best
    }

    fn path_cost(a: &[f64], b: &[f64], dim: usize, path: &[(usize, usize)]) -> f64 {
        path.iter()
            .map(|&(i, j)| {
                (0..dim)
                    .map(|c| (a[i * dim + c] - b[j * dim + c]).powi(2))
                    .sum::<f64>()
            })
            .sum::<f64>()
            .sqrt()
    }

    fn random(rng: &mut StdRng, rows: usize, dim: usize) -> Vec<f64> {
        (0..rows * dim)
            .map(|_| rng.random_range(-1.0..1.0))
            .collect()
    }

    #[test]
    fn equals_brute_force_on_small_random_sequences() {
        let mut rng = StdRng::seed_from_u64(11);
        for _ in 0..60 {
            let dim = rng.random_range(1..4);
            let (n, m) = (rng.random_range(1..8), rng.random_range(1..8));
            let (a, b) = (random(&mut rng, n, dim), random(&mut rng, m, dim));
            for band in [None, Some(0), Some(1), Some(2)] {
                let w = band.map_or(n.max(m), |w| w.max(n.abs_diff(m)));
                let reference = brute_force(&a, &b, dim, w, n - 1, m - 1).sqrt();
                let got = dtw(&a, &b, dim, band).unwrap();
                assert!((got.cost - reference).abs() <= 1e-12 * reference.max(1.0));
                // The path is valid, within the band, and costs what is reported.
                assert_eq!(got.path.first(), Some(&(0, 0)));
                assert_eq!(got.path.last(), Some(&(n - 1, m - 1)));
                for s in got.path.windows(2) {
                    let (di, dj) = (s[1].0 - s[0].0, s[1].1 - s[0].1);
                    assert!(di <= 1 && dj <= 1 && di + dj >= 1);
                }
                assert!(got.path.iter().all(|(i, j)| i.abs_diff(*j) <= w));
                let along = path_cost(&a, &b, dim, &got.path);
                assert!((along - got.cost).abs() <= 1e-12 * reference.max(1.0));
            }
        }
    }

    #[test]
    fn banded_equals_exact_when_the_band_is_wide() {
        let mut rng = StdRng::seed_from_u64(5);
        let (a, b) = (random(&mut rng, 40, 3), random(&mut rng, 33, 3));
        let exact = dtw(&a, &b, 3, None).unwrap();
        assert_eq!(dtw(&a, &b, 3, Some(40)).unwrap(), exact);
        assert_eq!(dtw(&a, &b, 3, Some(1000)).unwrap(), exact);
        // A narrow band can only cost more.
        assert!(dtw(&a, &b, 3, Some(7)).unwrap().cost >= exact.cost);
    }

    #[test]
    fn a_slowed_copy_aligns_at_zero_cost_and_warps_back() {
        // b is a played at half speed (each row twice).
        let a: Vec<f64> = (0..20).flat_map(|i| [i as f64, (i as f64).sin()]).collect();
        let b: Vec<f64> = a.chunks(2).flat_map(|r| [r[0], r[1], r[0], r[1]]).collect();
        let al = dtw(&a, &b, 2, Some(25)).unwrap();
        assert_eq!(al.cost, 0.0);
        assert_eq!(warp_onto(&al.path, &b, 2, 20), a);
    }

    #[test]
    fn standardised_channels_have_zero_mean_and_unit_deviation() {
        let a = [1.0, 100.0, 5.0, 3.0, 300.0, 5.0];
        let b = [2.0, 200.0, 5.0];
        let s = standardise(&[&a, &b], 3).unwrap();
        let all: Vec<f64> = s.concat();
        for c in 0..3 {
            let col: Vec<f64> = all.chunks(3).map(|r| r[c]).collect();
            let mean = col.iter().sum::<f64>() / 3.0;
            let var = col.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / 3.0;
            assert!(mean.abs() < 1e-12);
            // The constant third channel is centred only.
            let expected = if c == 2 { 0.0 } else { 1.0 };
            assert!((var - expected).abs() < 1e-12);
        }
    }

    #[test]
    fn bad_sequences_are_errors() {
        assert_eq!(dtw(&[], &[1.0], 1, None), Err(DtwError::Empty));
        assert_eq!(
            dtw(&[1.0, 2.0, 3.0], &[1.0, 2.0], 2, None),
            Err(DtwError::Ragged { len: 3, dim: 2 })
        );
        assert_eq!(
            dtw(&[1.0, 2.0], &[1.0, f64::NAN], 1, None),
            Err(DtwError::NonFinite {
                sequence: 1,
                row: 1
            })
        );
    }
}
