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

/// The variation names of the config.
fn variations(c: &Config) -> Vec<String> {
    match &c.sweep.variations {
        CountOr::Count(n) => std::iter::once("default".to_string())
            .chain((1..=*n).map(|k| format!("v{k}")))
            .collect(),
        CountOr::List(v) => v.clone(),
    }
}

fn seeds(c: &Config) -> Vec<u64> {
    match &c.sweep.seeds {
        CountOr::Count(n) => (0..*n).collect(),
        CountOr::List(v) => v.clone(),
    }
}

/// Every unit of the sweep, in order: tasks in the order of the patterns (a pattern's matches
/// in the library's order), then variations, then seeds. A task matched twice counts once.
pub fn units(c: &Config, lib: &SceneLibrary) -> Result<Vec<Unit>, String> {
    let goals: Vec<(String, String)> = lib
        .default_task_goals()
        .map(|(id, _, _)| (id.scene, id.goal))
        .collect();
    let mut tasks: Vec<TaskId> = Vec::new();
    for pat in &c.sweep.tasks {
        let parts: Vec<&str> = pat.split('/').collect();
        let found: Vec<TaskId> = match parts.as_slice() {
            [s, g] => goals
                .iter()
                .filter(|(sc, go)| glob(s, sc) && glob(g, go))
                .flat_map(|(sc, go)| {
                    variations(c).into_iter().map(move |v| TaskId {
                        scene: sc.clone(),
                        variation: v,
                        goal: go.clone(),
                    })
                })
                .collect(),
            [s, v, g] => goals
                .iter()
                .filter(|(sc, go)| glob(s, sc) && glob(g, go))
                .map(|(sc, go)| TaskId {
                    scene: sc.clone(),
                    variation: (*v).to_string(),
                    goal: go.clone(),
                })
                .collect(),
            _ => {
                return Err(format!(
                    "sweep.tasks: {pat:?} is neither scene/goal nor scene/variation/goal"
                ));
            }
        };
        if found.is_empty() {
            return Err(format!(
                "sweep.tasks: {pat:?} matches no task (scene/goal pairs: {})",
                goals
                    .iter()
                    .map(|(s, g)| format!("{s}/{g}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            ));
        }
        for t in found {
            lib.task(&t)
                .map_err(|e| format!("sweep.tasks: {pat:?}: {e}"))?;
            if !tasks.contains(&t) {
                tasks.push(t);
            }
        }
    }
    let seeds = seeds(c);
    let mut out = Vec::new();
    for t in tasks {
        for &seed in &seeds {
            out.push(Unit {
                index: out.len() as u64,
                task: t.clone(),
                seed,
            });
        }
    }
    Ok(out)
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
        let u = units(&c, &lib).unwrap();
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
        let u = units(
            &config(r#"["*/*"]"#, "[\"default\", \"mirror\"]", "[3, 4, 5]"),
            &lib,
        )
        .unwrap();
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
}
