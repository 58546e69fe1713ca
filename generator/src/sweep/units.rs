//! The sweep's units — one search per (task, variation, seed) — in a fixed order, and their
//! deterministic partition into shards.

use scenes::{SceneLibrary, TaskId};

use super::config::{Config, CountOr};

/// One search of the sweep.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Unit {
    /// Index in the whole sweep (all shards).
    pub index: u64,
    /// The task.
    pub task: TaskId,
    /// The search's seed.
    pub seed: u64,
}

/// `text` matches the glob `pattern` (`*` any run of characters, `?` one).
pub fn glob(pattern: &str, text: &str) -> bool {
    let (p, t): (Vec<char>, Vec<char>) = (pattern.chars().collect(), text.chars().collect());
    // Iterative matcher with one backtrack point: linear in practice, never exponential.
    let (mut i, mut j, mut star, mut mark) = (0, 0, None, 0);
    while j < t.len() {
        if i < p.len() && (p[i] == '?' || p[i] == t[j]) {
            i += 1;
            j += 1;
        } else if i < p.len() && p[i] == '*' {
            star = Some(i);
            mark = j;
            i += 1;
        } else if let Some(s) = star {
            i = s + 1;
            mark += 1;
            j = mark;
        } else {
            return false;
        }
    }
    p[i..].iter().all(|&c| c == '*')
}

/// Most units a sweep may have. A unit is a search of minutes to hours: 100 000 of them is
/// past what any cluster runs in a night, and the task list they are enumerated from (one
/// entry per task and variation) stays within tens of MB.
pub const MAX_UNITS: u64 = 100_000;

/// The variation names of the config, one at a time (a count is never expanded in full).
fn variations(c: &Config) -> Box<dyn Iterator<Item = String> + '_> {
    match &c.sweep.variations {
        CountOr::Count(n) => Box::new(
            std::iter::once("default".to_string()).chain((1..=*n).map(|k| format!("v{k}"))),
        ),
        CountOr::List(v) => Box::new(v.iter().cloned()),
    }
}

/// How many seeds each (task, variation) runs.
fn seed_count(c: &Config) -> u64 {
    match &c.sweep.seeds {
        CountOr::Count(n) => *n,
        CountOr::List(v) => v.len() as u64,
    }
}

/// The sweep's units: every task (with its variation) times every seed, enumerated on demand
/// rather than held, unit `i` being task `i / seeds` with seed number `i % seeds`.
#[derive(Clone, Debug)]
pub struct Units {
    tasks: Vec<TaskId>,
    seeds: CountOr<u64>,
}

impl Units {
    /// Units in all.
    pub fn len(&self) -> u64 {
        self.tasks.len() as u64 * self.per_task()
    }

    /// Whether there is none (never, for a parsed config).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    fn per_task(&self) -> u64 {
        match &self.seeds {
            CountOr::Count(n) => *n,
            CountOr::List(v) => v.len() as u64,
        }
    }

    /// Unit `index`, if there is one.
    pub fn get(&self, index: u64) -> Option<Unit> {
        let per = self.per_task();
        let task = self
            .tasks
            .get(usize::try_from(index.checked_div(per)?).ok()?)?;
        let k = index % per;
        let seed = match &self.seeds {
            CountOr::Count(_) => k,
            CountOr::List(v) => *v.get(usize::try_from(k).ok()?)?,
        };
        Some(Unit {
            index,
            task: task.clone(),
            seed,
        })
    }

    /// Every unit, in order.
    pub fn iter(&self) -> impl Iterator<Item = Unit> + '_ {
        (0..self.len()).filter_map(|i| self.get(i))
    }

    /// The units of `shard`, in order.
    pub fn of_shard(&self, shard: Shard) -> impl Iterator<Item = Unit> + '_ {
        (shard.index..self.len())
            .step_by(usize::try_from(shard.count).unwrap_or(usize::MAX))
            .filter_map(|i| self.get(i))
    }

    /// The distinct scenes of the sweep, in order of first use.
    pub fn scenes(&self) -> Vec<&str> {
        let mut out: Vec<&str> = Vec::new();
        for t in &self.tasks {
            if !out.contains(&t.scene.as_str()) {
                out.push(&t.scene);
            }
        }
        out
    }
}

/// Every unit of the sweep, in order: tasks in the order of the patterns (a pattern's matches
/// in the library's order), then variations, then seeds. A task matched twice counts once.
/// A sweep of more than [`MAX_UNITS`] units is refused before it is enumerated.
pub fn units(c: &Config, lib: &SceneLibrary) -> Result<Units, String> {
    let goals: Vec<(String, String)> = lib
        .default_task_goals()
        .map(|(id, _, _)| (id.scene, id.goal))
        .collect();
    let per_task = seed_count(c);
    let too_many = |tasks: u64| {
        format!(
            "sweep.tasks × sweep.variations × sweep.seeds: at least {tasks} tasks (with their variations) × {per_task} seeds is more than {MAX_UNITS} units; split the sweep or give fewer variations or seeds"
        )
    };
    // Checked before any task is built, so that a huge count costs nothing.
    if per_task > MAX_UNITS {
        return Err(too_many(1));
    }
    let mut tasks: Vec<TaskId> = Vec::new();
    let mut seen: std::collections::HashSet<TaskId> = std::collections::HashSet::new();
    for pat in &c.sweep.tasks {
        let parts: Vec<&str> = pat.split('/').collect();
        let matched: Vec<&(String, String)> = match parts.as_slice() {
            [s, g] | [s, _, g] => goals
                .iter()
                .filter(|(sc, go)| glob(s, sc) && glob(g, go))
                .collect(),
            _ => {
                return Err(format!(
                    "sweep.tasks: {pat:?} is neither scene/goal nor scene/variation/goal"
                ));
            }
        };
        if matched.is_empty() {
            return Err(format!(
                "sweep.tasks: {pat:?} matches no task (scene/goal pairs: {})",
                goals
                    .iter()
                    .map(|(s, g)| format!("{s}/{g}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            ));
        }
        for (sc, go) in matched {
            let names: Box<dyn Iterator<Item = String>> = match parts.as_slice() {
                [_, v, _] => Box::new(std::iter::once((*v).to_string())),
                _ => variations(c),
            };
            for v in names {
                let t = TaskId {
                    scene: sc.clone(),
                    variation: v,
                    goal: go.clone(),
                };
                if seen.contains(&t) {
                    continue;
                }
                if (tasks.len() as u64 + 1).saturating_mul(per_task) > MAX_UNITS {
                    return Err(too_many(tasks.len() as u64 + 1));
                }
                lib.task(&t)
                    .map_err(|e| format!("sweep.tasks: {pat:?}: {e}"))?;
                seen.insert(t.clone());
                tasks.push(t);
            }
        }
    }
    Ok(Units {
        tasks,
        seeds: c.sweep.seeds.clone(),
    })
}

/// Shard `i` of `n`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    /// This shard, 0-based.
    pub index: u64,
    /// Shards in all.
    pub count: u64,
}

impl Shard {
    /// The whole sweep.
    pub const ALL: Shard = Shard { index: 0, count: 1 };

    /// Parses `I/N` (0 ≤ I < N).
    pub fn parse(s: &str) -> Result<Shard, String> {
        let bad = || format!("--shard {s:?}: expected I/N with 0 <= I < N, e.g. 0/4");
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        let (index, count) = (
            i.trim().parse::<u64>().map_err(|_| bad())?,
            n.trim().parse::<u64>().map_err(|_| bad())?,
        );
        if count == 0 || index >= count {
            return Err(bad());
        }
        Ok(Shard { index, count })
    }

    /// The shard of a Slurm job array task (`SLURM_ARRAY_TASK_ID` counted from
    /// `SLURM_ARRAY_TASK_MIN`, default 0, of `SLURM_ARRAY_TASK_COUNT`), if these are set.
    pub fn from_env(get: impl Fn(&str) -> Option<String>) -> Result<Option<Shard>, String> {
        let (Some(id), Some(count)) = (get("SLURM_ARRAY_TASK_ID"), get("SLURM_ARRAY_TASK_COUNT"))
        else {
            return Ok(None);
        };
        let num = |name: &str, v: &str| {
            v.trim()
                .parse::<u64>()
                .map_err(|_| format!("{name}={v:?} is not a number"))
        };
        let id = num("SLURM_ARRAY_TASK_ID", &id)?;
        let min = match get("SLURM_ARRAY_TASK_MIN") {
            Some(m) => num("SLURM_ARRAY_TASK_MIN", &m)?,
            None => 0,
        };
        let count = num("SLURM_ARRAY_TASK_COUNT", &count)?;
        let index = id
            .checked_sub(min)
            .filter(|&i| i < count)
            .ok_or_else(|| format!("SLURM_ARRAY_TASK_ID={id} is outside {min}..{min}+{count}"))?;
        Ok(Some(Shard { index, count }))
    }

    /// Whether unit `u` is this shard's (round robin, so that shards get similar mixes).
    pub fn owns(&self, u: &Unit) -> bool {
        u.index % self.count == self.index
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn globs_match_runs_and_single_characters() {
        assert!(glob("parkour_*", "parkour_pick_place_2"));
        assert!(glob("*", ""));
        assert!(glob("a?c", "abc") && !glob("a?c", "ac"));
        assert!(glob("*_2", "parkour_pick_place_2") && !glob("*_2", "parkour_pick_place_1"));
        assert!(!glob("banana", "bananas"));
        assert!(glob("*a*a*a*", "banana") && !glob("*a*a*a*a*", "banana"));
    }

    fn config(tasks: &str, variations: &str, seeds: &str) -> Config {
        Config::parse(
            &format!(
                "[sweep]\ntasks = {tasks}\nvariations = {variations}\nseeds = {seeds}\n[search]\nbackend = \"builtin\"\n"
            ),
            std::path::Path::new("SWEEP.toml"),
        )
        .unwrap()
    }

    #[test]
    fn units_run_tasks_then_variations_then_seeds() {
        let lib = SceneLibrary::builtin().unwrap();
        let c = config(r#"["parkour_*/*", "banana/mirror/grasp_banana"]"#, "1", "2");
        let u: Vec<Unit> = units(&c, &lib).unwrap().iter().collect();
        let names: Vec<String> = u.iter().map(|u| format!("{} {}", u.task, u.seed)).collect();
        assert_eq!(
            names,
            [
                "parkour_pick_place_1/default/box_on_platform 0",
                "parkour_pick_place_1/default/box_on_platform 1",
                "parkour_pick_place_1/v1/box_on_platform 0",
                "parkour_pick_place_1/v1/box_on_platform 1",
                "parkour_pick_place_2/default/place_box_on_table 0",
                "parkour_pick_place_2/default/place_box_on_table 1",
                "parkour_pick_place_2/v1/place_box_on_table 0",
                "parkour_pick_place_2/v1/place_box_on_table 1",
                "banana/mirror/grasp_banana 0",
                "banana/mirror/grasp_banana 1",
            ]
        );
        assert!(u.iter().enumerate().all(|(i, u)| u.index == i as u64));
        let e = units(&config(r#"["nothing/*"]"#, "0", "1"), &lib).unwrap_err();
        assert!(e.contains("matches no task"), "{e}");
    }

    #[test]
    fn shards_partition_the_units() {
        let lib = SceneLibrary::builtin().unwrap();
        let all = units(
            &config(r#"["*/*"]"#, "[\"default\", \"mirror\"]", "[3, 4, 5]"),
            &lib,
        )
        .unwrap();
        let u: Vec<Unit> = all.iter().collect();
        assert_eq!(u.len(), 8 * 2 * 3);
        let mut seen = vec![0; u.len()];
        for i in 0..5 {
            let s = Shard::parse(&format!("{i}/5")).unwrap();
            for x in u.iter().filter(|x| s.owns(x)) {
                seen[x.index as usize] += 1;
            }
        }
        assert!(seen.iter().all(|&k| k == 1));
        for bad in ["2/2", "1", "a/3", "0/0", "-1/2"] {
            assert!(Shard::parse(bad).is_err(), "{bad}");
        }
        let env = |pairs: &'static [(&'static str, &'static str)]| {
            move |k: &str| {
                pairs
                    .iter()
                    .find(|(n, _)| *n == k)
                    .map(|(_, v)| v.to_string())
            }
        };
        assert_eq!(
            Shard::from_env(env(&[
                ("SLURM_ARRAY_TASK_ID", "3"),
                ("SLURM_ARRAY_TASK_COUNT", "4"),
                ("SLURM_ARRAY_TASK_MIN", "1")
            ]))
            .unwrap(),
            Some(Shard { index: 2, count: 4 })
        );
        assert_eq!(Shard::from_env(env(&[])).unwrap(), None);
        assert!(
            Shard::from_env(env(&[
                ("SLURM_ARRAY_TASK_ID", "4"),
                ("SLURM_ARRAY_TASK_COUNT", "4")
            ]))
            .is_err()
        );
    }

    #[test]
    fn a_sweep_past_the_unit_cap_is_refused_and_a_large_one_is_enumerated_lazily() {
        let lib = SceneLibrary::builtin().unwrap();
        // Within each count's own cap, over the sweep's: three tasks (default, v1, v2) of
        // half the cap's seeds each.
        let half = MAX_UNITS / 2;
        let e = units(
            &config(r#"["banana/grasp_banana"]"#, "2", &half.to_string()),
            &lib,
        )
        .unwrap_err();
        assert!(e.contains(&format!("more than {MAX_UNITS} units")), "{e}");
        // At the cap: one task of MAX_UNITS seeds, held as one task and a count.
        let u = units(
            &config(
                r#"["banana/default/grasp_banana"]"#,
                "0",
                &MAX_UNITS.to_string(),
            ),
            &lib,
        )
        .unwrap();
        assert_eq!(u.len(), MAX_UNITS);
        assert_eq!(u.tasks.len(), 1);
        let last = u.get(MAX_UNITS - 1).unwrap();
        assert_eq!((last.index, last.seed), (MAX_UNITS - 1, MAX_UNITS - 1));
        assert!(u.get(MAX_UNITS).is_none());
        // A shard's units are every count-th, from its index.
        let s = Shard {
            index: 3,
            count: 1000,
        };
        let mine: Vec<u64> = u.of_shard(s).map(|x| x.index).collect();
        assert_eq!(mine.len() as u64, MAX_UNITS / 1000);
        assert!(mine.iter().all(|i| i % 1000 == 3));
    }
}
