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
    /// Frames.
    pub frames: usize,
    /// Lowest TO cost.
    pub best_cost: Option<f64>,
}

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
        plans
            .entry(m.task_id.clone())
            .or_default()
            .insert(m.contact_plan.clone());
    }
    for (t, f) in by.iter_mut() {
        f.distinct_plans = plans.get(t).map_or(0, |s| s.len());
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
