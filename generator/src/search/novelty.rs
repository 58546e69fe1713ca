//! Novelty rejection: evolve blocks as vectors, cosine similarity, and the judge's verdict.

use scenes::variation::fnv1a;

/// Length of the built-in text embedding.
pub const DIM: usize = 256;

/// The plan text of a block: comments and blank lines dropped, whitespace collapsed.
pub fn normalize(text: &str) -> String {
    text.lines()
        .map(|l| {
            l.split('#')
                .next()
                .unwrap_or("")
                .split_whitespace()
                .collect::<Vec<_>>()
                .join(" ")
        })
        .filter(|l| !l.is_empty())
        .collect::<Vec<_>>()
        .join("\n")
}

/// The built-in deterministic text embedding: character trigrams of the normalised text
/// (`normalize`), hashed into `DIM` buckets, L2-normalised.
pub fn text_embedding(text: &str) -> Vec<f32> {
    let norm: Vec<char> = normalize(text).chars().collect();
    let mut v = vec![0f32; DIM];
    for w in norm.windows(3) {
        let s: String = w.iter().collect();
        v[(fnv1a(s.as_bytes()) % DIM as u64) as usize] += 1.0;
    }
    let n = v.iter().map(|x| x * x).sum::<f32>().sqrt();
    if n > 0.0 {
        v.iter_mut().for_each(|x| *x /= n);
    }
    v
}

/// Cosine similarity (0 when either is zero or the lengths differ).
pub fn cosine(a: &[f32], b: &[f32]) -> f64 {
    if a.len() != b.len() || a.is_empty() {
        return 0.0;
    }
    let dot: f64 = a.iter().zip(b).map(|(x, y)| *x as f64 * *y as f64).sum();
    let na: f64 = a.iter().map(|x| (*x as f64).powi(2)).sum::<f64>().sqrt();
    let nb: f64 = b.iter().map(|x| (*x as f64).powi(2)).sum::<f64>().sqrt();
    if na == 0.0 || nb == 0.0 {
        0.0
    } else {
        dot / (na * nb)
    }
}

/// The judge's instructions.
pub const JUDGE_SYSTEM: &str = "You judge whether a new humanoid contact-plan program is meaningfully different from an existing one. \
Different means a different contact-mode sequence: other contacts, surfaces, faces, order, step counts or subgoals. \
Renamed variables, comments and reformatting are not different. \
Answer with NOVEL or NOT_NOVEL on the first line, then one sentence of reason.";

/// The judge's question about `candidate` against its most similar existing block.
pub fn judge_prompt(candidate: &str, existing: &str, similarity: f64) -> String {
    format!(
        "Existing program (evolve block):\n```python\n{existing}```\n\nNew program (evolve block), cosine similarity {similarity:.3} to the existing one:\n```python\n{candidate}```\n\nIs the new program NOVEL or NOT_NOVEL?"
    )
}

/// The judge's verdict: `Some(true)` NOVEL, `Some(false)` NOT_NOVEL, `None` when the reply
/// says neither (the candidate is then kept: a judge that cannot answer rejects nothing).
pub fn verdict(reply: &str) -> Option<bool> {
    // The first mention decides ("NOT_NOVEL. A novel plan would ..." is a rejection).
    let up = reply.to_uppercase().replace(['-', ' '], "_");
    let i = up.find("NOVEL")?;
    Some(!up[..i].ends_with("NOT_"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_embedding_sees_plans_not_formatting() {
        let a = "walk(plan, 1)\nappend_mode(plan, left_ee=(15, 1), right_ee=(17, 1))\n";
        let b =
            "walk(plan,   1)  # approach\n\nappend_mode(plan, left_ee=(15, 1), right_ee=(17, 1))\n";
        assert!((cosine(&text_embedding(a), &text_embedding(b)) - 1.0).abs() < 1e-6);
        let c = "walk(plan, 3)\nappend_mode(plan, left_ee=(16, 1), right_ee=(18, 1))\nappend_mode(plan, white_box=())\n";
        let s = cosine(&text_embedding(a), &text_embedding(c));
        assert!(s < 0.95 && s > 0.3, "{s}");
        assert_eq!(text_embedding(a), text_embedding(a));
        assert_eq!(cosine(&text_embedding(""), &text_embedding(a)), 0.0);
    }

    #[test]
    fn verdicts_read_as_judges_write_them() {
        assert_eq!(verdict("NOVEL\nIt grasps other faces."), Some(true));
        assert_eq!(verdict("not novel: same plan"), Some(false));
        assert_eq!(verdict("NOT_NOVEL"), Some(false));
        assert_eq!(verdict("NOT-NOVEL. A NOVEL idea would be..."), Some(false));
        assert_eq!(verdict("NOVEL. It is not NOT_NOVEL"), Some(true));
        assert_eq!(verdict("I cannot tell."), None);
    }
}
