//! Choosing what to expand (paper appendix A.2): an island uniformly, a parent in it by
//! score and offspring, inspirations, and the mutation type.

use scenes::variation::SplitMix64;

use super::tree::{Mutation, Node, Tree};

/// The parent-sampling constants of DESIGN.md section 8.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Weighting {
    /// λ: sharpness of the sigmoid.
    pub lambda: f64,
    /// ε: floor of the median absolute deviation.
    pub epsilon: f64,
}

impl Default for Weighting {
    fn default() -> Self {
        Weighting {
            lambda: 10.0,
            epsilon: 1e-6,
        }
    }
}

/// Mutation-type probabilities.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MutationMix {
    /// Diff edits.
    pub diff: f64,
    /// Full rewrites.
    pub full: f64,
    /// Crossover.
    pub crossover: f64,
}

impl Default for MutationMix {
    fn default() -> Self {
        MutationMix {
            diff: 0.6,
            full: 0.3,
            crossover: 0.1,
        }
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    match n {
        0 => 0.0,
        _ if n % 2 == 1 => v[n / 2],
        _ => 0.5 * (v[n / 2 - 1] + v[n / 2]),
    }
}

/// A sigmoid that neither overflows nor returns NaN for any finite or infinite input.
fn sigmoid(z: f64) -> f64 {
    if z >= 0.0 {
        1.0 / (1.0 + (-z).exp())
    } else {
        let e = z.exp();
        e / (1.0 + e)
    }
}

/// w_i = sigmoid(λ (F_i − median) / max(MAD, ε)) / (1 + o_i) for `(F_i, o_i)` pairs.
///
/// With MAD = 0 (most scores tie) the sigmoid becomes a step: nodes above the median get
/// weight 1, those at it ½, those below 0, each divided by 1 + o_i; never NaN.
pub fn weights(nodes: &[(f64, u32)], w: Weighting) -> Vec<f64> {
    let scores: Vec<f64> = nodes.iter().map(|n| n.0).collect();
    let alpha = median(scores.clone());
    let mad = median(scores.iter().map(|f| (f - alpha).abs()).collect());
    let m = mad.max(w.epsilon);
    nodes
        .iter()
        .map(|&(f, o)| sigmoid(w.lambda * (f - alpha) / m) / (1.0 + o as f64))
        .collect()
}

/// An index drawn with probability proportional to `w` (uniform when they sum to nothing).
pub fn draw_weighted(w: &[f64], rng: &mut SplitMix64) -> Option<usize> {
    if w.is_empty() {
        return None;
    }
    let total: f64 = w.iter().filter(|x| x.is_finite() && **x > 0.0).sum();
    if !(total > 0.0 && total.is_finite()) {
        return Some((rng.next_u64() % w.len() as u64) as usize);
    }
    let mut u = rng.unit() * total;
    for (i, &x) in w.iter().enumerate() {
        if x.is_finite() && x > 0.0 {
            if u < x {
                return Some(i);
            }
            u -= x;
        }
    }
    // Rounding left u just above the last positive weight.
    w.iter().rposition(|x| x.is_finite() && *x > 0.0)
}

/// The nodes of island `k` a parent may be drawn from: those with a program; score-0 nodes
/// only while the island has nothing better.
pub fn eligible(tree: &Tree, k: usize) -> Vec<&Node> {
    let usable: Vec<&Node> = tree.on_island(k).filter(|n| n.usable()).collect();
    if usable.iter().any(|n| n.score > 0.0) {
        usable.into_iter().filter(|n| n.score > 0.0).collect()
    } else {
        usable
    }
}

/// A parent from island `k` by the weights, excluding `except`.
pub fn parent(
    tree: &Tree,
    k: usize,
    except: Option<usize>,
    w: Weighting,
    rng: &mut SplitMix64,
) -> Option<usize> {
    let pool: Vec<&Node> = eligible(tree, k)
        .into_iter()
        .filter(|n| Some(n.id) != except)
        .collect();
    let ws = weights(
        &pool
            .iter()
            .map(|n| (n.score, n.offspring))
            .collect::<Vec<_>>(),
        w,
    );
    draw_weighted(&ws, rng).map(|i| pool[i].id)
}

/// Inspirations from island `k` for `parent`: up to `top` of the island's best and `random`
/// others, the random ones first and the best last. Roots and programless nodes are left out.
pub fn inspirations(
    tree: &Tree,
    k: usize,
    parent: usize,
    top: usize,
    random: usize,
    rng: &mut SplitMix64,
) -> Vec<usize> {
    let mut pool: Vec<&Node> = tree
        .on_island(k)
        .filter(|n| n.usable() && n.id != parent && n.mutation != Mutation::Root)
        .collect();
    // Best first; ties by id, so the order is fixed.
    pool.sort_by(|a, b| b.score.total_cmp(&a.score).then(a.id.cmp(&b.id)));
    let best: Vec<usize> = pool.iter().take(top).map(|n| n.id).collect();
    let mut rest: Vec<usize> = pool.iter().skip(top).map(|n| n.id).collect();
    let mut out = Vec::new();
    for _ in 0..random.min(rest.len()) {
        let i = (rng.next_u64() % rest.len() as u64) as usize;
        out.push(rest.swap_remove(i));
    }
    out.extend(best.into_iter().rev());
    out
}

/// A mutation type by the mix.
pub fn mutation(mix: MutationMix, rng: &mut SplitMix64) -> Mutation {
    let total = mix.diff + mix.full + mix.crossover;
    let u = rng.unit() * total;
    if u < mix.diff {
        Mutation::Diff
    } else if u < mix.diff + mix.full {
        Mutation::Full
    } else {
        Mutation::Crossover
    }
}

#[cfg(test)]
mod tests {
    use super::super::tree::Migration;
    use super::super::tree::tests::node;
    use super::*;

    const W: Weighting = Weighting {
        lambda: 10.0,
        epsilon: 1e-6,
    };

    #[test]
    fn weights_follow_the_formula() {
        // Scores 0.5, 1.0, 1.5, 2.0, 2.5: median 1.5, MAD 0.5.
        let nodes: Vec<(f64, u32)> = [0.5, 1.0, 1.5, 2.0, 2.5].iter().map(|&f| (f, 0)).collect();
        let w = weights(&nodes, W);
        for (i, &(f, _)) in nodes.iter().enumerate() {
            let want = 1.0 / (1.0 + (-10.0 * (f - 1.5) / 0.5f64).exp());
            assert!((w[i] - want).abs() < 1e-12, "{i}: {} vs {want}", w[i]);
        }
        assert!((w[2] - 0.5).abs() < 1e-12);
        assert!(w[4] > 0.9999 && w[0] < 1e-4);
    }

    #[test]
    fn offspring_divide_the_weight() {
        let nodes = [(1.0, 0), (1.0, 1), (1.0, 3), (2.0, 0), (2.0, 4)];
        let w = weights(&nodes, W);
        // Equal scores, 0, 1, 3 children: w ∝ 1, 1/2, 1/4.
        assert!((w[1] - w[0] / 2.0).abs() < 1e-12 && (w[2] - w[0] / 4.0).abs() < 1e-12);
        assert!((w[4] - w[3] / 5.0).abs() < 1e-12);
    }

    #[test]
    fn a_zero_mad_is_a_well_defined_step() {
        // Four of five tie: MAD = 0, ε takes over.
        let nodes = [(1.0, 0), (1.0, 0), (1.0, 2), (1.0, 0), (1.2, 0)];
        let w = weights(&nodes, W);
        assert!(w.iter().all(|x| x.is_finite() && *x >= 0.0), "{w:?}");
        assert_eq!(w[0], 0.5);
        assert_eq!(w[2], 0.5 / 3.0);
        assert_eq!(w[4], 1.0);
        let below = weights(&[(1.0, 0), (1.0, 0), (0.2, 0)], W);
        assert_eq!(below[2], 0.0);
        // All tied: each weight ½ / (1 + o), so uniform over equally used nodes.
        let tied = weights(&[(0.0, 0); 4], W);
        assert_eq!(tied, vec![0.5; 4]);
        // Infinite and NaN-prone inputs stay finite.
        let wild = weights(&[(f64::MAX, 0), (-f64::MAX, 0), (0.0, 0)], W);
        assert!(wild.iter().all(|x| x.is_finite()), "{wild:?}");
    }

    #[test]
    fn draws_match_the_weights_in_frequency() {
        let w = [0.1, 0.0, 0.6, 0.3];
        let mut rng = SplitMix64::new(5);
        let mut counts = [0usize; 4];
        let n = 200_000;
        for _ in 0..n {
            counts[draw_weighted(&w, &mut rng).unwrap()] += 1;
        }
        assert_eq!(counts[1], 0);
        for i in [0, 2, 3] {
            let f = counts[i] as f64 / n as f64;
            assert!((f - w[i]).abs() < 0.005, "{i}: {f} vs {}", w[i]);
        }
        // Nothing positive: uniform.
        let mut c = [0usize; 3];
        for _ in 0..30_000 {
            c[draw_weighted(&[0.0; 3], &mut rng).unwrap()] += 1;
        }
        assert!(c.iter().all(|&x| (9_000..11_000).contains(&x)), "{c:?}");
    }

    fn island_tree(scores: &[(usize, f64)]) -> Tree {
        let never = Migration {
            interval: 0,
            fraction: 0.0,
        };
        let mut t = Tree::new(2);
        t.insert(node(0, 0.0, None), &never, 0);
        t.insert(node(1, 0.0, None), &never, 0);
        for &(k, f) in scores {
            t.insert(node(k, f, Some(k)), &never, 0);
        }
        t
    }

    #[test]
    fn score_zero_nodes_wait_until_the_island_has_nothing_better() {
        let t = island_tree(&[(0, 0.0), (0, 0.4), (1, 0.0)]);
        let on0: Vec<usize> = eligible(&t, 0).iter().map(|n| n.id).collect();
        assert_eq!(on0, vec![3]);
        let on1: Vec<usize> = eligible(&t, 1).iter().map(|n| n.id).collect();
        assert_eq!(on1, vec![1, 4]);
        // Sampling frequencies follow the weights, offspring included.
        let t = island_tree(&[(0, 1.0), (0, 1.5), (0, 1.5), (0, 2.0)]);
        let mut t = t;
        t.nodes[4].offspring = 1;
        let mut rng = SplitMix64::new(9);
        let mut counts = std::collections::BTreeMap::new();
        let n = 100_000;
        for _ in 0..n {
            *counts
                .entry(parent(&t, 0, None, W, &mut rng).unwrap())
                .or_insert(0usize) += 1;
        }
        let pool = [(1.0, 0), (1.5, 0), (1.5, 1), (2.0, 0)];
        let w = weights(&pool, W);
        let total: f64 = w.iter().sum();
        for (i, id) in [2usize, 3, 4, 5].iter().enumerate() {
            let f = *counts.get(id).unwrap_or(&0) as f64 / n as f64;
            assert!(
                (f - w[i] / total).abs() < 0.01,
                "node {id}: {f} vs {}",
                w[i] / total
            );
        }
    }

    #[test]
    fn inspirations_take_the_best_last_and_skip_the_parent_and_roots() {
        let t = island_tree(&[(0, 0.3), (0, 1.2), (0, 0.9), (1, 1.9), (0, 1.5), (0, 0.1)]);
        let mut rng = SplitMix64::new(3);
        let ins = inspirations(&t, 0, 6, 2, 1, &mut rng);
        assert_eq!(ins.len(), 3);
        // Best of island 0 other than the parent (node 6, 1.5): node 3 (1.2), then node 4 (0.9).
        assert_eq!(&ins[1..], &[4, 3]);
        assert!([2, 7].contains(&ins[0]), "{ins:?}");
    }

    #[test]
    fn mutation_types_follow_the_mix() {
        let mut rng = SplitMix64::new(11);
        let mut c = [0usize; 3];
        let n = 100_000;
        for _ in 0..n {
            match mutation(MutationMix::default(), &mut rng) {
                Mutation::Diff => c[0] += 1,
                Mutation::Full => c[1] += 1,
                _ => c[2] += 1,
            }
        }
        for (i, p) in [0.6, 0.3, 0.1].iter().enumerate() {
            assert!((c[i] as f64 / n as f64 - p).abs() < 0.01, "{c:?}");
        }
    }
}
