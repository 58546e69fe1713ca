//! Named, seeded scene variations (SCENES.md "Variations").
//!
//! `default` is the file as written, `mirror` mirrors it in y, and `v<N>` (N >= 1) draws a
//! seeded jitter within the scene's ranges. The draw depends only on the scene name and the
//! variation name, through a fixed hash and a fixed generator, so it never changes between
//! runs, machines or versions of a dependency.

use crate::contact::ContactValue;
use crate::geometry::Shape;
use crate::load::validate_geometry;
use crate::scene::{ChannelKind, Scene, Target, support_of};

/// A parsed variation name.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Variation {
    /// The scene as written.
    Default,
    /// The scene mirrored in y.
    Mirror,
    /// Seeded jitter number N.
    Seeded(u64),
}

impl Variation {
    /// Parses `default`, `mirror` or `v<N>`.
    pub fn parse(name: &str) -> Result<Variation, String> {
        match name {
            "default" => Ok(Variation::Default),
            "mirror" => Ok(Variation::Mirror),
            _ => name
                .strip_prefix('v')
                .and_then(|n| n.parse::<u64>().ok())
                .filter(|n| *n >= 1 && !name.starts_with("v0"))
                .map(Variation::Seeded)
                .ok_or_else(|| {
                    format!("'{name}' is not a variation: use default, mirror or v<N> with N >= 1 (e.g. v3)")
                }),
        }
    }

    /// The canonical name.
    pub fn name(&self) -> String {
        match self {
            Variation::Default => "default".into(),
            Variation::Mirror => "mirror".into(),
            Variation::Seeded(n) => format!("v{n}"),
        }
    }
}

/// SplitMix64: a tiny generator whose output is fixed by its definition.
#[derive(Debug, Clone)]
pub struct SplitMix64(u64);

impl SplitMix64 {
    /// A generator seeded with `seed`.
    pub fn new(seed: u64) -> Self {
        SplitMix64(seed)
    }

    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform in [-r, r].
    pub fn sym(&mut self, r: f64) -> f64 {
        (2.0 * self.unit() - 1.0) * r
    }
}

/// FNV-1a, 64 bit: a stable hash for seeds.
pub fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ *b as u64).wrapping_mul(0x0000_0100_0000_01B3)
    })
}

const MAX_DRAWS: usize = 64;

/// Applies a variation to a scene loaded as written.
pub fn apply(base: &Scene, variation: Variation) -> Result<Scene, String> {
    let mut out = match variation {
        Variation::Default => base.clone(),
        Variation::Mirror => mirrored(base),
        Variation::Seeded(_) => {
            let mut rng = SplitMix64::new(fnv1a(
                format!("{}/{}", base.name, variation.name()).as_bytes(),
            ));
            let mut found = None;
            for _ in 0..MAX_DRAWS {
                let s = jittered(base, &mut rng);
                if validate_geometry(&s).is_ok() {
                    found = Some(s);
                    break;
                }
            }
            found.ok_or_else(|| {
                format!(
                    "variation {} of '{}': no jitter within the ranges kept the scene valid in {MAX_DRAWS} draws",
                    variation.name(),
                    base.name
                )
            })?
        }
    };
    out.variation = variation.name();
    out.robot.support = validate_geometry(&out).map_err(|(c, f, m)| {
        format!(
            "variation {} of '{}': {c} {}: {m}",
            variation.name(),
            base.name,
            f.unwrap_or("")
        )
    })?;
    Ok(out)
}

fn mirrored(base: &Scene) -> Scene {
    let mut s = base.clone();
    for o in &mut s.objects {
        o.xyz[1] = -o.xyz[1];
    }
    s.robot.base_xyz[1] = -s.robot.base_xyz[1];
    s.robot.base_yaw = -s.robot.base_yaw;
    for g in &mut s.goals {
        for t in &mut g.targets {
            match t {
                Target::ObjectXyz { xyz, .. } => xyz[1] = -xyz[1],
                Target::BaseXy { xy } => xy[1] = -xy[1],
            }
        }
    }
    s
}

fn jittered(base: &Scene, rng: &mut SplitMix64) -> Scene {
    let r = base.ranges;
    let mirror = r.mirror_y && rng.unit() < 0.5;
    let start = if mirror { mirrored(base) } else { base.clone() };
    let mut s = start.clone();
    let n = s.objects.len();
    // Draw every number in a fixed order, whether or not it is used, so that one
    // range changing does not reshuffle the others.
    for o in &mut s.objects {
        let dx = rng.sym(1.0);
        let dy = rng.sym(1.0);
        let f = [rng.sym(1.0), rng.sym(1.0), rng.sym(1.0)];
        let xy = if o.is_movable() {
            r.movable_xy
        } else {
            r.fixed_xy
        };
        if let Shape::Box { half } = &mut o.shape {
            let bottom = o.xyz[2] - half[2];
            for k in 0..3 {
                half[k] *= 1.0 + f[k] * r.size_rel;
            }
            o.xyz[2] = bottom + half[2];
            o.xyz[0] += dx * xy;
            o.xyz[1] += dy * xy;
        }
    }
    s.robot.base_xyz[0] += rng.sym(r.robot_xy);
    s.robot.base_xyz[1] += rng.sym(r.robot_xy);
    s.robot.base_yaw += rng.sym(r.robot_yaw);

    // Movable objects settle back onto the support they had, keeping their gap;
    // supports first (a few passes cover stacks).
    let supports: Vec<Option<usize>> = (0..n).map(|i| support_of(&start.objects, i)).collect();
    for _ in 0..n {
        for i in 0..n {
            if let (true, Some(j)) = (s.objects[i].is_movable(), supports[i]) {
                let gap = start.objects[i].bottom_z() - start.objects[j].top_z();
                let hz = s.objects[i].shape.half_extents()[2];
                s.objects[i].xyz[2] = s.objects[j].top_z() + gap + hz;
            }
        }
    }
    // The robot keeps its height above its support.
    let sup = start.robot.support;
    s.robot.base_xyz[2] += s.objects[sup].top_z() - start.objects[sup].top_z();

    // Object targets follow the support chain their goal names, down to the first object
    // the goal does not move; base targets stay where they are.
    for g in 0..s.goals.len() {
        let goal = s.goals[g].clone();
        let mut targets = goal.targets.clone();
        for t in &mut targets {
            if let Target::ObjectXyz { object, xyz } = t {
                let mut dz = s.objects[*object].shape.half_extents()[2]
                    - start.objects[*object].shape.half_extents()[2];
                let mut cur = *object;
                let mut root = None;
                for _ in 0..n {
                    let rests_on = goal.discrete.iter().find_map(|gc| {
                        match (s.channels[gc.channel].kind, gc.value) {
                            (ChannelKind::Object(o), ContactValue::Object { env_id, .. })
                                if o == cur =>
                            {
                                s.feature(env_id).map(|f| f.object)
                            }
                            _ => None,
                        }
                    });
                    match rests_on {
                        Some(sup)
                            if goal.discrete.iter().any(|gc| {
                                s.channels[gc.channel].kind == ChannelKind::Object(sup)
                            }) =>
                        {
                            dz += 2.0
                                * (s.objects[sup].shape.half_extents()[2]
                                    - start.objects[sup].shape.half_extents()[2]);
                            cur = sup;
                        }
                        Some(sup) => {
                            root = Some(sup);
                            break;
                        }
                        None => break,
                    }
                }
                if let Some(root) = root {
                    xyz[0] += s.objects[root].xyz[0] - start.objects[root].xyz[0];
                    xyz[1] += s.objects[root].xyz[1] - start.objects[root].xyz[1];
                    dz += s.objects[root].top_z() - start.objects[root].top_z();
                    xyz[2] += dz;
                }
            }
        }
        s.goals[g].targets = targets;
    }
    s
}
