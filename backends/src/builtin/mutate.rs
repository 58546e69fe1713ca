//! Structural mutations of a plan program, driven by the parent's feedback: step counts,
//! hand-assisted step-ups, the face pair of a grasp, and the relocations of movable obstacles
//! (one inserted for an obstacle a body part collides with, one removed, two swapped in
//! order, one set on another support surface). They edit the program's text, so they apply
//! to any parent, builtin-written or not.

use std::fmt::Write;

use scenes::variation::SplitMix64;

/// The builtin's only randomness, seeded by the search (the scenes' SplitMix64).
pub struct Rng(SplitMix64);

impl Rng {
    /// A stream from `seed`.
    pub fn new(seed: u64) -> Self {
        Rng(SplitMix64::new(seed))
    }

    /// Uniform in 0..n (0 when n is 0).
    pub fn below(&mut self, n: usize) -> usize {
        (self.0.next_u64() % n.max(1) as u64) as usize
    }
}

/// The program's lines, with the range of the evolve block (all lines when it has none).
fn block(src: &str) -> (Vec<String>, usize, usize) {
    let lines: Vec<String> = src.lines().map(str::to_string).collect();
    let start = lines
        .iter()
        .position(|l| l.contains("EVOLVE-BLOCK-START"))
        .map_or(0, |i| i + 1);
    let end = lines
        .iter()
        .position(|l| l.contains("EVOLVE-BLOCK-END"))
        .unwrap_or(lines.len());
    (lines, start, end.max(start))
}

/// Whether two programs have the same evolve block, line by line, blank lines and
/// surrounding spaces aside.
pub fn same_block(a: &str, b: &str) -> bool {
    let lines = |src: &str| -> Vec<String> {
        let (l, start, end) = block(src);
        l[start..end]
            .iter()
            .map(|x| x.trim().to_string())
            .filter(|x| !x.is_empty())
            .collect()
    };
    lines(a) == lines(b)
}

/// `n` of a `walk(plan, n)` line.
fn walk_steps(line: &str) -> Option<u32> {
    let t = line.trim();
    let inner = t.strip_prefix("walk(plan,")?.strip_suffix(')')?;
    inner.trim().parse().ok()
}

fn indent(line: &str) -> &str {
    &line[..line.len() - line.trim_start().len()]
}

/// The 1-based line the feedback blames ("... at line 10)"), if it says.
fn blamed_line(feedback: &str) -> Option<usize> {
    let i = feedback.rfind(" at line ")?;
    let digits: String = feedback[i + 9..]
        .chars()
        .take_while(char::is_ascii_digit)
        .collect();
    digits.parse().ok()
}

/// What the mutations know of the task beyond the program's text.
#[derive(Clone, Debug, Default)]
pub struct Context {
    /// Channel names of the objects the goal places: their placements stay.
    pub goal_objects: Vec<String>,
    /// The movable objects.
    pub movables: Vec<Movable>,
    /// Env ids of the top faces of the fixed objects: the surfaces an obstacle may go on.
    pub tops: Vec<u32>,
}

/// A movable object, as a relocation of it is written.
#[derive(Clone, Debug)]
pub struct Movable {
    /// Its channel name.
    pub name: String,
    /// Env ids of its left and right faces (the pair of a two-hand grasp across it).
    pub faces: (u32, u32),
    /// Env id of the top face it rests on in the scene, if any.
    pub rests_on: Option<u32>,
}

/// A relocation of an obstacle in the block: the grasp, the lift, the carry, the place, the
/// release (0-based line indices).
#[derive(Clone, Copy, Debug, PartialEq)]
struct Relocation<'a> {
    /// The obstacle's channel name.
    name: &'a str,
    /// The walk that leads to the grasp, if the line before it is one.
    approach: Option<usize>,
    /// The grasp.
    grasp: usize,
    /// The place: `name=(6, E, 1)`.
    place: usize,
    /// The release after it.
    release: usize,
}

/// The object a `name=()` line lifts.
fn lifted(line: &str) -> Option<&str> {
    line.trim()
        .strip_prefix("append_mode(plan, ")?
        .strip_suffix("=())")
        .filter(|n| !n.contains(['=', ',', ' ']))
}

/// The relocations of obstacles (movable objects the goal does not place) in `lines[start..end]`.
fn relocations<'a>(
    lines: &[String],
    start: usize,
    end: usize,
    ctx: &'a Context,
) -> Vec<Relocation<'a>> {
    let mut out = Vec::new();
    for i in start..end.saturating_sub(1) {
        let l = &lines[i];
        if !(l.contains("left_ee=(") && l.contains("right_ee=(") && !l.contains("left_ee=()")) {
            continue;
        }
        let Some(m) = lifted(&lines[i + 1])
            .and_then(|n| ctx.movables.iter().find(|m| m.name == n))
            .filter(|m| !ctx.goal_objects.contains(&m.name))
        else {
            continue;
        };
        let set = format!("append_mode(plan, {}=(6, ", m.name);
        let Some(place) = (i + 2..end).find(|&j| lines[j].trim().starts_with(&set)) else {
            continue;
        };
        let Some(release) =
            (place + 1..end).find(|&j| lines[j].contains("left_ee=(), right_ee=()"))
        else {
            continue;
        };
        let approach = (i > start && walk_steps(&lines[i - 1]).is_some()).then(|| i - 1);
        out.push(Relocation {
            name: &m.name,
            approach,
            grasp: i,
            place,
            release,
        });
    }
    out
}

/// Merges a walk at `i` into a walk right before it (their steps summed).
fn merge_walks(lines: &mut Vec<String>, i: usize) {
    if i == 0 || i >= lines.len() {
        return;
    }
    if let (Some(a), Some(b)) = (walk_steps(&lines[i - 1]), walk_steps(&lines[i])) {
        let ind = indent(&lines[i - 1]).to_string();
        lines[i - 1] = format!("{ind}walk(plan, {})", a.saturating_add(b));
        lines.remove(i);
    }
}

/// Removes one relocation (the grasp through the release; the walks around it merge).
fn remove_relocation(
    lines: &mut Vec<String>,
    start: usize,
    end: usize,
    ctx: &Context,
    rng: &mut Rng,
) -> Option<String> {
    let rs = relocations(lines, start, end, ctx);
    let r = *rs.get(rng.below(rs.len()))?;
    let note = format!(
        "relocation of {} at lines {}-{} removed",
        r.name,
        r.grasp + 1,
        r.release + 1
    );
    lines.drain(r.grasp..=r.release);
    merge_walks(lines, r.grasp);
    Some(note)
}

/// Swaps two consecutive relocations, each with the walk that leads to it.
fn swap_relocations(
    lines: &mut Vec<String>,
    start: usize,
    end: usize,
    ctx: &Context,
    rng: &mut Rng,
) -> Option<String> {
    let rs = relocations(lines, start, end, ctx);
    if rs.len() < 2 {
        return None;
    }
    let k = rng.below(rs.len() - 1);
    let (a, b) = (rs[k], rs[k + 1]);
    let (a0, b0) = (a.approach.unwrap_or(a.grasp), b.approach.unwrap_or(b.grasp));
    // Only relocations that follow each other directly (nothing between them but walks);
    // an LLM's program may interleave two.
    if b0 <= a.release || (a.release + 1..b0).any(|j| walk_steps(&lines[j]).is_none()) {
        return None;
    }
    let first: Vec<String> = lines[a0..=a.release].to_vec();
    let middle: Vec<String> = lines[a.release + 1..b0].to_vec();
    let second: Vec<String> = lines[b0..=b.release].to_vec();
    let swapped: Vec<String> = second.into_iter().chain(middle).chain(first).collect();
    lines.splice(a0..=b.release, swapped);
    Some(format!("relocations of {} and {} swapped", a.name, b.name))
}

/// Sets one relocated obstacle on another fixed top than the one its place names.
fn other_support(
    lines: &mut [String],
    start: usize,
    end: usize,
    ctx: &Context,
    rng: &mut Rng,
) -> Option<String> {
    let rs = relocations(lines, start, end, ctx);
    let r = *rs.get(rng.below(rs.len()))?;
    let now: u32 = lines[r.place]
        .split("=(6, ")
        .nth(1)?
        .split(',')
        .next()?
        .trim()
        .parse()
        .ok()?;
    let others: Vec<u32> = ctx.tops.iter().copied().filter(|&e| e != now).collect();
    let &e = others.get(rng.below(others.len()))?;
    let ind = indent(&lines[r.place]).to_string();
    lines[r.place] = format!("{ind}append_mode(plan, {}=(6, {e}, 1))", r.name);
    Some(format!(
        "{} set on env_id {e} instead of {now} at line {}",
        r.name,
        r.place + 1
    ))
}

/// For feedback that a body part collides with an obstacle the plan never moves: its
/// relocation (a step to it, the grasp across it, the lift, a step, the place on the surface
/// it stood on, the release) inserted before the walk at `at` that ran into it.
fn insert_relocation(
    lines: &mut Vec<String>,
    at: usize,
    feedback: &str,
    ctx: &Context,
    start: usize,
    end: usize,
) -> Option<String> {
    let moved: Vec<&str> = relocations(lines, start, end, ctx)
        .iter()
        .map(|r| r.name)
        .collect();
    let m = ctx.movables.iter().find(|m| {
        !ctx.goal_objects.contains(&m.name)
            && !moved.contains(&m.name.as_str())
            && [
                format!("collides with {}", m.name),
                format!("collision with {}", m.name),
            ]
            .iter()
            .any(|k| {
                feedback.find(k.as_str()).is_some_and(|i| {
                    // The whole name: box_1 is not box_10.
                    !feedback[i + k.len()..].starts_with(|c: char| c.is_alphanumeric() || c == '_')
                })
            })
    })?;
    let support = m.rests_on?;
    // The blamed line comes from the feedback: inside the block whatever it says.
    let at = at.clamp(start, end);
    let ind = lines.get(at).map_or("", |l| indent(l)).to_string();
    let (l, r) = m.faces;
    let name = &m.name;
    let block = [
        "walk(plan, 1)".to_string(),
        format!("append_mode(plan, left_ee=({l}, 1), right_ee=({r}, 1))"),
        format!("append_mode(plan, {name}=())"),
        "walk(plan, 1)".to_string(),
        format!("append_mode(plan, {name}=(6, {support}, 1))"),
        "append_mode(plan, left_ee=(), right_ee=())".to_string(),
    ];
    for (k, b) in block.into_iter().enumerate() {
        lines.insert(at + k, format!("{ind}{b}"));
    }
    Some(format!(
        "{name}, which the walk at line {} runs into, relocated before it",
        at + 1
    ))
}

/// What a mutation did, for the reply's first line.
pub struct Mutation {
    /// The new program.
    pub program: String,
    /// One line on the change.
    pub note: String,
}

/// One structural change of `parent` that its `feedback` suggests (or a random one when the
/// feedback names nothing to act on).
pub fn mutate(parent: &str, feedback: &str, ctx: &Context, rng: &mut Rng) -> Option<Mutation> {
    let (mut lines, start, end) = block(parent);
    let walks: Vec<usize> = (start..end)
        .filter(|&i| walk_steps(&lines[i]).is_some())
        .collect();
    let blamed = blamed_line(feedback).map(|l| l.saturating_sub(1));
    let f = feedback.to_ascii_lowercase();
    // The walk that brought the robot to the failing mode.
    let before = blamed.and_then(|b| walks.iter().rev().find(|&&w| w <= b).copied());
    // "Over its edge": a palm or sole short of the face it is meant to be on; a palm that
    // cannot lie flat with joints at their limits is the body straining to reach from too
    // far (box_stacking's root: one step more and it is flat).
    // The TO's "reach of left_ee in mode 3, violated by 0.05": a palm short of its place
    // at the knots (the long carry's root stops one step short of the box).
    // The check's "box cannot be set down on table top: 0.6 m away": the carry stopped short
    // of the support.
    let short = f.contains("short")
        || f.contains("cannot be set down")
        || f.contains("reach of")
        || f.contains("cannot reach")
        || f.contains("out of reach")
        || f.contains("over its edge")
        || (f.contains("cannot lie flat") && f.contains("joint limit"));
    // The TO's start row: "the plan's steps fall past its contacts" (the base begins behind
    // the scene's start), the walk carries too far.
    let collides = f.contains("collid") || f.contains("too close") || f.contains("fall past");
    // Running into an obstacle that the plan never moves: move it out of the way first.
    if collides
        && let Some(at) = before.or(blamed)
        && let Some(note) = insert_relocation(&mut lines, at, feedback, ctx, start, end)
    {
        return Some(Mutation {
            program: join(&lines),
            note,
        });
    }
    let mut choice = rng.below(4);
    if short || collides {
        choice = 0;
    }
    // A failure inside a relocation that is neither a reach nor a collision (where it is
    // set down): that relocation is edited.
    let in_relocation = blamed.is_some_and(|b| {
        relocations(&lines, start, end, ctx)
            .iter()
            .any(|r| (r.grasp..=r.release).contains(&b))
    });
    if in_relocation && !short && !collides {
        choice = 2;
    }
    // A contact short with no walk leading to it (PPP2's root grasps where it stands) gets
    // a walk inserted before it (the fallback below), not a change to a later walk.
    let lead = match before {
        None if short && blamed.is_some() => None,
        None => walks.get(rng.below(walks.len())).copied(),
        w => w,
    };
    match (choice, lead) {
        (0, None) if short => None,
        (0 | 1, Some(w)) => {
            let n = walk_steps(&lines[w])?;
            let up = if collides {
                false
            } else if short {
                true
            } else {
                rng.below(2) == 0 || n == 1
            };
            // One step, or two: a whole left-right cycle, which keeps the stance the walk
            // ends in, square or staggered (the under-table grasp is feasible after 2 and 4
            // steps, not after 3). Saturating: the parent may be an LLM's, with any count.
            let by = 1 + rng.below(2) as u32;
            let m = if up {
                n.saturating_add(by)
            } else {
                n.saturating_sub(by)
            };
            let ind = indent(&lines[w]).to_string();
            lines[w] = format!("{ind}walk(plan, {m})");
            let note = format!("walk of {n} steps at line {} now {m}", w + 1);
            if m == 0 {
                lines.remove(w);
            }
            Some(Mutation {
                program: join(&lines),
                note,
            })
        }
        (2, _) => {
            // A plan that relocates obstacles has those edited as often as its step-ups.
            let kind = if relocations(&lines, start, end, ctx).is_empty() {
                0
            } else {
                rng.below(4)
            };
            match kind {
                1 => remove_relocation(&mut lines, start, end, ctx, rng),
                2 => swap_relocations(&mut lines, start, end, ctx, rng),
                3 => other_support(&mut lines, start, end, ctx, rng),
                _ => None,
            }
            .or_else(|| toggle_assist(&mut lines, start, end, rng))
            .map(|note| Mutation {
                program: join(&lines),
                note,
            })
        }
        _ => swap_hands(&mut lines, start, end, rng).map(|note| Mutation {
            program: join(&lines),
            note,
        }),
    }
    .or_else(|| {
        // Nothing of that kind to change: a walk of one or two steps before the blamed line.
        let (mut lines, start, _) = block(parent);
        let at = blamed.unwrap_or(start).clamp(start, lines.len());
        let ind = lines.get(at).map_or("", |l| indent(l)).to_string();
        let n = 1 + rng.below(2);
        lines.insert(at, format!("{ind}walk(plan, {n})"));
        Some(Mutation {
            program: join(&lines),
            note: format!("{n} steps walked before line {}", at + 1),
        })
    })
}

fn join(lines: &[String]) -> String {
    let mut s = String::new();
    for l in lines {
        let _ = writeln!(s, "{l}");
    }
    s
}

/// Adds both palms on the destination around a step-up that has none, or removes them from
/// one that has.
fn toggle_assist(
    lines: &mut Vec<String>,
    start: usize,
    end: usize,
    rng: &mut Rng,
) -> Option<String> {
    // A step-up starts with `right_sole=()` followed by `right_sole=(E, 1)`.
    let ups: Vec<usize> = (start..end.saturating_sub(1))
        .filter(|&i| {
            lines[i].contains("append_mode(plan, right_sole=())")
                && lines[i + 1].contains("append_mode(plan, right_sole=(")
        })
        .collect();
    let &i = ups.get(rng.below(ups.len()))?;
    let target = lines[i + 1]
        .split("right_sole=(")
        .nth(1)?
        .split(')')
        .next()?
        .to_string();
    let ind = indent(&lines[i]).to_string();
    let assisted =
        i > 0 && lines[i - 1].contains("left_ee=(") && lines[i - 1].contains("right_ee=(");
    if assisted {
        lines.remove(i - 1);
        // The release after the left step (right_sole up, right down, left up, left down).
        let after = i - 1 + 4;
        if after < lines.len() && lines[after].contains("left_ee=(), right_ee=()") {
            lines.remove(after);
        }
        Some(format!(
            "palms no longer on the surface for the step-up at line {}",
            i + 1
        ))
    } else {
        lines.insert(
            i,
            format!("{ind}append_mode(plan, left_ee=({target}), right_ee=({target}))"),
        );
        let after = (i + 5).min(lines.len());
        lines.insert(
            after,
            format!("{ind}append_mode(plan, left_ee=(), right_ee=())"),
        );
        Some(format!(
            "both palms on the surface for the step-up at line {}",
            i + 1
        ))
    }
}

/// Swaps the faces of a two-hand grasp (`left_ee=(A, 1), right_ee=(B, 1)` → A and B
/// exchanged): the other side of the object toward each hand.
fn swap_hands(lines: &mut [String], start: usize, end: usize, rng: &mut Rng) -> Option<String> {
    let grasps: Vec<usize> = (start..end)
        .filter(|&i| {
            let l = &lines[i];
            l.contains("left_ee=(") && l.contains("right_ee=(") && !l.contains("left_ee=()")
        })
        .collect();
    let &i = grasps.get(rng.below(grasps.len()))?;
    let l = &lines[i];
    let get =
        |key: &str| -> Option<String> { Some(l.split(key).nth(1)?.split(')').next()?.to_string()) };
    let (a, b) = (get("left_ee=(")?, get("right_ee=(")?);
    if a == b {
        return None;
    }
    let ind = indent(l).to_string();
    lines[i] = format!("{ind}append_mode(plan, left_ee=({b}), right_ee=({a}))");
    Some(format!("hands swapped between the faces at line {}", i + 1))
}

#[cfg(test)]
mod tests {
    use super::*;

    const P: &str = "plan = {ch: list(seq) for ch, seq in get_initial_mode().items()}
# EVOLVE-BLOCK-START
walk(plan, 2)
append_mode(plan, left_ee=(15, 1), right_ee=(17, 1))
append_mode(plan, white_box=())
walk(plan, 1)
append_mode(plan, right_sole=())
append_mode(plan, right_sole=(2, 1))
append_mode(plan, left_sole=())
append_mode(plan, left_sole=(2, 1))
append_mode(plan, white_box=(6, 8, 1))
# EVOLVE-BLOCK-END
return plan
";

    /// The counts the walk at `line` (1-based) takes in the children of `fb` over 16 seeds;
    /// every child must change that walk alone.
    fn walk_counts(fb: &str, line: usize) -> std::collections::BTreeSet<u32> {
        walk_counts_in(P, fb, line)
    }

    /// [`walk_counts`] for the children of `parent`.
    fn walk_counts_in(parent: &str, fb: &str, line: usize) -> std::collections::BTreeSet<u32> {
        (0..16)
            .map(|seed| {
                let m = mutate(parent, fb, &Context::default(), &mut Rng::new(seed)).unwrap();
                let (lines, _, _) = block(&m.program);
                let (old, _, _) = block(parent);
                assert_eq!(lines.len(), old.len(), "{}", m.program);
                for (i, (a, b)) in lines.iter().zip(&old).enumerate() {
                    assert!(
                        i + 1 == line || a == b,
                        "line {} changed: {}",
                        i + 1,
                        m.program
                    );
                }
                assert!(m.note.contains(&format!("line {line}")), "{}", m.note);
                walk_steps(&lines[line - 1]).unwrap()
            })
            .collect()
    }

    #[test]
    fn a_reach_failure_lengthens_the_walk_before_it() {
        let fb = "band ik (score 1.5): IK infeasible at mode 9 (of 11). Mode 9 fails: left_ee cannot reach table top (env_id 8): 0.3 m short (reach). (mode 9 comes from append_mode at line 11)";
        // By one step or by a whole cycle of two.
        assert_eq!(walk_counts(fb, 6), [2, 3].into());
    }

    #[test]
    fn a_palm_short_of_its_place_in_the_to_lengthens_the_walk_before_it() {
        let fb = "band to (score 2.000): The full contact sequence is kinematically feasible (13 modes). The trajectory optimisation did not converge (Infeasible after 90 iterations): reach of left_ee in mode 1, violated by 0.0504. (mode 1 comes from append_mode at line 4)";
        assert_eq!(walk_counts(fb, 3), [3, 4].into());
    }

    #[test]
    fn a_sole_short_at_a_step_lengthens_that_walk_not_an_earlier_one() {
        // move_through_clutter: the builtin's root ends like this in the TO at its one-step
        // carry of box_1 to the wall (line 10 here, after three steps at line 7); the child
        // with that carry three steps long was valid.
        let p = include_str!("../../../tests/fixtures/plans/move_through_clutter.py");
        let fb = "band to (score 2.000): The full contact sequence is kinematically feasible (41 modes). The trajectory optimisation did not converge (Infeasible after 68 iterations): reach of right_sole in mode 10, violated by 0.0031. (mode 10 comes from walk(plan, 1) at line 10, step 1 of 1)";
        assert_eq!(walk_counts_in(p, fb, 10), [2, 3].into());
    }

    #[test]
    fn a_start_the_to_moved_changes_the_first_walk_its_way() {
        // The TO's start row, blaming the first step (mode 1, from the walk at line 3).
        let ahead = "The trajectory optimisation did not converge (Infeasible after 70 iterations): the start in mode 0, violated by 0.3071: the base begins 0.31 m ahead of where the scene puts it, so the plan's steps fall short of its contacts. (mode 1 comes from walk(plan, 2) at line 3)";
        assert_eq!(walk_counts(ahead, 3), [3, 4].into());
        let behind = ahead
            .replace("ahead of", "behind")
            .replace("short of", "past");
        assert_eq!(first_walk_shortened(&behind), [0, 1].into());
    }

    /// The counts the first walk of `P` (2 steps) takes in the children of `fb` over 16 seeds,
    /// 0 when its line went.
    fn first_walk_shortened(fb: &str) -> std::collections::BTreeSet<u32> {
        (0..16)
            .map(|seed| {
                let m = mutate(P, fb, &Context::default(), &mut Rng::new(seed)).unwrap();
                let (lines, start, _) = block(&m.program);
                walk_steps(&lines[start]).unwrap_or_else(|| {
                    // Two steps fewer leaves no walk: the line goes, and only it.
                    assert_eq!(m.program, P.replace("walk(plan, 2)\n", ""));
                    0
                })
            })
            .collect()
    }

    #[test]
    fn a_contact_short_with_no_walk_before_it_gets_one() {
        // PPP2's root: the grasp at line 3, where the robot stands.
        let p = P.replacen("walk(plan, 2)\n", "", 1);
        let fb = "The trajectory optimisation did not converge (Infeasible after 70 iterations): reach of left_ee in mode 1, violated by 0.0899. (mode 1 comes from append_mode at line 3)";
        let counts: std::collections::BTreeSet<String> = (0..16)
            .map(|seed| {
                let m = mutate(&p, fb, &Context::default(), &mut Rng::new(seed)).unwrap();
                let (lines, start, _) = block(&m.program);
                // The new walk leads to the grasp; every other line is the parent's.
                assert!(
                    lines[start + 1].starts_with("append_mode(plan, left_ee=(15, 1)"),
                    "{}",
                    m.program
                );
                assert_eq!(
                    join(&lines[..start]) + &join(&lines[start + 1..]),
                    p,
                    "{}",
                    m.program
                );
                lines[start].clone()
            })
            .collect();
        assert_eq!(
            counts,
            ["walk(plan, 1)".to_string(), "walk(plan, 2)".to_string()].into()
        );
    }

    #[test]
    fn a_collision_shortens_the_walk_before_it() {
        let fb = "Mode 3 fails: pelvis collides with table (0.02 m too close). (mode 3 comes from walk at line 3)";
        assert_eq!(first_walk_shortened(fb), [0, 1].into());
    }

    #[test]
    fn odd_counts_in_a_parent_do_not_break_a_mutation() {
        let fb = "Mode 3 fails: pelvis collides with table. (mode 3 comes from walk at line 3)";
        for n in ["0", "4294967295"] {
            let p = P.replace("walk(plan, 2)", &format!("walk(plan, {n})"));
            for seed in 0..8 {
                assert!(mutate(&p, fb, &Context::default(), &mut Rng::new(seed)).is_some());
                assert!(
                    mutate(&p, "0.5 m short", &Context::default(), &mut Rng::new(seed)).is_some()
                );
            }
        }
    }

    #[test]
    fn relocation_edits_survive_odd_programs_and_feedback() {
        let mut ctx = clutter();
        ctx.movables.push(Movable {
            name: "crate".into(),
            faces: (30, 32),
            rests_on: Some(1),
        });
        // Two grasps interleaved (box_2 taken up before box_1 is released), a place with no
        // release, a blamed line far past the end.
        let odd = "plan = {}
# EVOLVE-BLOCK-START
append_mode(plan, left_ee=(16, 1), right_ee=(18, 1))
append_mode(plan, box_1=())
append_mode(plan, left_ee=(22, 1), right_ee=(24, 1))
append_mode(plan, box_2=())
append_mode(plan, box_1=(6, 3, 1))
append_mode(plan, left_ee=(), right_ee=())
append_mode(plan, box_2=(6, x, 1))
append_mode(plan, left_ee=(), right_ee=())
walk(plan, 2)
append_mode(plan, left_ee=(16, 1), right_ee=(18, 1))
append_mode(plan, box_1=())
append_mode(plan, box_1=(6, 9, 1))
# EVOLVE-BLOCK-END
";
        for fb in [
            "band valid",
            "pelvis collides with box_2. (mode 3 comes from walk at line 4000000000)",
            "pelvis collides with crate. (mode 3 comes from walk at line 4000000000)",
            "box_1 cannot rest there. (mode 2 comes from append_mode at line 7)",
        ] {
            // With no walk before it, the blamed line itself is where an insertion goes.
            for p in [odd.to_string(), odd.replace("walk(plan, 2)\n", "")] {
                for seed in 0..32 {
                    assert!(mutate(&p, fb, &ctx, &mut Rng::new(seed)).is_some(), "{fb}");
                }
            }
        }
    }

    #[test]
    fn assist_and_hand_swaps_edit_the_block_and_seeds_decide() {
        let mut lines: Vec<String> = P.lines().map(str::to_string).collect();
        let note = toggle_assist(&mut lines, 2, 11, &mut Rng::new(0)).unwrap();
        let s = join(&lines);
        assert!(s.contains("append_mode(plan, left_ee=(2, 1), right_ee=(2, 1))\nappend_mode(plan, right_sole=())"), "{s}");
        assert!(
            s.contains(
                "append_mode(plan, left_sole=(2, 1))\nappend_mode(plan, left_ee=(), right_ee=())"
            ),
            "{s} {note}"
        );
        // Toggling again removes both.
        let end = lines.len() - 2;
        toggle_assist(&mut lines, 2, end, &mut Rng::new(0)).unwrap();
        assert_eq!(join(&lines), P);
        let mut lines: Vec<String> = P.lines().map(str::to_string).collect();
        swap_hands(&mut lines, 2, 11, &mut Rng::new(0)).unwrap();
        assert!(join(&lines).contains("left_ee=(17, 1), right_ee=(15, 1)"));
        // Same seed, same child; the feedback-free mutations vary with the seed.
        let a = mutate(P, "band ik", &Context::default(), &mut Rng::new(5))
            .unwrap()
            .program;
        assert_eq!(
            a,
            mutate(P, "band ik", &Context::default(), &mut Rng::new(5))
                .unwrap()
                .program
        );
        let kinds: std::collections::BTreeSet<String> = (0..20)
            .map(|s| {
                mutate(P, "band ik", &Context::default(), &mut Rng::new(s))
                    .unwrap()
                    .program
            })
            .collect();
        assert!(kinds.len() >= 3, "{}", kinds.len());
    }

    /// move_through_clutter's reference plan: box_1 onto the left wall top, box_2 onto the
    /// right one, then out to the exit.
    const CLUTTER: &str = include_str!("../../../tests/fixtures/plans/move_through_clutter.py");

    /// The clutter scene as the mutations see it (env ids as in its scene file).
    fn clutter() -> Context {
        let m = |name: &str, faces| Movable {
            name: name.into(),
            faces,
            rests_on: Some(1),
        };
        Context {
            goal_objects: Vec::new(),
            movables: vec![m("box_1", (16, 18)), m("box_2", (22, 24))],
            tops: vec![1, 2, 3, 9],
        }
    }

    /// The evolve block's lines of `src`, trimmed.
    fn block_lines(src: &str) -> Vec<String> {
        let (l, start, end) = block(src);
        l[start..end].iter().map(|x| x.trim().to_string()).collect()
    }

    #[test]
    fn relocations_are_found_for_obstacles_only() {
        let ctx = clutter();
        let (lines, start, end) = block(CLUTTER);
        let rs = relocations(&lines, start, end, &ctx);
        let names: Vec<&str> = rs.iter().map(|r| r.name).collect();
        assert_eq!(names, ["box_1", "box_2"]);
        assert!(lines[rs[0].place].contains("box_1=(6, 3, 1)"));
        assert!(lines[rs[1].release].contains("left_ee=(), right_ee=()"));
        // An object the goal places is not an obstacle to relocate.
        let goal = Context {
            goal_objects: vec!["box_1".into()],
            ..clutter()
        };
        let names: Vec<&str> = relocations(&lines, start, end, &goal)
            .iter()
            .map(|r| r.name)
            .collect();
        assert_eq!(names, ["box_2"]);
    }

    #[test]
    fn a_relocation_is_removed_and_its_walks_merge() {
        let ctx = clutter();
        // The seed that draws the first relocation.
        let (lines, note) = (0..16)
            .find_map(|seed| {
                let (mut lines, start, end) = block(CLUTTER);
                let note = remove_relocation(&mut lines, start, end, &ctx, &mut Rng::new(seed))?;
                note.contains("box_1").then_some((lines, note))
            })
            .unwrap();
        let child = block_lines(&join(&lines));
        let old = block_lines(CLUTTER);
        assert!(note.contains("box_1"), "{note}");
        assert!(!child.iter().any(|l| l.contains("box_1")), "{child:?}");
        // The three steps to box_1 and the four after its release are one walk of seven;
        // box_2's relocation and the rest are the parent's.
        assert_eq!(child[0], "walk(plan, 7)");
        assert_eq!(child[1..], old[old.len() - (child.len() - 1)..]);
    }

    #[test]
    fn two_relocations_swap_with_the_walks_that_lead_to_them() {
        let ctx = clutter();
        let (mut lines, start, end) = block(CLUTTER);
        let note = swap_relocations(&mut lines, start, end, &ctx, &mut Rng::new(0)).unwrap();
        assert!(note.contains("box_1 and box_2"), "{note}");
        let child = block_lines(&join(&lines));
        let old = block_lines(CLUTTER);
        // box_2's four steps and relocation, then box_1's three steps and relocation.
        assert_eq!(child[..6], old[6..12]);
        assert_eq!(child[6..12], old[..6]);
        assert_eq!(child[12..], old[12..]);
    }

    #[test]
    fn a_relocated_obstacle_goes_on_another_top() {
        let ctx = clutter();
        let mut seen = std::collections::BTreeSet::new();
        for seed in 0..64 {
            let (mut lines, start, end) = block(CLUTTER);
            other_support(&mut lines, start, end, &ctx, &mut Rng::new(seed)).unwrap();
            let changed: Vec<(String, String)> = block_lines(&join(&lines))
                .into_iter()
                .zip(block_lines(CLUTTER))
                .filter(|(a, b)| a != b)
                .collect();
            assert_eq!(changed.len(), 1, "{changed:?}");
            seen.insert(changed[0].0.clone());
        }
        // Never the top it had; every other top, for either box, by the seed.
        assert!(!seen.contains("append_mode(plan, box_1=(6, 3, 1))"));
        assert!(
            seen.contains("append_mode(plan, box_1=(6, 9, 1))"),
            "{seen:?}"
        );
        assert!(
            seen.contains("append_mode(plan, box_2=(6, 3, 1))"),
            "{seen:?}"
        );
        assert!(
            seen.contains("append_mode(plan, box_1=(6, 1, 1))"),
            "{seen:?}"
        );
    }

    #[test]
    fn a_collision_with_an_unmoved_obstacle_relocates_it_before_the_walk() {
        // The clutter plan without box_2's relocation: the five steps on run into it.
        let (mut lines, start, end) = block(CLUTTER);
        let ctx = clutter();
        let r = relocations(&lines, start, end, &ctx)[1];
        lines.drain(r.approach.unwrap()..=r.release);
        let parent = join(&lines);
        let walk = block_lines(&parent)
            .iter()
            .rposition(|l| l == "walk(plan, 5)")
            .unwrap();
        let line = block(&parent).1 + walk + 1;
        let fb = format!(
            "IK infeasible at mode 21 (of 25); mode 0 is the scene's initial state. Mode 21 fails: pelvis collides with box_2 (0.12 m too close). (mode 21 comes from walk(plan, 5) at line {line}, step 1 of 5)"
        );
        let m = mutate(&parent, &fb, &ctx, &mut Rng::new(0)).unwrap();
        assert!(m.note.contains("box_2"), "{}", m.note);
        let child = block_lines(&m.program);
        let at = walk;
        assert_eq!(
            child[at..at + 7],
            [
                "walk(plan, 1)",
                "append_mode(plan, left_ee=(22, 1), right_ee=(24, 1))",
                "append_mode(plan, box_2=())",
                "walk(plan, 1)",
                "append_mode(plan, box_2=(6, 1, 1))",
                "append_mode(plan, left_ee=(), right_ee=())",
                "walk(plan, 5)",
            ]
        );
        // Running into box_1, which the plan does relocate, or into a box_10 it does not
        // know, is a walk too long, as before.
        for other in ["box_1", "box_10"] {
            let fb = fb.replace("box_2", other);
            let m = mutate(&parent, &fb, &ctx, &mut Rng::new(0)).unwrap();
            assert!(m.note.starts_with("walk of 5 steps"), "{other}: {}", m.note);
        }
    }

    #[test]
    fn a_plan_with_relocations_has_them_edited_among_its_random_mutations() {
        let ctx = clutter();
        let notes: Vec<String> = (0..64)
            .map(|seed| {
                mutate(CLUTTER, "band valid", &ctx, &mut Rng::new(seed))
                    .unwrap()
                    .note
            })
            .collect();
        for kind in ["removed", "swapped", "instead of", "palms", "walk of"] {
            assert!(notes.iter().any(|n| n.contains(kind)), "{kind}: {notes:?}");
        }
        // Without relocations the draws are those of before: the same children as with an
        // empty context.
        for seed in 0..16 {
            assert_eq!(
                mutate(P, "band valid", &ctx, &mut Rng::new(seed)).map(|m| m.program),
                mutate(P, "band valid", &Context::default(), &mut Rng::new(seed))
                    .map(|m| m.program)
            );
        }
    }
}
