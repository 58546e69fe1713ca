//! The template planner: reads a scene and its goal and writes a plan program in the
//! prompt's Python syntax, the way the paper's LLM is asked to think (final subgoals,
//! obstacles on the way, then the plan).
//!
//! It keeps a coarse picture of the world as the plan goes (base xy, the surface under the
//! soles, where each object is, what the hands hold) and emits, per subgoal, the walks and
//! modes of the prompt's transition patterns: approach, two-hand grasp on the pair of faces
//! across the approach, lift, carry, step-ups (hand-assisted when the hands are free and the
//! step is high), intermediate surfaces for placements out of reach, stools for grasps out of
//! reach, relocation of movable obstacles, place, release.

use scenes::geometry::Face;
use scenes::scene::{ChannelKind, LEFT_EE, LEFT_SOLE, RIGHT_EE, RIGHT_SOLE, Target};
use scenes::{ContactValue, Goal, Scene};

/// Length of one step of the planner's walks, m. Shorter than the prompt's 0.4 m: the
/// reference plans the TO meets stride about 0.3 m (the long carry: two steps to the box,
/// ten over 3 m), and the builtin long carry at 0.4 m (one and eight steps) ends 1.1 cm
/// short of the table in the TO.
pub const STEP: f64 = 0.3;
/// Horizontal distance from the base to a grasp or placement target, m.
const STANDOFF: f64 = 0.36;
/// Largest step up or down, m.
const STEP_MAX: f64 = 0.8;
/// Steps higher than this get a hand on the destination when the hands are free, m.
const ASSIST_ABOVE: f64 = 0.4;
/// Highest placement above the soles, m (the G1 sets a box on a 1.05 m platform from a
/// 0.6 m table in the parkour_pick_place_1 reference plan).
const PLACE_UP: f64 = 1.1;
/// Highest grasp above the soles, m (G1 arms raised).
const GRASP_UP: f64 = 1.45;
/// Half-width of the corridor a walk sweeps (half the body plus a margin), m.
const CORRIDOR: f64 = 0.3;

/// One line of the evolve block.
#[derive(Clone, Debug, PartialEq)]
pub enum Step {
    /// `walk(plan, n)`.
    Walk(u32),
    /// `append_mode(plan, ...)`: channel updates.
    Mode(Vec<(usize, ContactValue)>),
}

/// A plan program: its one-line summary and its steps.
#[derive(Clone, Debug, PartialEq)]
pub struct Draft {
    /// The plan in one line ("walk to box, two-EE grasp, ...").
    pub summary: Vec<String>,
    /// The evolve block.
    pub steps: Vec<Step>,
}

/// The world as the plan has left it.
#[derive(Clone, Debug)]
struct World {
    base: [f64; 2],
    /// Object the soles stand on.
    support: usize,
    /// Object centres.
    pos: Vec<[f64; 3]>,
    /// Object in the hands.
    holding: Option<usize>,
    /// What each object rests on.
    on: Vec<Option<usize>>,
    /// Objects the plan has set where the goal wants them (never moved again).
    done: Vec<bool>,
}

fn value_text(v: &ContactValue) -> String {
    match *v {
        ContactValue::Free => "()".into(),
        ContactValue::Env { env_id } => format!("({env_id}, 1)"),
        ContactValue::Object { self_id, env_id } => format!("({self_id}, {env_id}, 1)"),
    }
}

impl Draft {
    /// The whole program: the module body the prompt asks for.
    pub fn program(&self, scene: &Scene) -> String {
        let mut s = String::from(
            "plan = {ch: list(seq) for ch, seq in get_initial_mode().items()}\n# EVOLVE-BLOCK-START\n",
        );
        for st in &self.steps {
            match st {
                Step::Walk(n) => s.push_str(&format!("walk(plan, {n})\n")),
                Step::Mode(u) => {
                    let args: Vec<String> = u
                        .iter()
                        .map(|(c, v)| format!("{}={}", scene.channels[*c].name, value_text(v)))
                        .collect();
                    s.push_str(&format!("append_mode(plan, {})\n", args.join(", ")));
                }
            }
        }
        s.push_str("# EVOLVE-BLOCK-END\nreturn plan\n");
        s
    }

    /// The reply an LLM would give: the plan in one line, then the program in a fence.
    pub fn reply(&self, scene: &Scene) -> String {
        format!(
            "Plan: {}\n\n```python\n{}```\n",
            self.summary.join(", "),
            self.program(scene)
        )
    }
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

/// Distance from point `p` to the segment `a`–`b`.
fn point_segment(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let l2 = dx * dx + dy * dy;
    let t = if l2 < 1e-12 {
        0.0
    } else {
        (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / l2).clamp(0.0, 1.0)
    };
    dist(p, [a[0] + t * dx, a[1] + t * dy])
}

/// Writes plans for one scene and goal.
pub struct Planner<'a> {
    scene: &'a Scene,
    goal: &'a Goal,
    w: World,
    out: Draft,
    /// Nesting of `clear_path`.
    clearing: u32,
}

impl<'a> Planner<'a> {
    /// A planner at the scene's start.
    pub fn new(scene: &'a Scene, goal: &'a Goal) -> Self {
        let b = scene.robot.base_xyz;
        Planner {
            scene,
            goal,
            w: World {
                base: [b[0], b[1]],
                support: scene.robot.support,
                pos: scene.objects.iter().map(|o| o.xyz).collect(),
                holding: None,
                on: (0..scene.objects.len())
                    .map(|o| scene.initial_support(o))
                    .collect(),
                done: vec![false; scene.objects.len()],
            },
            out: Draft {
                summary: Vec::new(),
                steps: Vec::new(),
            },
            clearing: 0,
        }
    }

    fn top(&self, o: usize) -> f64 {
        let ob = &self.scene.objects[o];
        ob.top_z() + (self.w.pos[o][2] - ob.xyz[2])
    }

    /// The point of `o`'s top (where the plan has put `o`) nearest `p`, `inset` inside its
    /// edges.
    fn nearest_on_top(&self, o: usize, p: [f64; 2], inset: f64) -> [f64; 2] {
        let (c, h) = (self.w.pos[o], self.half(o));
        let clamp = |x: f64, c: f64, h: f64| {
            let h = (h - inset).max(0.0);
            x.clamp(c - h, c + h)
        };
        [clamp(p[0], c[0], h[0]), clamp(p[1], c[1], h[1])]
    }

    fn half(&self, o: usize) -> [f64; 3] {
        self.scene.objects[o].shape.half_extents()
    }

    fn env(&self, o: usize, face: Face) -> Option<u32> {
        self.scene.objects[o].env_id(face)
    }

    fn mode(&mut self, updates: Vec<(usize, ContactValue)>) {
        self.out.steps.push(Step::Mode(updates));
    }

    /// `walk(plan, n)`, merged into a walk just before it (one straight walk either way).
    fn walk(&mut self, n: u32) {
        match self.out.steps.last_mut() {
            Some(Step::Walk(m)) => *m += n,
            _ => self.out.steps.push(Step::Walk(n)),
        }
    }

    /// Walks until the base is `standoff` from `target` (or does nothing when it is already
    /// that near), clearing movable obstacles on the way first.
    fn approach(&mut self, target: [f64; 2], standoff: f64, what: &str) {
        let d = dist(self.w.base, target);
        let travel = d - standoff;
        if travel <= 0.1 {
            return;
        }
        if self.w.holding.is_none() {
            self.clear_path(target);
        }
        let d = dist(self.w.base, target);
        let travel = d - standoff;
        if travel <= 0.1 {
            return;
        }
        let n = (travel / STEP).round().max(1.0) as u32;
        self.walk(n);
        let k = travel / d;
        self.w.base = [
            self.w.base[0] + k * (target[0] - self.w.base[0]),
            self.w.base[1] + k * (target[1] - self.w.base[1]),
        ];
        self.out.summary.push(format!("walk {n} to {what}"));
    }

    /// Movable objects resting on the surface underfoot whose footprint comes within the
    /// corridor of the straight walk to `target`, nearest first.
    fn obstacles(&self, target: [f64; 2]) -> Vec<usize> {
        let mut hits: Vec<(f64, usize)> = (0..self.scene.objects.len())
            .filter(|&o| {
                self.scene.objects[o].is_movable()
                    && Some(o) != self.w.holding
                    && !self.w.done[o]
                    && !self.w.on.contains(&Some(o))
            })
            .filter(|&o| {
                let p = [self.w.pos[o][0], self.w.pos[o][1]];
                let h = self.half(o);
                let r = h[0].max(h[1]);
                // Resting at the level of the soles (not on a table beside the path).
                let low = (self.w.pos[o][2] - h[2] - self.top(self.w.support)).abs() < 0.1;
                low && dist(p, target) > r + 0.05
                    && point_segment(p, self.w.base, target) < r + CORRIDOR
            })
            .map(|o| (dist(self.w.base, [self.w.pos[o][0], self.w.pos[o][1]]), o))
            .collect();
        hits.sort_by(|a, b| a.0.total_cmp(&b.0));
        hits.into_iter().map(|(_, o)| o).collect()
    }

    /// Moves the movable obstacles of the walk to `target` out of its corridor: onto a fixed
    /// top within placing height off the path, else aside on the surface underfoot.
    fn clear_path(&mut self, target: [f64; 2]) {
        // Clearing the way to an obstacle may meet another one; a few levels are plenty, and
        // the bound keeps a crowded scene from recursing without end.
        if self.clearing >= 3 {
            return;
        }
        self.clearing += 1;
        self.clear_path_inner(target);
        self.clearing -= 1;
    }

    fn clear_path_inner(&mut self, target: [f64; 2]) {
        for _ in 0..4 {
            let Some(o) = self.obstacles(target).first().copied() else {
                return;
            };
            let (from, to) = (self.w.base, target);
            let here = self.top(self.w.support);
            let side_ok = |s: &usize| {
                let ob = &self.scene.objects[*s];
                let c = [self.w.pos[*s][0], self.w.pos[*s][1]];
                let h = self.half(*s);
                !ob.is_movable()
                    && *s != self.w.support
                    && ob.env_id(Face::Top).is_some()
                    && self.top(*s) - here > 0.15
                    && self.top(*s) - here < PLACE_UP
                    && point_segment(c, from, to) > CORRIDOR + h[0].min(h[1])
            };
            let box_at = [self.w.pos[o][0], self.w.pos[o][1]];
            let shelf = (0..self.scene.objects.len())
                .filter(side_ok)
                .min_by(|a, b| {
                    let da = dist(box_at, self.nearest_on_top(*a, box_at, 0.0));
                    let db = dist(box_at, self.nearest_on_top(*b, box_at, 0.0));
                    da.total_cmp(&db)
                });
            self.fetch(o);
            match shelf {
                Some(sh) => self.deliver(o, sh, None),
                None => {
                    // Aside on the surface underfoot, 0.8 m off the line of the walk.
                    let (dx, dy) = (to[0] - from[0], to[1] - from[1]);
                    let l = (dx * dx + dy * dy).sqrt().max(1e-9);
                    let aside = [self.w.base[0] - 0.8 * dy / l, self.w.base[1] + 0.8 * dx / l];
                    let floor = self.w.support;
                    self.deliver(o, floor, Some(aside));
                }
            }
        }
    }

    /// Walk to `o`, grasp it on the pair of faces across the approach, lift it.
    fn fetch(&mut self, o: usize) {
        let at = [self.w.pos[o][0], self.w.pos[o][1]];
        let name = self.scene.objects[o].name.clone();
        self.approach(at, STANDOFF, &name);
        let (lf, rf) = self.face_pair(o);
        let (Some(l), Some(r)) = (self.env(o, lf), self.env(o, rf)) else {
            return;
        };
        self.mode(vec![
            (LEFT_EE, ContactValue::Env { env_id: l }),
            (RIGHT_EE, ContactValue::Env { env_id: r }),
        ]);
        if let Some(c) = self.scene.object_channel(o) {
            self.mode(vec![(c, ContactValue::Free)]);
        }
        self.w.holding = Some(o);
        self.w.on[o] = None;
        self.out
            .summary
            .push(format!("two-EE grasp and lift {name}"));
    }

    /// The (left hand, right hand) faces of `o` across the direction from the base to it.
    fn face_pair(&self, o: usize) -> (Face, Face) {
        let (dx, dy) = (
            self.w.pos[o][0] - self.w.base[0],
            self.w.pos[o][1] - self.w.base[1],
        );
        if dx.abs() >= dy.abs() {
            // Facing ±x: the hands on the ±y faces (left is +y when facing +x).
            if dx >= 0.0 {
                (Face::Left, Face::Right)
            } else {
                (Face::Right, Face::Left)
            }
        } else if dy >= 0.0 {
            // Facing +y: left is -x (the front face).
            (Face::Front, Face::Back)
        } else {
            (Face::Back, Face::Front)
        }
    }

    /// Step onto the top of `s`, with both palms on it first when the hands are free and the
    /// step is high.
    fn step_onto(&mut self, s: usize) {
        let Some(top_env) = self.env(s, Face::Top) else {
            return;
        };
        let edge = self.nearest_on_top(s, self.w.base, 0.0);
        let name = self.scene.objects[s].name.clone();
        self.approach(edge, 0.3, &name);
        // walk(plan, 1) steps the right foot alone and leaves the left where it stood: a
        // step-up from there splits the stance across the edge (PPP2's plan stepping only the
        // right foot ended the TO with the left sole pulled 0.11 m off; with both feet
        // stepped to table_short it converges), so the last walk steps both.
        if let Some(Step::Walk(n @ 1)) = self.out.steps.last_mut() {
            *n = 2;
            if let Some(line) = self
                .out
                .summary
                .last_mut()
                .filter(|l| l.starts_with("walk 1 "))
            {
                *line = line.replacen("walk 1 ", "walk 2 ", 1);
            }
        }
        let rise = self.top(s) - self.top(self.w.support);
        let assist = self.w.holding.is_none() && rise > ASSIST_ABOVE;
        let on = ContactValue::Env { env_id: top_env };
        if assist {
            self.mode(vec![(LEFT_EE, on), (RIGHT_EE, on)]);
        }
        for c in [RIGHT_SOLE, LEFT_SOLE] {
            self.mode(vec![(c, ContactValue::Free)]);
            self.mode(vec![(c, on)]);
        }
        if assist {
            self.mode(vec![
                (LEFT_EE, ContactValue::Free),
                (RIGHT_EE, ContactValue::Free),
            ]);
        }
        self.w.base = self.nearest_on_top(s, self.w.base, 0.2);
        self.w.support = s;
        self.out.summary.push(format!(
            "step {} onto {name}{}",
            if rise >= 0.0 { "up" } else { "down" },
            if assist { " with both palms on it" } else { "" }
        ));
    }

    /// A fixed surface to stand on from which `reach` (height above the soles) suffices for
    /// a point at height `z` near `at`: reachable by one step from here, nearest to `at`.
    fn intermediate(&self, at: [f64; 2], z: f64, reach: f64) -> Option<usize> {
        let here = self.top(self.w.support);
        (0..self.scene.objects.len())
            .filter(|&s| {
                let ob = &self.scene.objects[s];
                s != self.w.support
                    && !ob.is_movable()
                    && ob.env_id(Face::Top).is_some()
                    && (self.top(s) - here).abs() <= STEP_MAX
                    && z - self.top(s) <= reach
                    && self.top(s) < z
                    && dist(at, self.nearest_on_top(s, at, 0.0)) < 0.8
            })
            .min_by(|a, b| {
                let da = dist(at, self.nearest_on_top(*a, at, 0.0));
                let db = dist(at, self.nearest_on_top(*b, at, 0.0));
                da.total_cmp(&db)
            })
    }

    /// A fixed box low over the held `o` (a table top over a box under it): how far `o` must
    /// move back toward the base to come out from under it, m.
    fn under(&self, o: usize) -> Option<f64> {
        let (p, h) = (self.w.pos[o], self.half(o));
        let top = p[2] + h[2];
        (0..self.scene.objects.len())
            .filter(|&f| {
                let ob = &self.scene.objects[f];
                let fh = self.half(f);
                !ob.is_movable()
                    && fh[2] > 0.0
                    && ob.bottom_z() > top - 0.05
                    && ob.bottom_z() < top + 0.6
                    && (p[0] - ob.xyz[0]).abs() < fh[0] + h[0]
                    && (p[1] - ob.xyz[1]).abs() < fh[1] + h[1]
            })
            .map(|f| {
                // Along the line from the object back to the base, to the far side of f's
                // footprint edge plus the object's half size.
                let (c, fh) = (self.scene.objects[f].xyz, self.half(f));
                let (dx, dy) = (self.w.base[0] - p[0], self.w.base[1] - p[1]);
                let l = (dx * dx + dy * dy).sqrt().max(1e-9);
                let (ux, uy) = (dx / l, dy / l);
                let tx = if ux.abs() > 1e-9 {
                    ((c[0] + fh[0] * ux.signum() - p[0]) / ux).max(0.0)
                } else {
                    f64::INFINITY
                };
                let ty = if uy.abs() > 1e-9 {
                    ((c[1] + fh[1] * uy.signum() - p[1]) / uy).max(0.0)
                } else {
                    f64::INFINITY
                };
                tx.min(ty) + h[0].max(h[1]) + 0.1
            })
            .fold(None, |a: Option<f64>, d| Some(a.map_or(d, |x| x.max(d))))
    }

    /// Carry the held `o` onto the top of `s` (toward `aim` when given), release it.
    fn deliver(&mut self, o: usize, s: usize, aim: Option<[f64; 2]>) {
        let Some(top_env) = self.env(s, Face::Top) else {
            return;
        };
        if let Some(back) = self.under(o) {
            // Out from under the overhang first, walking backwards with it.
            let n = (back / STEP).ceil().max(1.0) as u32;
            let (dx, dy) = (
                self.w.base[0] - self.w.pos[o][0],
                self.w.base[1] - self.w.pos[o][1],
            );
            let l = (dx * dx + dy * dy).sqrt().max(1e-9);
            let moved = n as f64 * STEP;
            self.w.base = [
                self.w.base[0] + moved * dx / l,
                self.w.base[1] + moved * dy / l,
            ];
            self.w.pos[o][0] += moved * dx / l;
            self.w.pos[o][1] += moved * dy / l;
            self.walk(n);
            let name = self.scene.objects[o].name.clone();
            self.out
                .summary
                .push(format!("walk {n} back pulling {name} out"));
        }
        let h = self.half(o);
        let toward = aim.unwrap_or(self.w.base);
        let spot = self.nearest_on_top(s, toward, h[0].max(h[1]) + 0.02);
        let rise = self.top(s) - self.top(self.w.support);
        if rise > PLACE_UP
            && let Some(i) = self.intermediate(spot, self.top(s), PLACE_UP)
        {
            self.step_onto(i);
        }
        let name = self.scene.objects[s].name.clone();
        self.approach(spot, STANDOFF + h[0].max(h[1]) * 0.5, &name);
        let bottom = self.scene.objects[o].self_id(Face::Bottom).unwrap_or(1);
        if let Some(c) = self.scene.object_channel(o) {
            self.mode(vec![(
                c,
                ContactValue::Object {
                    self_id: bottom,
                    env_id: top_env,
                },
            )]);
        }
        self.mode(vec![
            (LEFT_EE, ContactValue::Free),
            (RIGHT_EE, ContactValue::Free),
        ]);
        self.w.pos[o] = [
            spot[0],
            spot[1],
            self.top(s) + h[2] + scenes::scene::REST_GAP,
        ];
        self.w.holding = None;
        self.w.on[o] = Some(s);
        self.out.summary.push(format!(
            "place {} on {name}, release",
            self.scene.objects[o].name
        ));
    }

    /// The goal's placements as (object, support object), supports first.
    fn placements(&self) -> Vec<(usize, usize, Option<[f64; 2]>)> {
        let mut v: Vec<(usize, usize, Option<[f64; 2]>)> = Vec::new();
        for g in &self.goal.discrete {
            let (ChannelKind::Object(o), ContactValue::Object { env_id, .. }) =
                (self.scene.channels[g.channel].kind, g.value)
            else {
                continue;
            };
            let Some(f) = self.scene.feature(env_id) else {
                continue;
            };
            let aim = self.goal.targets.iter().find_map(|t| match t {
                Target::ObjectXyz { object, xyz } if *object == o => Some([xyz[0], xyz[1]]),
                _ => None,
            });
            v.push((o, f.object, aim));
        }
        // An object that others are placed on goes first (box_stacking).
        let supports: Vec<usize> = v.iter().map(|&(_, s, _)| s).collect();
        v.sort_by_key(|&(o, _, _)| !supports.contains(&o));
        v
    }

    /// The plan for the goal.
    pub fn plan(mut self) -> Draft {
        let scene = self.scene;
        // 1. Placements.
        for (o, s, aim) in self.placements() {
            let at_goal = scene.initial_support(o) == Some(s);
            if at_goal {
                continue;
            }
            self.fetch(o);
            self.deliver(o, s, aim);
            self.w.done[o] = true;
        }
        // 2. Hands on an object (a grasp the goal asks for), climbing to it when out of reach.
        let ee = |c: usize| {
            self.goal
                .discrete
                .iter()
                .find(|g| g.channel == c)
                .and_then(|g| g.value.env_id())
        };
        if let (Some(l), Some(r)) = (ee(LEFT_EE), ee(RIGHT_EE))
            && let Some(fl) = scene.feature(l)
        {
            let t = fl.object;
            let at = [self.w.pos[t][0], self.w.pos[t][1]];
            let z = self.w.pos[t][2];
            if z - self.top(self.w.support) > GRASP_UP {
                self.climb_toward(at, z);
            }
            let name = scene.objects[t].name.clone();
            self.approach(at, STANDOFF, &name);
            self.mode(vec![
                (LEFT_EE, ContactValue::Env { env_id: l }),
                (RIGHT_EE, ContactValue::Env { env_id: r }),
            ]);
            let mut summary = format!("two-EE grasp {name}");
            if let Some(c) = self.scene.object_channel(t)
                && self
                    .goal
                    .discrete
                    .iter()
                    .any(|g| g.channel == c && g.value.is_free())
            {
                self.mode(vec![(c, ContactValue::Free)]);
                summary.push_str(", lift it");
            }
            self.out.summary.push(summary);
        }
        // 3. Soles on a surface.
        let sole = |c: usize| {
            self.goal
                .discrete
                .iter()
                .find(|g| g.channel == c)
                .and_then(|g| g.value.env_id())
        };
        if let Some(e) = sole(LEFT_SOLE).or(sole(RIGHT_SOLE))
            && let Some(f) = scene.feature(e)
            && f.object != self.w.support
        {
            self.step_onto(f.object);
        }
        self.out
    }

    /// Gets high enough to reach height `z` at `at`: onto the fixed surface nearest below
    /// it, and onto a movable object set down on that surface toward `at` when the surface
    /// alone is not high enough.
    fn climb_toward(&mut self, at: [f64; 2], z: f64) {
        let here = self.top(self.w.support);
        let surface = (0..self.scene.objects.len())
            .filter(|&s| {
                let ob = &self.scene.objects[s];
                !ob.is_movable()
                    && s != self.w.support
                    && ob.env_id(Face::Top).is_some()
                    && self.top(s) - here <= STEP_MAX
                    && self.top(s) < z - 0.2
            })
            .min_by(|a, b| {
                let da = dist(at, self.nearest_on_top(*a, at, 0.0));
                let db = dist(at, self.nearest_on_top(*b, at, 0.0));
                da.total_cmp(&db)
            });
        let Some(s) = surface else { return };
        if z - self.top(s) > GRASP_UP {
            // A stool: the movable object that, set on `s`, lifts the soles the least high
            // enough.
            let need = z - self.top(s) - GRASP_UP;
            let stool = (0..self.scene.objects.len())
                .filter(|&m| {
                    self.scene.objects[m].is_movable()
                        && self.env(m, Face::Top).is_some()
                        && 2.0 * self.half(m)[2] >= need
                        && 2.0 * self.half(m)[2] <= STEP_MAX
                        && dist([self.w.pos[m][0], self.w.pos[m][1]], at) > 0.3
                })
                .min_by(|a, b| self.half(*a)[2].total_cmp(&self.half(*b)[2]));
            if let Some(m) = stool {
                self.fetch(m);
                self.deliver(m, s, Some(at));
                self.step_onto(s);
                self.step_onto(m);
                return;
            }
        }
        self.step_onto(s);
    }
}
