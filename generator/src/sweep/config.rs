//! `SWEEP.toml`: what an overnight sweep runs. Unknown keys and wrong types are errors that
//! name the key and line.
//!
//! ```toml
//! [sweep]
//! tasks = ["parkour_*/*", "banana/default/grasp_banana"]  # scene/goal globs or task ids
//! variations = 2            # default + v1, v2; or names: ["default", "mirror", "v7"]
//! seeds = 1                 # seeds 0..n; or a list: [0, 7]
//! scenes = ["my_scenes"]    # extra scene directories, relative to this file
//! jobs = 2                  # searches at once (default: the cores)
//!
//! [search]
//! backend = "builtin"
//! budget = 8
//!
//! [output]
//! fps = 50
//! ```

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::evaluate::Stage;
use crate::search::sampling::{MutationMix, Weighting};
use crate::search::tree::Migration;
use crate::search::{Budget, Settings};

/// Most searches of a sweep at once: each has its own threads.
pub const MAX_JOBS: usize = 256;
/// Most evaluations at once within one search: each is a thread (and a worker process).
pub const MAX_WORKERS: usize = 256;
/// Most proposals per batch: each holds a prompt and its reply in memory.
pub const MAX_BATCH: usize = 1024;
/// Most islands: the tree keeps per-island tables.
pub const MAX_ISLANDS: usize = 1024;
/// Most inspirations of each kind: each is a whole program (up to 64 KiB) in the prompt.
pub const MAX_INSPIRATIONS: usize = 64;

/// Checks the sizes of a search (from `[search]` or the command line) against their caps;
/// `name` turns a field into the name the user wrote.
pub fn check_search_sizes(
    workers: usize,
    batch: usize,
    islands: usize,
    name: impl Fn(&str) -> String,
) -> Result<(), String> {
    for (field, v, max) in [
        ("workers", workers, MAX_WORKERS),
        ("batch", batch, MAX_BATCH),
        ("islands", islands, MAX_ISLANDS),
    ] {
        if v == 0 || v > max {
            return Err(format!("{}: must be in 1..={max}, not {v}", name(field)));
        }
    }
    Ok(())
}

/// A count, or an explicit list.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum CountOr<T> {
    /// How many.
    Count(u64),
    /// Which.
    List(Vec<T>),
}

/// `[sweep]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepSection {
    /// Task patterns: `scene/goal` globs (every variation of `variations`) or `scene/variation/goal`.
    pub tasks: Vec<String>,
    /// Seeded variations per task beyond `default` (a count), or variation names.
    #[serde(default = "default_variations")]
    pub variations: CountOr<String>,
    /// Seeds per (task, variation): a count (0..n) or a list.
    #[serde(default = "default_seeds")]
    pub seeds: CountOr<u64>,
    /// Extra scene directories, relative to the config file.
    #[serde(default)]
    pub scenes: Vec<PathBuf>,
    /// Searches at once (default: the cores).
    pub jobs: Option<usize>,
}

fn default_variations() -> CountOr<String> {
    CountOr::Count(0)
}

fn default_seeds() -> CountOr<u64> {
    CountOr::Count(1)
}

/// `[search]`: the backend, the budget and every option of the search.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SearchSection {
    /// builtin | anthropic | openai | replay:FILE | record:FILE | plugin:LIB
    pub backend: String,
    /// Evaluated nodes per search (roots excluded).
    #[serde(default = "default_budget")]
    pub budget: usize,
    /// Wall-time budget per search, s.
    pub wall_time: Option<f64>,
    /// LLM cost ceiling per search, USD.
    pub max_cost: Option<f64>,
    /// Deepest stage: only `to` gives episodes; `ik` or `rules` grow trees only.
    #[serde(default = "default_stage")]
    pub stage: Stage,
    /// Evaluations at once within one search.
    #[serde(default = "one")]
    pub workers: usize,
    /// Proposals per batch.
    #[serde(default = "default_batch")]
    pub batch: usize,
    /// Islands.
    #[serde(default = "default_islands")]
    pub islands: usize,
    /// Feedback text in prompts.
    #[serde(default = "yes")]
    pub text_feedback: bool,
    /// Every proposal a single call from the root.
    #[serde(default)]
    pub single_call: bool,
    /// Parent-weight sharpness λ.
    pub lambda: Option<f64>,
    /// Diff, full-rewrite and crossover shares.
    pub mutation_mix: Option<[f64; 3]>,
    /// Children between migrations (0: never).
    pub migration_interval: Option<usize>,
    /// Share of an island's nodes that migrate.
    pub migration_fraction: Option<f64>,
    /// Inspirations from the island's best.
    pub inspirations_top: Option<usize>,
    /// Random inspirations.
    pub inspirations_random: Option<usize>,
    /// Novelty threshold η (cosine similarity).
    pub novelty_threshold: Option<f64>,
    /// Resamples after a rejection.
    pub novelty_resamples: Option<u32>,
    /// Reply length cap, tokens.
    pub max_tokens: Option<u32>,
    /// Sampling temperature.
    pub temperature: Option<f64>,
    /// API base URL.
    pub base_url: Option<String>,
    /// Model name.
    pub model: Option<String>,
    /// Embedding model.
    pub embed_model: Option<String>,
    /// The backend `record:FILE` records.
    pub record_backend: Option<String>,
    /// Per-request timeout, s.
    pub timeout: Option<f64>,
    /// HTTP retries.
    pub max_retries: Option<u32>,
}

fn default_budget() -> usize {
    40
}
fn default_stage() -> Stage {
    Stage::To
}
fn one() -> usize {
    1
}
fn default_batch() -> usize {
    4
}
fn default_islands() -> usize {
    2
}
fn yes() -> bool {
    true
}

/// `[output]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutputSection {
    /// Frames per second.
    #[serde(default = "default_fps")]
    pub fps: f64,
}

fn default_fps() -> f64 {
    solver::to::FPS
}

impl Default for OutputSection {
    fn default() -> Self {
        OutputSection { fps: default_fps() }
    }
}

/// A whole `SWEEP.toml`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// `[sweep]`.
    pub sweep: SweepSection,
    /// `[search]`.
    pub search: SearchSection,
    /// `[output]`.
    #[serde(default)]
    pub output: OutputSection,
}

impl Config {
    /// Parses `text` (from `path`, for messages and relative scene directories).
    pub fn parse(text: &str, path: &Path) -> Result<Config, String> {
        let mut c: Config = toml::from_str(scenes::program::without_bom(text))
            .map_err(|e| format!("{}: {e}", path.display()))?;
        let err = |key: &str, what: &str| format!("{}: {key}: {what}", path.display());
        if c.sweep.tasks.is_empty() {
            return Err(err("sweep.tasks", "names no task"));
        }
        if let Some(j) = c.sweep.jobs
            && !(1..=MAX_JOBS).contains(&j)
        {
            return Err(err(
                "sweep.jobs",
                &format!("must be in 1..={MAX_JOBS}, not {j}"),
            ));
        }
        // Counts are checked here, before anything is enumerated; lists are as long as the
        // file, which the caller caps.
        let max = super::units::MAX_UNITS;
        if let CountOr::Count(n) = c.sweep.variations
            && n >= max
        {
            return Err(err(
                "sweep.variations",
                &format!("{n} variations per task is past the sweep's cap of {max} units"),
            ));
        }
        if let CountOr::Count(n) = c.sweep.seeds
            && n > max
        {
            return Err(err(
                "sweep.seeds",
                &format!("{n} seeds per task is past the sweep's cap of {max} units"),
            ));
        }
        if let CountOr::List(v) = &c.sweep.variations {
            if v.is_empty() {
                return Err(err("sweep.variations", "an empty list names no variation"));
            }
            for name in v {
                scenes::variation::Variation::parse(name)
                    .map_err(|e| err("sweep.variations", &e))?;
            }
        }
        match &c.sweep.seeds {
            CountOr::Count(0) => return Err(err("sweep.seeds", "must be at least 1")),
            CountOr::List(v) if v.is_empty() => {
                return Err(err("sweep.seeds", "an empty list names no seed"));
            }
            _ => {}
        }
        let s = &c.search;
        if s.budget == 0 {
            return Err(err("search.budget", "must be at least 1"));
        }
        check_search_sizes(s.workers, s.batch, s.islands, |f| {
            format!("{}: search.{f}", path.display())
        })?;
        for (key, v) in [
            ("search.inspirations_top", s.inspirations_top),
            ("search.inspirations_random", s.inspirations_random),
        ] {
            if v.is_some_and(|v| v > MAX_INSPIRATIONS) {
                return Err(err(key, &format!("must be at most {MAX_INSPIRATIONS}")));
            }
        }
        if s.wall_time.is_some_and(|w| !(w > 0.0)) {
            return Err(err("search.wall_time", "must be positive"));
        }
        if s.max_cost.is_some_and(|w| !(w >= 0.0)) {
            return Err(err("search.max_cost", "must not be negative"));
        }
        if s.timeout.is_some_and(|w| !(w > 0.0)) {
            return Err(err("search.timeout", "must be positive"));
        }
        if let Some(m) = s.mutation_mix
            && (m.iter().any(|x| !(*x >= 0.0)) || m.iter().sum::<f64>() <= 0.0)
        {
            return Err(err(
                "search.mutation_mix",
                "needs three non-negative shares, not all 0",
            ));
        }
        if !(c.output.fps > 0.0 && c.output.fps <= 1000.0) {
            return Err(err("output.fps", "must be in (0, 1000]"));
        }
        let base = path.parent().unwrap_or(Path::new("."));
        c.sweep.scenes = c
            .sweep
            .scenes
            .iter()
            .map(|d| {
                if d.is_absolute() {
                    d.clone()
                } else {
                    base.join(d)
                }
            })
            .collect();
        Ok(c)
    }

    /// The search settings for `seed`.
    pub fn settings(&self, seed: u64) -> Settings {
        let s = &self.search;
        let d = Settings::default();
        Settings {
            seed,
            islands: s.islands,
            batch: s.batch,
            weighting: Weighting {
                lambda: s.lambda.unwrap_or(d.weighting.lambda),
                ..d.weighting
            },
            mix: s
                .mutation_mix
                .map_or(d.mix, |[diff, full, crossover]| MutationMix {
                    diff,
                    full,
                    crossover,
                }),
            migration: Migration {
                interval: s.migration_interval.unwrap_or(d.migration.interval),
                fraction: s.migration_fraction.unwrap_or(d.migration.fraction),
            },
            inspirations_top: s.inspirations_top.unwrap_or(d.inspirations_top),
            inspirations_random: s.inspirations_random.unwrap_or(d.inspirations_random),
            novelty_threshold: s.novelty_threshold.unwrap_or(d.novelty_threshold),
            novelty_resamples: s.novelty_resamples.unwrap_or(d.novelty_resamples),
            text_feedback: s.text_feedback,
            single_call: s.single_call,
            max_tokens: s.max_tokens.unwrap_or(d.max_tokens),
            temperature: s.temperature.unwrap_or(d.temperature),
            ..d
        }
    }

    /// The budget of every search.
    pub fn budget(&self) -> Budget {
        Budget {
            nodes: self.search.budget,
            wall_s: self.search.wall_time,
            cost_usd: self.search.max_cost,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Config, String> {
        Config::parse(text, Path::new("dir/SWEEP.toml"))
    }

    #[test]
    fn a_small_config_takes_the_defaults() {
        let c = parse(
            "[sweep]\ntasks = [\"step_forward/*\"]\nscenes = [\"s\"]\n[search]\nbackend = \"builtin\"\nbudget = 3\n",
        )
        .unwrap();
        assert_eq!(c.sweep.variations, CountOr::Count(0));
        assert_eq!(c.sweep.seeds, CountOr::Count(1));
        assert_eq!(c.sweep.scenes, vec![PathBuf::from("dir/s")]);
        assert_eq!(c.search.stage, Stage::To);
        assert_eq!(c.output.fps, 50.0);
        assert_eq!(c.settings(7).seed, 7);
        assert_eq!(c.settings(7).mix, MutationMix::default());
        assert_eq!(c.budget().nodes, 3);
    }

    #[test]
    fn errors_name_the_file_and_the_key() {
        let e = parse("[sweep]\ntasks = [\"a/b\"]\n[search]\nbackend = \"builtin\"\nbudgt = 3\n")
            .unwrap_err();
        assert!(e.contains("dir/SWEEP.toml") && e.contains("budgt"), "{e}");
        let e = parse("[sweep]\ntasks = [\"a/b\"]\nseeds = 0\n[search]\nbackend = \"builtin\"\n")
            .unwrap_err();
        assert!(e.contains("sweep.seeds"), "{e}");
        let e = parse("[sweep]\ntasks = [\"a/b\"]\nvariations = [\"sideways\"]\n[search]\nbackend = \"builtin\"\n")
            .unwrap_err();
        assert!(e.contains("sweep.variations"), "{e}");
        let e = parse(
            "[sweep]\ntasks = [\"a/b\"]\n[search]\nbackend = \"builtin\"\n[output]\nfps = -1\n",
        )
        .unwrap_err();
        assert!(e.contains("output.fps"), "{e}");
        let e = parse("[sweep]\ntasks = \"a/b\"\n[search]\nbackend = \"builtin\"\n").unwrap_err();
        assert!(e.contains("tasks"), "{e}");
    }

    #[test]
    fn sweep_sizes_past_their_caps_are_refused_naming_the_key() {
        // The issue's sizes (a trillion seeds aborted the process, 1e8 variations grew
        // memory without bound), and thread and batch counts that would do the same.
        let cases = [
            (
                "[sweep]\ntasks = [\"a/b\"]\nseeds = 1000000000000\n",
                "sweep.seeds",
            ),
            (
                "[sweep]\ntasks = [\"a/b\"]\nvariations = 100000000\n",
                "sweep.variations",
            ),
            ("[sweep]\ntasks = [\"a/b\"]\njobs = 100000\n", "sweep.jobs"),
            (
                "[sweep]\ntasks = [\"a/b\"]\n[search]\nbatch = 1000000000\n",
                "search.batch",
            ),
            (
                "[sweep]\ntasks = [\"a/b\"]\n[search]\nworkers = 1000000\n",
                "search.workers",
            ),
            (
                "[sweep]\ntasks = [\"a/b\"]\n[search]\nislands = 1000000\n",
                "search.islands",
            ),
            (
                "[sweep]\ntasks = [\"a/b\"]\n[search]\ninspirations_top = 100000\n",
                "search.inspirations_top",
            ),
        ];
        for (head, key) in cases {
            // `[search]` once, with the backend, whichever table the case writes to.
            let text = if head.contains("[search]") {
                head.replace("[search]\n", "[search]\nbackend = \"builtin\"\n")
            } else {
                format!("{head}[search]\nbackend = \"builtin\"\n")
            };
            let e = parse(&text).unwrap_err();
            assert!(
                e.contains("dir/SWEEP.toml") && e.contains(key),
                "{text}: {e}"
            );
        }
    }
}
