//! A sparse LDLᵀ of a symmetric quasi-definite matrix whose unknowns come in a chain of
//! groups (a knot's variables and the equality rows that end at it), by the frontal
//! method: groups are eliminated in order, each from a dense front that holds the group and
//! the later unknowns it couples to after fill. With a time chain the fronts stay the size of
//! one knot plus its interface to the next, so the cost grows linearly with the knots, and
//! the dense kernels (faer) run at BLAS-3 speed. Any structure is factored correctly; the
//! chain only decides the speed.
//!
//! Quasi-definite (positive block on the variables, negative on the equality rows) means no
//! pivoting is needed in any order; pivots of the wrong sign or too small are replaced by a
//! small value of the expected sign (dynamic regularisation) and counted.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::ldlt::factor::{
    LdltRegularization, cholesky_in_place, cholesky_in_place_scratch,
};
use faer::linalg::matmul::matmul;
use faer::linalg::matmul::triangular::{self, BlockStructure};
use faer::linalg::triangular_solve::{
    solve_unit_lower_triangular_in_place, solve_unit_upper_triangular_in_place,
};
use faer::{Accum, Mat, Par};

/// The pattern of a chain-structured matrix: the elimination order, the groups and the
/// lower triangle in that order.
pub struct Symbolic {
    /// Elimination position of each unknown.
    pos: Vec<usize>,
    /// Unknown at each position.
    unknown: Vec<usize>,
    groups: Vec<Group>,
    /// Lower triangle by column, in positions: column `c` holds rows `row[col[c]..col[c+1]]`,
    /// increasing, its diagonal first.
    col: Vec<usize>,
    row: Vec<usize>,
}

/// One group: the positions `start..start + len`, and the later positions it updates.
struct Group {
    start: usize,
    len: usize,
    update: Vec<usize>,
}

impl Symbolic {
    /// The pattern over `n` unknowns, `group[u]` being the group of unknown `u` (groups are
    /// eliminated in increasing order) and `pairs` the coupled unknown pairs (either order,
    /// repeats allowed; diagonals are always present).
    pub fn new(group: &[usize], pairs: impl Iterator<Item = (usize, usize)>) -> Symbolic {
        let n = group.len();
        let mut unknown: Vec<usize> = (0..n).collect();
        unknown.sort_by_key(|&u| (group[u], u));
        let mut pos = vec![0; n];
        for (p, &u) in unknown.iter().enumerate() {
            pos[u] = p;
        }
        // A counting sort by column, then each column's rows deduplicated with a marker and
        // sorted: linear in the pairs, where one sort of all of them (millions for a long
        // plan's condensed inequalities) was most of a QP's setup.
        let entries: Vec<(u32, u32)> = pairs
            .map(|(a, b)| {
                let (pa, pb) = (pos[a], pos[b]);
                (pa.min(pb) as u32, pa.max(pb) as u32)
            })
            .collect();
        let mut begin = vec![0usize; n + 1];
        for &(c, _) in &entries {
            begin[c as usize + 1] += 1;
        }
        for c in 0..n {
            begin[c + 1] += begin[c];
        }
        let mut fill = begin.clone();
        let mut bucket = vec![0u32; entries.len()];
        for &(c, r) in &entries {
            bucket[fill[c as usize]] = r;
            fill[c as usize] += 1;
        }
        drop(entries);
        let mut mark = vec![usize::MAX; n];
        let mut col = vec![0; n + 1];
        let mut row: Vec<usize> = Vec::with_capacity(bucket.len() / 2 + n);
        for c in 0..n {
            let first = row.len();
            // The diagonal is always present, and first.
            mark[c] = c;
            row.push(c);
            for &r in &bucket[begin[c]..begin[c + 1]] {
                let r = r as usize;
                if mark[r] != c {
                    mark[r] = c;
                    row.push(r);
                }
            }
            row[first..].sort_unstable();
            col[c + 1] = row.len();
        }
        let mut groups = Vec::new();
        let mut start = 0;
        let mut carried: Vec<usize> = Vec::new();
        while start < n {
            let g = group[unknown[start]];
            let mut end = start;
            while end < n && group[unknown[end]] == g {
                end += 1;
            }
            let mut update: Vec<usize> = carried.iter().copied().filter(|&p| p >= end).collect();
            for c in start..end {
                update.extend(
                    row[col[c]..col[c + 1]]
                        .iter()
                        .copied()
                        .filter(|&r| r >= end),
                );
            }
            update.sort_unstable();
            update.dedup();
            carried = update.clone();
            groups.push(Group {
                start,
                len: end - start,
                update,
            });
            start = end;
        }
        Symbolic {
            pos,
            unknown,
            groups,
            col,
            row,
        }
    }

    /// Number of stored lower-triangle entries (the values [`factor`] takes).
    pub fn nnz(&self) -> usize {
        self.row.len()
    }

    /// Where entry (`a`, `b`) (unknowns, either order) sits among the values, if present.
    pub fn entry(&self, a: usize, b: usize) -> Option<usize> {
        let (pa, pb) = (self.pos[a], self.pos[b]);
        let (c, r) = (pa.min(pb), pa.max(pb));
        let rows = &self.row[self.col[c]..self.col[c + 1]];
        rows.binary_search(&r).ok().map(|k| self.col[c] + k)
    }

    /// Number of groups.
    pub fn groups(&self) -> usize {
        self.groups.len()
    }

    /// Each group's size and update size, for figures.
    pub fn sizes(&self) -> Vec<(usize, usize)> {
        self.groups
            .iter()
            .map(|g| (g.len, g.update.len()))
            .collect()
    }

    /// The largest front (group plus update), for figures.
    pub fn largest_front(&self) -> usize {
        self.groups
            .iter()
            .map(|g| g.len + g.update.len())
            .max()
            .unwrap_or(0)
    }

    /// Dense flops of one factorisation (of each Schur update, the lower half), for figures.
    pub fn flops(&self) -> f64 {
        self.groups
            .iter()
            .map(|g| {
                let (a, u) = (g.len as f64, g.update.len() as f64);
                a * a * a / 3.0 + a * a * u + a * u * u / 2.0
            })
            .sum()
    }

    /// `y = K x` for the matrix with these `values`, unknowns in their own order.
    pub fn multiply(&self, values: &[f64], x: &[f64]) -> Vec<f64> {
        let mut y = vec![0.0; x.len()];
        for c in 0..self.unknown.len() {
            let uc = self.unknown[c];
            for k in self.col[c]..self.col[c + 1] {
                let ur = self.unknown[self.row[k]];
                y[ur] += values[k] * x[uc];
                if ur != uc {
                    y[uc] += values[k] * x[ur];
                }
            }
        }
        y
    }
}

/// A factor: per group the unit-lower `L11` with `D` on its diagonal, and `L21`; and the
/// buffers that [`refactor`] fills again instead of allocating.
pub struct Factor {
    l11: Vec<Mat<f64>>,
    l21: Vec<Mat<f64>>,
    /// Pivots replaced by the dynamic regularisation.
    pub regularized: usize,
    /// The dense front, laid out as a fresh `Mat` of its shape would be (see [`front_view`]).
    front: Vec<f64>,
    /// The update a group passes to the next.
    carry: Mat<f64>,
    /// faer's scratch for the LDLᵀ of a group, and the widest group it serves.
    mem: MemBuffer,
    mem_for: usize,
    /// Each position's row in the current front.
    loc: Vec<usize>,
}

/// Factors the matrix with `values` (aligned with the symbolic entries); `positive[u]` says
/// whether unknown `u`'s pivot is expected positive. Pivots below `eps` in the expected
/// direction are replaced by `±delta`.
pub fn factor(sym: &Symbolic, values: &[f64], positive: &[bool], delta: f64, eps: f64) -> Factor {
    let mut out = Factor {
        l11: Vec::new(),
        l21: Vec::new(),
        regularized: 0,
        front: Vec::new(),
        carry: Mat::new(),
        mem: MemBuffer::new(faer::dyn_stack::StackReq::empty()),
        mem_for: 0,
        loc: Vec::new(),
    };
    refactor(&mut out, sym, values, positive, delta, eps);
    out
}

/// [`factor`] into `out`, reusing its buffers: an interior point factors the same pattern
/// at every iteration, and fresh fronts of a TO's knots (up to a megabyte each) cost page
/// faults each time. The result is the same to the bit.
pub fn refactor(
    out: &mut Factor,
    sym: &Symbolic,
    values: &[f64],
    positive: &[bool],
    delta: f64,
    eps: f64,
) {
    let n = sym.unknown.len();
    let signs: Vec<i8> = (0..n)
        .map(|p| if positive[sym.unknown[p]] { 1 } else { -1 })
        .collect();
    out.loc.clear();
    out.loc.resize(n, usize::MAX);
    let groups = sym.groups.len();
    out.l11.resize_with(groups, Mat::new);
    out.l21.resize_with(groups, Mat::new);
    out.regularized = 0;
    let widest = sym.groups.iter().map(|g| g.len).max().unwrap_or(0);
    if out.mem_for < widest {
        out.mem = MemBuffer::new(cholesky_in_place_scratch::<f64>(
            widest,
            Par::Seq,
            Default::default(),
        ));
        out.mem_for = widest;
    }
    let mut carried: Option<&[usize]> = None;
    for (gi, g) in sym.groups.iter().enumerate() {
        let (a, u) = (g.len, g.update.len());
        for i in 0..a {
            out.loc[g.start + i] = i;
        }
        for (j, &p) in g.update.iter().enumerate() {
            out.loc[p] = a + j;
        }
        let mut front = front_view(&mut out.front, a + u);
        front.fill(0.0);
        for c in g.start..g.start + a {
            for k in sym.col[c]..sym.col[c + 1] {
                front[(out.loc[sym.row[k]], c - g.start)] += values[k];
            }
        }
        if let Some(idx) = carried.take() {
            let s = &out.carry;
            for (jb, &pb) in idx.iter().enumerate() {
                let cb = out.loc[pb];
                for (ja, &pa) in idx.iter().enumerate().skip(jb) {
                    front[(out.loc[pa], cb)] += s[(ja, jb)];
                }
            }
        }
        let (mut l11, _, mut b, mut c) = front.split_at_mut(a, a);
        let reg = LdltRegularization {
            dynamic_regularization_signs: Some(&signs[g.start..g.start + a]),
            dynamic_regularization_delta: delta,
            dynamic_regularization_epsilon: eps,
        };
        match cholesky_in_place(
            l11.as_mut(),
            reg,
            Par::Seq,
            MemStack::new(&mut out.mem),
            Default::default(),
        ) {
            Ok(info) => out.regularized += info.dynamic_regularization_count,
            // With a sign for every pivot the regularisation replaces zero pivots; this arm
            // only guards a future change of faer's contract.
            Err(_) => out.regularized += a,
        }
        // B ← B L11⁻ᵀ, then L21 = B D⁻¹ and C ← C − L21 Bᵀ.
        solve_unit_lower_triangular_in_place(l11.as_ref(), b.as_mut().transpose_mut(), Par::Seq);
        let l21 = &mut out.l21[gi];
        l21.resize_with(u, a, |_, _| 0.0);
        l21.copy_from(b.as_ref());
        for i in 0..a {
            let d = l11[(i, i)];
            for j in 0..u {
                l21[(j, i)] /= d;
            }
        }
        // Only C's lower triangle is read (the carry below, the next front's LDLᵀ): half
        // the Schur update's flops.
        triangular::matmul(
            c.as_mut(),
            BlockStructure::TriangularLower,
            Accum::Add,
            l21.as_ref(),
            BlockStructure::Rectangular,
            b.as_ref().transpose(),
            BlockStructure::Rectangular,
            -1.0,
            Par::Seq,
        );
        out.carry.resize_with(u, u, |_, _| 0.0);
        out.carry.copy_from(c.as_ref());
        carried = Some(&g.update);
        let l11_out = &mut out.l11[gi];
        l11_out.resize_with(a, a, |_, _| 0.0);
        l11_out.copy_from(l11.as_ref());
    }
}

/// An `m × m` view of `buf`, grown as needed, laid out as faer lays out a fresh `Mat` of
/// that shape (columns padded to a multiple of eight, starting on 64 bytes), so that the
/// kernels see the input a fresh front gave them.
fn front_view(buf: &mut Vec<f64>, m: usize) -> faer::MatMut<'_, f64> {
    let stride = m.next_multiple_of(8);
    let need = stride * m + 8;
    if buf.len() < need {
        buf.resize(need, 0.0);
    }
    let offset = buf.as_ptr().align_offset(64).min(7);
    faer::MatMut::from_column_major_slice_with_stride_mut(
        &mut buf[offset..offset + stride * m],
        m,
        m,
        stride,
    )
}

impl Factor {
    /// Solves `K x = rhs` in place (unknowns in their own order).
    pub fn solve(&self, sym: &Symbolic, rhs: &mut [f64]) {
        let n = sym.unknown.len();
        let mut x: Vec<f64> = (0..n).map(|p| rhs[sym.unknown[p]]).collect();
        let widest = sym.groups.iter().map(|g| g.update.len()).max().unwrap_or(0);
        let mut xu = Mat::<f64>::zeros(widest, 1);
        for (gi, g) in sym.groups.iter().enumerate() {
            let (l11, l21, u) = (&self.l11[gi], &self.l21[gi], g.update.len());
            let seg = &mut x[g.start..g.start + g.len];
            let mut seg = faer::MatMut::from_column_major_slice_mut(seg, g.len, 1);
            solve_unit_lower_triangular_in_place(l11.as_ref(), seg.as_mut(), Par::Seq);
            let mut xu = xu.as_mut().subrows_mut(0, u);
            matmul(
                xu.as_mut(),
                Accum::Replace,
                l21.as_ref(),
                seg.as_ref(),
                1.0,
                Par::Seq,
            );
            for (j, &p) in g.update.iter().enumerate() {
                x[p] -= xu[(j, 0)];
            }
        }
        for (gi, g) in sym.groups.iter().enumerate() {
            for i in 0..g.len {
                x[g.start + i] /= self.l11[gi][(i, i)];
            }
        }
        for (gi, g) in sym.groups.iter().enumerate().rev() {
            let (l11, l21, u) = (&self.l11[gi], &self.l21[gi], g.update.len());
            let mut xu = xu.as_mut().subrows_mut(0, u);
            for (j, &p) in g.update.iter().enumerate() {
                xu[(j, 0)] = x[p];
            }
            let seg = &mut x[g.start..g.start + g.len];
            let mut seg = faer::MatMut::from_column_major_slice_mut(seg, g.len, 1);
            matmul(
                seg.as_mut(),
                Accum::Add,
                l21.as_ref().transpose(),
                xu.as_ref(),
                -1.0,
                Par::Seq,
            );
            solve_unit_upper_triangular_in_place(l11.as_ref().transpose(), seg.as_mut(), Par::Seq);
        }
        for (p, xp) in x.into_iter().enumerate() {
            rhs[sym.unknown[p]] = xp;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A seeded uniform draw in [-1, 1).
    fn rng(seed: &mut u64) -> f64 {
        *seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((*seed >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }

    /// Dense Gaussian elimination with partial pivoting, the reference.
    fn dense_solve(mut a: Vec<Vec<f64>>, mut b: Vec<f64>) -> Vec<f64> {
        let n = b.len();
        for k in 0..n {
            let p = (k..n)
                .max_by(|&i, &j| a[i][k].abs().total_cmp(&a[j][k].abs()))
                .unwrap_or(k);
            a.swap(k, p);
            b.swap(k, p);
            for i in k + 1..n {
                let f = a[i][k] / a[k][k];
                for j in k..n {
                    a[i][j] -= f * a[k][j];
                }
                b[i] -= f * b[k];
            }
        }
        let mut x = vec![0.0; n];
        for k in (0..n).rev() {
            let s: f64 = (k + 1..n).map(|j| a[k][j] * x[j]).sum();
            x[k] = (b[k] - s) / a[k][k];
        }
        x
    }

    /// A chain of `knots` knots of `nv` variables and `ne` equality rows each, rows reaching
    /// back one knot, and two long variables coupled to every knot (like a duration or a
    /// contact phase): quasi-definite with the positive block diagonally dominant. Returns the
    /// pattern, its values, the pivot signs and the dense matrix; the pattern does not depend
    /// on `seed`.
    fn chain(
        knots: usize,
        nv: usize,
        ne: usize,
        mut seed: u64,
    ) -> (Symbolic, Vec<f64>, Vec<bool>, Vec<Vec<f64>>) {
        let n_var = knots * nv + 2;
        let n = n_var + knots * ne;
        let mut dense = vec![vec![0.0; n]; n];
        let mut pairs = Vec::new();
        let put = |dense: &mut Vec<Vec<f64>>,
                   pairs: &mut Vec<(usize, usize)>,
                   i: usize,
                   j: usize,
                   v: f64| {
            dense[i][j] += v;
            if i != j {
                dense[j][i] += v;
            }
            pairs.push((i, j));
        };
        let mut group = vec![0; n];
        for k in 0..knots {
            for a in 0..nv {
                let i = k * nv + a;
                group[i] = k;
                put(&mut dense, &mut pairs, i, i, 8.0 + rng(&mut seed));
                for b in 0..a {
                    put(&mut dense, &mut pairs, i, k * nv + b, 0.5 * rng(&mut seed));
                }
                if k > 0 {
                    put(
                        &mut dense,
                        &mut pairs,
                        i,
                        (k - 1) * nv + a,
                        0.5 * rng(&mut seed),
                    );
                }
                for l in 0..2 {
                    put(
                        &mut dense,
                        &mut pairs,
                        i,
                        knots * nv + l,
                        0.3 * rng(&mut seed),
                    );
                }
            }
            for e in 0..ne {
                let r = n_var + k * ne + e;
                group[r] = k;
                put(&mut dense, &mut pairs, r, r, -1e-6);
                for a in 0..nv {
                    put(&mut dense, &mut pairs, r, k * nv + a, rng(&mut seed));
                    if k > 0 {
                        put(&mut dense, &mut pairs, r, (k - 1) * nv + a, rng(&mut seed));
                    }
                }
            }
        }
        for l in 0..2 {
            let i = knots * nv + l;
            group[i] = knots;
            put(&mut dense, &mut pairs, i, i, 20.0);
        }
        let sym = Symbolic::new(&group, pairs.iter().copied());
        let mut values = vec![0.0; sym.nnz()];
        for (i, j) in pairs
            .iter()
            .copied()
            .collect::<std::collections::BTreeSet<_>>()
        {
            let k = sym.entry(i, j).expect("every pair is stored");
            values[k] = dense[i][j];
        }
        let positive: Vec<bool> = (0..n).map(|u| u < n_var).collect();
        (sym, values, positive, dense)
    }

    #[test]
    fn a_chain_with_long_unknowns_solves_like_dense_elimination() {
        let (knots, nv, ne) = (5, 4, 2);
        let (sym, values, positive, dense) = chain(knots, nv, ne, 11);
        let mut seed = 12;
        let n = positive.len();
        let f = factor(&sym, &values, &positive, 1e-9, 1e-14);
        assert_eq!(f.regularized, 0);
        let b: Vec<f64> = (0..n).map(|_| rng(&mut seed)).collect();
        let mut x = b.clone();
        f.solve(&sym, &mut x);
        let reference = dense_solve(dense.clone(), b.clone());
        let err = x
            .iter()
            .zip(&reference)
            .map(|(a, r)| (a - r).abs())
            .fold(0.0, f64::max);
        assert!(err < 1e-9, "largest difference {err}");
        let kx = sym.multiply(&values, &x);
        let res = kx
            .iter()
            .zip(&b)
            .map(|(a, r)| (a - r).abs())
            .fold(0.0, f64::max);
        assert!(res < 1e-9, "residual {res}");
        // The fronts stay a knot wide: group, the next knot's coupled unknowns, the long ones.
        assert!(
            sym.largest_front() <= nv + ne + nv + ne + 2,
            "front {}",
            sym.largest_front()
        );
    }

    /// A refactorisation into an earlier factor's buffers gives the same bits as a fresh
    /// factorisation, on fronts of over 100 unknowns, as wide as a TO knot's.
    #[test]
    fn a_refactorisation_matches_a_fresh_factorisation_to_the_bit() {
        let (knots, nv, ne) = (4, 40, 12);
        let (sym, first, positive, _) = chain(knots, nv, ne, 3);
        let (sym_again, second, _, _) = chain(knots, nv, ne, 4);
        assert_eq!(sym.col, sym_again.col);
        assert_eq!(sym.row, sym_again.row);
        assert!(sym.largest_front() >= 100, "front {}", sym.largest_front());
        assert_ne!(first, second);
        let mut reused = factor(&sym, &first, &positive, 1e-9, 1e-14);
        refactor(&mut reused, &sym, &second, &positive, 1e-9, 1e-14);
        let fresh = factor(&sym, &second, &positive, 1e-9, 1e-14);
        let mut seed = 5;
        let b: Vec<f64> = (0..positive.len()).map(|_| rng(&mut seed)).collect();
        let (mut x, mut y) = (b.clone(), b);
        reused.solve(&sym, &mut x);
        fresh.solve(&sym, &mut y);
        let bits = |v: &[f64]| v.iter().map(|a| a.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&x), bits(&y));
        assert_eq!(reused.regularized, fresh.regularized);
        // And it solves the second matrix, not the first.
        let kx = sym.multiply(&second, &x);
        let mut seed = 5;
        let res = kx
            .iter()
            .map(|a| (a - rng(&mut seed)).abs())
            .fold(0.0, f64::max);
        assert!(res < 1e-9, "residual {res}");
    }
}
