//! `inspect`: what a dataset holds, per task — searches, nodes, the valid share, episodes and
//! how many distinct contact plans they cover. Reads the finalized files (all shards' finished
//! units) and the search trees under `meta/nodes/`.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use serde::Serialize;

use datasets::lerobot::Dataset;

/// One task's figures.
#[derive(Clone, Debug, Default, Serialize)]
pub struct TaskFigures {
    /// Task id.
    pub task: String,
    /// Finished searches.
    pub searches: usize,
    /// Nodes of those searches (roots excluded).
    pub nodes: usize,
    /// Valid nodes.
    pub valid: usize,
    /// `100 valid / nodes`.
    pub valid_pct: f64,
    /// Episodes.
    pub episodes: usize,
    /// Distinct contact-mode sequences among the episodes (seeds can find the same plan).
    pub distinct_plans: usize,
    /// Distinct trajectory hashes among the episodes (equal to `episodes` in a dataset the
    /// writer deduplicated).
    pub distinct_trajectories: usize,
    /// Nodes that produced the task's episodes (each episode's `source_nodes`).
    pub source_nodes: usize,
    /// Pairwise joint-space distance between the task's episodes
    /// (`datasets::distinct::joint_distance`), `None` with fewer than two episodes.
    pub joint_distance: Option<Spread>,
    /// Frames.
    pub frames: usize,
    /// Lowest TO cost.
    pub best_cost: Option<f64>,
}

/// Smallest, median and largest of a set of values.
#[derive(Clone, Debug, Serialize)]
pub struct Spread {
    /// Smallest.
    pub min: f64,
    /// Median (the lower middle value of an even count).
    pub median: f64,
    /// Largest.
    pub max: f64,
    /// Values.
    pub count: usize,
}

impl Spread {
    fn of(mut v: Vec<f64>) -> Option<Spread> {
        v.sort_by(f64::total_cmp);
        Some(Spread {
            min: *v.first()?,
            median: v[(v.len() - 1) / 2],
            max: *v.last()?,
            count: v.len(),
        })
    }
}

/// Episodes per task whose pairwise distances `inspect` computes (the first ones, in episode
/// order): the pairs grow with the square, 500 episodes are 124,750 pairs.
pub const MAX_DISTANCE_EPISODES: usize = 500;

/// The whole dataset's figures.
#[derive(Clone, Debug, Serialize)]
pub struct Inspection {
    /// Per task, in task order.
    pub tasks: Vec<TaskFigures>,
    /// Episodes.
    pub episodes: usize,
    /// Frames.
    pub frames: usize,
    /// Frames per second.
    pub fps: f64,
    /// Finished units of the sweep's total.
    pub units_finished: usize,
    /// Units of the sweep.
    pub units_total: usize,
}

/// Reads the dataset at `dir`.
pub fn inspect(dir: &Path) -> Result<Inspection, String> {
    let ds = Dataset::open(dir)?;
    let manifest_path = dir.join("meta/manifest.json");
    let manifest: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(&manifest_path)
            .map_err(|e| format!("{}: {e}", manifest_path.display()))?,
    )
    .map_err(|e| format!("{}: {e}", manifest_path.display()))?;
    let units = manifest["units"].as_array().cloned().unwrap_or_default();
    let mut by: BTreeMap<String, TaskFigures> = BTreeMap::new();
    let mut plans: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    let mut hashes: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    let mut resampled: BTreeMap<String, Vec<Vec<f64>>> = BTreeMap::new();
    let joints = ds.robot.as_ref().map_or(0, |r| r.joint_names.len());
    ds.each_episode(|e, batches| {
        let task = &ds.episodes[e].0.task_id;
        let kept = resampled.entry(task.clone()).or_default();
        if kept.len() >= MAX_DISTANCE_EPISODES {
            return Ok(());
        }
        let mut q = Vec::new();
        for b in &batches {
            q.extend(datasets::frames::f64_column(b, "joint_pos")?.0);
        }
        if let Some(r) = datasets::distinct::resampled_joints(&q, joints) {
            kept.push(r);
        }
        Ok(())
    })?;
    for u in &units {
        let (Some(task), Some(sid)) = (u["task"].as_str(), u["search_id"].as_str()) else {
            return Err(format!(
                "{}: a unit without task or search_id",
                manifest_path.display()
            ));
        };
        let f = by.entry(task.to_string()).or_default();
        f.task = task.to_string();
        f.searches += 1;
        let nodes = dir.join("meta/nodes").join(format!("{sid}.parquet"));
        if nodes.exists() {
            // Counted as the search's own summary counts: evaluated children.
            for r in datasets::nodes::read_summary(&nodes)? {
                if r.evaluated() {
                    f.nodes += 1;
                    f.valid += usize::from(r.band == "valid");
                }
            }
        }
    }
    for (m, p) in &ds.episodes {
        let f = by.entry(m.task_id.clone()).or_default();
        f.task = m.task_id.clone();
        f.episodes += 1;
        f.frames += p.length as usize;
        f.best_cost = Some(f.best_cost.map_or(m.cost, |c| c.min(m.cost)));
        f.source_nodes += m.sources.len();
        plans
            .entry(m.task_id.clone())
            .or_default()
            .insert(m.contact_plan.clone());
        hashes
            .entry(m.task_id.clone())
            .or_default()
            .insert(m.trajectory_hash.clone());
    }
    for (t, f) in by.iter_mut() {
        f.distinct_plans = plans.get(t).map_or(0, |s| s.len());
        f.distinct_trajectories = hashes.get(t).map_or(0, |s| s.len());
        let r = resampled.get(t).map_or(&[][..], |v| &v[..]);
        let mut d = Vec::new();
        for (i, a) in r.iter().enumerate() {
            d.extend(
                r[i + 1..]
                    .iter()
                    .map(|b| datasets::distinct::joint_distance(a, b)),
            );
        }
        f.joint_distance = Spread::of(d);
        f.valid_pct = if f.nodes > 0 {
            100.0 * f.valid as f64 / f.nodes as f64
        } else {
            0.0
        };
    }
    Ok(Inspection {
        episodes: ds.episodes.len(),
        frames: ds.episodes.iter().map(|(_, p)| p.length as usize).sum(),
        fps: ds.info["fps"].as_f64().unwrap_or(0.0),
        units_finished: units.len(),
        units_total: manifest["units_total"].as_u64().unwrap_or(0) as usize,
        tasks: by.into_values().collect(),
    })
}

/// The figures as a table.
pub fn table(r: &Inspection) -> String {
    let mut s = format!(
        "{:<52} {:>8} {:>6} {:>7} {:>8} {:>8} {:>7} {:>10}\n",
        "task", "searches", "nodes", "valid%", "episodes", "distinct", "frames", "best cost"
    );
    for t in &r.tasks {
        s.push_str(&format!(
            "{:<52} {:>8} {:>6} {:>7.1} {:>8} {:>8} {:>7} {:>10}\n",
            t.task,
            t.searches,
            t.nodes,
            t.valid_pct,
            t.episodes,
            t.distinct_plans,
            t.frames,
            t.best_cost.map_or("-".into(), |c| format!("{c:.3e}"))
        ));
    }
    s.push_str("diversity (distinct: contact-mode sequences; trajectories by hash; joint distance: RMS rad between episodes, time-normalised)\n");
    for t in &r.tasks {
        let d = t.joint_distance.as_ref().map_or("-".into(), |d| {
            format!(
                "min {:.3} median {:.3} max {:.3} over {} pairs",
                d.min, d.median, d.max, d.count
            )
        });
        s.push_str(&format!(
            "  {:<50} {} contact sequences, {} trajectories from {} nodes; joint distance {d}\n",
            t.task, t.distinct_plans, t.distinct_trajectories, t.source_nodes
        ));
    }
    s.push_str(&format!(
        "{} episodes, {} frames at {} fps ({:.1} s); {} of {} units finished\n",
        r.episodes,
        r.frames,
        r.fps,
        if r.fps > 0.0 {
            r.frames as f64 / r.fps
        } else {
            0.0
        },
        r.units_finished,
        r.units_total
    ));
    s
}
