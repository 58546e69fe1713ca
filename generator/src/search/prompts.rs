//! The mutation prompt: the planner prompt as the system text, then the parent, its score and
//! feedback, the inspirations and the mutation's instruction as the user turn.

use std::fmt::Write;

use super::tree::{Mutation, Node};

/// What a user turn shows of the tree.
pub struct Context<'a> {
    /// The node being mutated.
    pub parent: &'a Node,
    /// The second parent of a crossover.
    pub other: Option<&'a Node>,
    /// Inspirations, best last.
    pub inspirations: Vec<&'a Node>,
    /// Whether feedback text is shown (off: the paper's "MD w/o TF").
    pub text_feedback: bool,
}

const DIFF: &str = "Improve the parent program with targeted edits. Reply with one or more \
SEARCH/REPLACE blocks, each in this exact form:

<<<<<<< SEARCH
lines copied exactly from the parent program
=======
the lines to put in their place
>>>>>>> REPLACE

Only lines between the EVOLVE-BLOCK-START and EVOLVE-BLOCK-END markers may change. Each \
SEARCH part must match exactly one place: quote enough lines to make it unique. Say in one \
line first what you change and why.";

const FULL: &str = "Write a new version of the program that reaches the goal, free to change \
the plan's structure. Give the plan in one line, then the whole program in one ```python \
block. Keep the lines outside the EVOLVE-BLOCK markers as they are.";

const CROSSOVER: &str = "Combine the ideas of the parent program and the second program below \
into one program that reaches the goal. Give the plan in one line, then the whole program in \
one ```python block. Keep the lines outside the EVOLVE-BLOCK markers as they are.";

fn program_section(s: &mut String, title: &str, n: &Node, feedback: bool) {
    let _ = writeln!(
        s,
        "# {title} (node {}, score {:.3}, band {})\n```python\n{}```",
        n.id,
        n.score,
        n.band.name(),
        n.program
    );
    if feedback && !n.feedback.is_empty() {
        // Bounded here too: a tree from an older build may hold longer feedback.
        let fb = scenes::program::truncated(&n.feedback, super::MAX_FEEDBACK_BYTES);
        let _ = writeln!(s, "Evaluator feedback:\n{fb}");
    }
    s.push('\n');
}

/// The user turn of a proposal.
pub fn user_turn(mutation: Mutation, c: &Context) -> String {
    let mut s = String::new();
    if !c.inspirations.is_empty() {
        let _ = writeln!(
            s,
            "# Other programs from the search, for inspiration (the best last)\n"
        );
        for (i, n) in c.inspirations.iter().enumerate() {
            program_section(
                &mut s,
                &format!("Inspiration {}", i + 1),
                n,
                c.text_feedback,
            );
        }
    }
    program_section(&mut s, "Parent program", c.parent, c.text_feedback);
    if let (Mutation::Crossover, Some(o)) = (mutation, c.other) {
        program_section(&mut s, "Second program", o, c.text_feedback);
    }
    let instruction = match mutation {
        Mutation::Diff => DIFF,
        Mutation::Crossover if c.other.is_some() => CROSSOVER,
        _ => FULL,
    };
    let _ = writeln!(s, "# Your task\n{instruction}");
    s
}

/// The user turn after a reply that gave no usable program.
pub fn retry_turn(error: &str) -> String {
    let error = scenes::program::truncated(error, super::MAX_FEEDBACK_BYTES);
    format!(
        "Your reply could not be used: {error}\nReply again: SEARCH/REPLACE blocks that match the parent program exactly, or the whole program in one ```python block."
    )
}

#[cfg(test)]
mod tests {
    use super::super::tree::tests::node;
    use super::*;

    #[test]
    fn the_turn_shows_parent_inspirations_and_feedback_only_when_asked() {
        let mut p = node(0, 1.5, Some(0));
        p.id = 4;
        p.feedback = "band ik (score 1.50): IK infeasible at mode 5 (of 10)".into();
        let mut a = node(0, 1.2, Some(0));
        a.id = 2;
        a.feedback = "band ik (score 1.20): IK infeasible at mode 3".into();
        let mut b = node(0, 1.9, Some(0));
        b.id = 3;
        let c = Context {
            parent: &p,
            other: None,
            inspirations: vec![&a, &b],
            text_feedback: true,
        };
        let t = user_turn(Mutation::Diff, &c);
        assert!(
            t.contains("# Parent program (node 4, score 1.500, band goal)"),
            "{t}"
        );
        assert!(t.contains("IK infeasible at mode 5") && t.contains("IK infeasible at mode 3"));
        assert!(
            t.find("Inspiration 1 (node 2").unwrap() < t.find("Inspiration 2 (node 3").unwrap()
        );
        assert!(t.contains("<<<<<<< SEARCH"));
        let quiet = user_turn(
            Mutation::Full,
            &Context {
                text_feedback: false,
                ..c
            },
        );
        assert!(
            !quiet.contains("IK infeasible") && quiet.contains("score 1.500"),
            "{quiet}"
        );
        assert!(quiet.contains("whole program in one ```python"));
    }
}
