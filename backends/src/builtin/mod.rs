//! `builtin`: no LLM. The template planner writes the root's program from the scene and the
//! goal; children are structural mutations of their parent driven by its feedback. The
//! replies look like an LLM's (a one-line plan, then a ```python fence), so the search treats
//! them alike. Deterministic under the request's seed.

pub mod mutate;
pub mod planner;

use scenes::{SceneLibrary, TaskId};

use crate::backend::{Backend, BoxFuture, Counters, Error, Event, Stats};
use crate::types::{Purpose, Request, Response, Usage};
use mutate::{Context, Movable, Rng, mutate, same_block};
use planner::{Draft, Planner, Step};
use scenes::geometry::Face;
use scenes::scene::ChannelKind;

/// The builtin backend's model id.
pub const MODEL: &str = "builtin-planner/1";

/// The builtin backend over a scene library.
pub struct Builtin {
    library: SceneLibrary,
    counters: Counters,
}

impl Builtin {
    /// A builtin backend that looks tasks up in `library`.
    pub fn new(library: SceneLibrary) -> Self {
        Builtin {
            library,
            counters: Counters::default(),
        }
    }

    /// The reply text to `r` (what `complete` returns, without the async wrapper).
    pub fn answer(&self, r: &Request) -> Result<String, Error> {
        let id = TaskId::parse(&r.task)
            .map_err(|e| Error::Config(format!("builtin: task {:?}: {e}", r.task)))?;
        let task = self
            .library
            .task(&id)
            .map_err(|e| Error::Config(format!("builtin: {e}")))?;
        let scene = &task.scene;
        let draft = || Planner::new(scene, task.goal()).plan();
        let mut rng = Rng::new(r.seed);
        match &r.purpose {
            Purpose::Judge => Ok("NOVEL".into()),
            Purpose::Other => Err(Error::Unsupported("free-form requests".into())),
            Purpose::Propose {
                mutation,
                parent,
                parent_score,
                parent_feedback,
                other,
            } => {
                // The root, and any parent that does not meet the goal yet (the goal band),
                // get the template plan; full rewrites get it with jittered step counts.
                if parent.trim().is_empty() || *parent_score < 1.0 {
                    return Ok(draft().reply(scene));
                }
                let ctx = context(scene, task.goal());
                let changed = |rng: &mut Rng| {
                    mutate(parent, parent_feedback, &ctx, rng).map_or_else(
                        || draft().reply(scene),
                        |m| format!("Change: {}.\n\n```python\n{}```\n", m.note, m.program),
                    )
                };
                match mutation.as_str() {
                    "full" => {
                        let mut d = draft();
                        jitter(&mut d, &mut rng);
                        // A rewrite that gives the parent back proposes nothing new.
                        if same_block(&d.program(scene), parent) {
                            Ok(changed(&mut rng))
                        } else {
                            Ok(d.reply(scene))
                        }
                    }
                    "crossover" => Ok(crossover(parent, other.as_deref(), &mut rng)),
                    _ => Ok(changed(&mut rng)),
                }
            }
        }
    }
}

/// What the mutations read of `scene` and `goal`: the objects the goal places, the movable
/// ones with their grasp faces and the surface under them, the fixed tops.
fn context(scene: &scenes::Scene, goal: &scenes::Goal) -> Context {
    let goal_objects = goal
        .discrete
        .iter()
        .filter(|g| matches!(scene.channels[g.channel].kind, ChannelKind::Object(_)))
        .map(|g| scene.channels[g.channel].name.clone())
        .collect();
    let movables = (0..scene.objects.len())
        .filter(|&o| scene.objects[o].is_movable())
        .filter_map(|o| {
            let c = scene.object_channel(o)?;
            let ob = &scene.objects[o];
            Some(Movable {
                name: scene.channels[c].name.clone(),
                faces: (ob.env_id(Face::Left)?, ob.env_id(Face::Right)?),
                rests_on: scene
                    .initial_support(o)
                    .and_then(|s| scene.objects[s].env_id(Face::Top)),
            })
        })
        .collect();
    let tops = scene
        .objects
        .iter()
        .filter(|o| !o.is_movable())
        .filter_map(|o| o.env_id(Face::Top))
        .collect();
    Context {
        goal_objects,
        movables,
        tops,
    }
}

/// One step more or less on about a third of the walks.
fn jitter(d: &mut Draft, rng: &mut Rng) {
    for s in &mut d.steps {
        if let Step::Walk(n) = s
            && rng.below(3) == 0
        {
            *n = if rng.below(2) == 0 || *n == 1 {
                *n + 1
            } else {
                *n - 1
            };
        }
    }
    d.summary.push("step counts varied".into());
}

/// Step counts of `other` taken into `parent` where both have a walk at the same place in
/// their evolve blocks (same number of walks), one walk at a time chosen by the seed.
fn crossover(parent: &str, other: Option<&str>, rng: &mut Rng) -> String {
    let walks = |s: &str| -> Vec<(usize, String)> {
        s.lines()
            .enumerate()
            .filter(|(_, l)| l.trim_start().starts_with("walk(plan,"))
            .map(|(i, l)| (i, l.to_string()))
            .collect()
    };
    let mut lines: Vec<String> = parent.lines().map(str::to_string).collect();
    let mut note = "parent kept (no matching walks)".to_string();
    if let Some(o) = other {
        let (a, b) = (walks(parent), walks(o));
        if a.len() == b.len() && !a.is_empty() {
            let mut taken = 0;
            for ((i, _), (_, l)) in a.iter().zip(&b) {
                if rng.below(2) == 0 {
                    lines[*i] = l.clone();
                    taken += 1;
                }
            }
            note = format!("{taken} of {} walk lengths from the other parent", a.len());
        }
    }
    let mut program = lines.join("\n");
    program.push('\n');
    format!("Crossover: {note}.\n\n```python\n{program}```\n")
}

impl Backend for Builtin {
    fn model(&self) -> String {
        MODEL.into()
    }

    fn complete<'a>(&'a self, request: &'a Request) -> BoxFuture<'a, Result<Response, Error>> {
        Box::pin(async move {
            self.counters.count(Event::Call);
            let r = self.answer(request).map(|text| Response {
                text,
                model: MODEL.into(),
                usage: Usage::default(),
                cost_usd: 0.0,
                latency_s: 0.0,
                retries: 0,
            });
            self.counters.completion(&r);
            r
        })
    }

    fn embed<'a>(&'a self, _texts: &'a [String]) -> BoxFuture<'a, Result<Vec<Vec<f32>>, Error>> {
        Box::pin(async { Err(Error::Unsupported("embeddings".into())) })
    }

    fn stats(&self) -> Stats {
        self.counters.snapshot()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use scenes::program::{Limits, evaluate};

    fn request(task: &str, purpose: Purpose, seed: u64) -> Request {
        Request {
            system: String::new(),
            messages: vec![crate::types::Message::user("plan")],
            max_tokens: 4096,
            temperature: 1.0,
            tag: "0".into(),
            task: task.into(),
            purpose,
            seed,
        }
    }

    #[tokio::test]
    async fn root_plans_run_keep_the_rules_and_meet_every_goal() {
        let lib = SceneLibrary::builtin().expect("scenes");
        let b = Builtin::new(lib.clone());
        let mut report = Vec::new();
        for id in lib.default_tasks() {
            let task = lib.task(&id).expect("task");
            let r = b
                .complete(&request(&id.to_string(), Purpose::root(), 7))
                .await
                .expect("reply");
            // The reply is the template plan, fenced as an LLM would.
            let program = Planner::new(&task.scene, task.goal())
                .plan()
                .program(&task.scene);
            assert!(
                r.text.contains(&format!("```python\n{program}```")),
                "{}",
                r.text
            );
            let program = program.as_str();
            let (plan, _) = evaluate(&task.scene, program, &Limits::default())
                .unwrap_or_else(|e| panic!("{id}: {e:?}\n{program}"));
            let broken = scenes::rules::check(&task.scene, &plan);
            assert!(broken.is_empty(), "{id}: {broken:?}\n{program}");
            let last = plan.modes.last().expect("modes");
            let (k, n) = task.goal().progress(last);
            assert_eq!(k, n, "{id}: goal {k}/{n}\n{program}");
            report.push(format!("{id}: {} modes", plan.modes.len()));
        }
        assert_eq!(report.len(), 8, "{report:?}");
        // Deterministic: the same request gives the same reply.
        let id = "parkour_pick_place_2/default/place_box_on_table";
        // A full rewrite of the template plan never hands it back unchanged (a jitter that
        // happens to vary no walk falls back to a structural change).
        let task = lib.task(&TaskId::parse(id).expect("id")).expect("task");
        let template = Planner::new(&task.scene, task.goal())
            .plan()
            .program(&task.scene);
        let mut unchanged_jitters = 0;
        for seed in 0..20 {
            let mut d = Planner::new(&task.scene, task.goal()).plan();
            jitter(&mut d, &mut Rng::new(seed));
            unchanged_jitters += same_block(&d.program(&task.scene), &template) as usize;
            let full = Purpose::Propose {
                mutation: "full".into(),
                parent: template.clone(),
                parent_score: 2.0,
                parent_feedback: "band to (score 2.000): did not converge".into(),
                other: None,
            };
            let r = b.complete(&request(id, full, seed)).await.expect("reply");
            let child = r.text.split("```python\n").nth(1).expect("fence");
            assert!(!same_block(child, &template), "seed {seed}: {}", r.text);
        }
        assert!(unchanged_jitters > 0, "no seed exercised the fallback");
        let a = b
            .complete(&request(id, Purpose::root(), 3))
            .await
            .expect("reply")
            .text;
        assert_eq!(
            a,
            b.complete(&request(id, Purpose::root(), 3))
                .await
                .expect("reply")
                .text
        );
    }

    #[test]
    fn the_mutations_context_names_obstacles_and_their_faces_from_the_scene() {
        let lib = SceneLibrary::builtin().expect("scenes");
        let task = |id: &str| lib.task(&TaskId::parse(id).expect("id")).expect("task");
        let t = task("move_through_clutter/default/reach_exit");
        let ctx = context(&t.scene, t.goal());
        assert!(ctx.goal_objects.is_empty(), "{:?}", ctx.goal_objects);
        let faces: Vec<(&str, (u32, u32), Option<u32>)> = ctx
            .movables
            .iter()
            .map(|m| (m.name.as_str(), m.faces, m.rests_on))
            .collect();
        // Its ids: box_1 15..20, box_2 21..26 (top, left, front, right, back, bottom), the
        // faces the reference plan grasps; both stand on the floor's top (1).
        assert_eq!(
            faces,
            [("box_1", (16, 18), Some(1)), ("box_2", (22, 24), Some(1))]
        );
        // The floor, the exit and the two walls.
        assert_eq!(ctx.tops.len(), 4, "{:?}", ctx.tops);
        // Every child a valid clutter plan gets still runs and keeps the static rules.
        for seed in 0..32 {
            let program = include_str!("../../../tests/fixtures/plans/move_through_clutter.py");
            let m = mutate(program, "band valid", &ctx, &mut Rng::new(seed)).expect("child");
            let (plan, _) = evaluate(&t.scene, &m.program, &Limits::default())
                .unwrap_or_else(|e| panic!("{}: {e:?}\n{}", m.note, m.program));
            let broken = scenes::rules::check(&t.scene, &plan);
            assert!(broken.is_empty(), "{}: {broken:?}\n{}", m.note, m.program);
        }
        let t = task("climb_table_box/default/on_table_with_box");
        assert_eq!(context(&t.scene, t.goal()).goal_objects, ["box"]);
    }
}
