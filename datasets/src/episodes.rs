//! Per-episode metadata (`meta/episodes/…parquet`): LeRobot's columns (index, tasks, length,
//! where the frames are) and ours (DESIGN.md section 9: scene, variation, seed, goal, program,
//! contact plan, score and cost, durations, search and node, backend, versions, times).

use std::sync::Arc;

use arrow_array::builder::{Float64Builder, ListBuilder, StringBuilder};
use arrow_array::cast::AsArray;
use arrow_array::types::{Float64Type, Int64Type};
use arrow_array::{Array, ArrayRef, Float64Array, Int64Array, RecordBatch, StringArray};
use arrow_schema::{DataType, Field, Schema, SchemaRef};
use serde::{Deserialize, Serialize};

/// What the dataset records of one episode besides its frames.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeMeta {
    /// The task id, `scene/variation/goal`.
    pub task_id: String,
    /// Scene name.
    pub scene: String,
    /// Variation name.
    pub variation: String,
    /// Goal name.
    pub goal: String,
    /// The goal's text (LeRobot's task string).
    pub task: String,
    /// The search's seed.
    pub seed: u64,
    /// The plan program.
    pub program: String,
    /// The expanded contact plan, JSON.
    pub contact_plan: String,
    /// Modes of the expanded plan.
    pub modes: u64,
    /// The node's score.
    pub score: f64,
    /// TO cost (paper eq. 3): `residual + jerk`.
    pub cost: f64,
    /// L1 residual part.
    pub residual: f64,
    /// Jerk part.
    pub jerk: f64,
    /// TO iterations.
    pub to_iterations: u64,
    /// Largest constraint violation at the TO's end.
    pub max_violation: f64,
    /// Stage durations, s.
    pub durations: Vec<f64>,
    /// Movable objects, in the order of the `object_*` columns.
    pub objects: Vec<String>,
    /// The search that found it.
    pub search_id: String,
    /// Its node in that search.
    pub node_id: u64,
    /// The node's generation.
    pub generation: u64,
    /// Backend kind (`builtin`, `anthropic`, ...).
    pub backend: String,
    /// Backend model.
    pub model: String,
    /// Version of the solver crate.
    pub solver_version: String,
    /// Version of the dataset format and writer.
    pub dataset_version: String,
    /// Seconds from the search's start to the node.
    pub found_s: f64,
    /// The TO's wall time, s.
    pub to_s: f64,
    /// The sweep unit (task, variation, seed) it belongs to, by index in the sweep.
    pub unit: u64,
    /// SHA-256 of the quantised root and joint trajectory ([`crate::distinct`]), set when the
    /// dataset is assembled: no two episodes of a task share one.
    #[serde(default)]
    pub trajectory_hash: String,
    /// Every node that produced this trajectory, `search_id:node_id`, in the order found:
    /// within a search the nodes whose plans have its contact-mode sequence, across searches
    /// the episodes merged into it by their hash. Empty in a unit written before provenance
    /// was kept, which then counts its own node only.
    #[serde(default)]
    pub sources: Vec<String>,
}

/// Where an episode's frames are and what LeRobot indexes it by.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Placement {
    /// Global episode index.
    pub episode_index: i64,
    /// Task index (`meta/tasks.parquet`).
    pub task_index: i64,
    /// Frames.
    pub length: i64,
    /// Data chunk.
    pub chunk_index: i64,
    /// Data file in the chunk.
    pub file_index: i64,
    /// Global index of the first frame.
    pub from_index: i64,
}

fn list(name: &str, item: DataType) -> Field {
    Field::new(
        name,
        DataType::List(Arc::new(Field::new("item", item, true))),
        false,
    )
}

/// The episodes table's schema.
pub fn schema() -> SchemaRef {
    let f = |name: &str, t: DataType| Field::new(name, t, false);
    let (i, s, x) = (DataType::Int64, DataType::Utf8, DataType::Float64);
    Arc::new(Schema::new(vec![
        f("episode_index", i.clone()),
        list("tasks", s.clone()),
        f("length", i.clone()),
        f("data/chunk_index", i.clone()),
        f("data/file_index", i.clone()),
        f("dataset_from_index", i.clone()),
        f("dataset_to_index", i.clone()),
        f("meta/episodes/chunk_index", i.clone()),
        f("meta/episodes/file_index", i.clone()),
        f("task_index", i.clone()),
        f("task_id", s.clone()),
        f("scene", s.clone()),
        f("variation", s.clone()),
        f("goal", s.clone()),
        f("seed", i.clone()),
        f("program", s.clone()),
        f("contact_plan", s.clone()),
        f("modes", i.clone()),
        f("score", x.clone()),
        f("cost", x.clone()),
        f("residual", x.clone()),
        f("jerk", x.clone()),
        f("to_iterations", i.clone()),
        f("max_violation", x.clone()),
        list("durations", x.clone()),
        list("objects", s.clone()),
        f("search_id", s.clone()),
        f("node_id", i.clone()),
        f("generation", i.clone()),
        f("backend", s.clone()),
        f("model", s.clone()),
        f("solver_version", s.clone()),
        f("dataset_version", s.clone()),
        f("found_s", x.clone()),
        f("to_s", x.clone()),
        f("unit", i.clone()),
        f("trajectory_hash", s.clone()),
        f("source_count", i),
        list("source_nodes", s),
    ]))
}

/// The rows of `eps` (metadata with placement) as one batch.
pub fn batch(eps: &[(EpisodeMeta, Placement)]) -> Result<RecordBatch, String> {
    let ints = |g: &dyn Fn(&EpisodeMeta, &Placement) -> i64| -> ArrayRef {
        Arc::new(Int64Array::from_iter_values(
            eps.iter().map(|(m, p)| g(m, p)),
        ))
    };
    let strs = |g: &dyn Fn(&EpisodeMeta) -> &str| -> ArrayRef {
        Arc::new(StringArray::from_iter_values(eps.iter().map(|(m, _)| g(m))))
    };
    let flts = |g: &dyn Fn(&EpisodeMeta) -> f64| -> ArrayRef {
        Arc::new(Float64Array::from_iter_values(
            eps.iter().map(|(m, _)| g(m)),
        ))
    };
    let str_lists = |g: &dyn Fn(&EpisodeMeta) -> Vec<&str>| -> ArrayRef {
        let mut b = ListBuilder::new(StringBuilder::new());
        for (m, _) in eps {
            for s in g(m) {
                b.values().append_value(s);
            }
            b.append(true);
        }
        Arc::new(b.finish())
    };
    let durations: ArrayRef = {
        let mut b = ListBuilder::new(Float64Builder::new());
        for (m, _) in eps {
            b.values().append_slice(&m.durations);
            b.append(true);
        }
        Arc::new(b.finish())
    };
    let cols: Vec<ArrayRef> = vec![
        ints(&|_, p| p.episode_index),
        str_lists(&|m| vec![m.task.as_str()]),
        ints(&|_, p| p.length),
        ints(&|_, p| p.chunk_index),
        ints(&|_, p| p.file_index),
        ints(&|_, p| p.from_index),
        ints(&|_, p| p.from_index + p.length),
        ints(&|_, _| 0),
        ints(&|_, _| 0),
        ints(&|_, p| p.task_index),
        strs(&|m| &m.task_id),
        strs(&|m| &m.scene),
        strs(&|m| &m.variation),
        strs(&|m| &m.goal),
        ints(&|m, _| m.seed as i64),
        strs(&|m| &m.program),
        strs(&|m| &m.contact_plan),
        ints(&|m, _| m.modes as i64),
        flts(&|m| m.score),
        flts(&|m| m.cost),
        flts(&|m| m.residual),
        flts(&|m| m.jerk),
        ints(&|m, _| m.to_iterations as i64),
        flts(&|m| m.max_violation),
        durations,
        str_lists(&|m| m.objects.iter().map(String::as_str).collect()),
        strs(&|m| &m.search_id),
        ints(&|m, _| m.node_id as i64),
        ints(&|m, _| m.generation as i64),
        strs(&|m| &m.backend),
        strs(&|m| &m.model),
        strs(&|m| &m.solver_version),
        strs(&|m| &m.dataset_version),
        flts(&|m| m.found_s),
        flts(&|m| m.to_s),
        ints(&|m, _| m.unit as i64),
        strs(&|m| &m.trajectory_hash),
        ints(&|m, _| m.sources.len() as i64),
        str_lists(&|m| m.sources.iter().map(String::as_str).collect()),
    ];
    RecordBatch::try_new(schema(), cols).map_err(|e| e.to_string())
}

fn col<'a>(b: &'a RecordBatch, name: &str) -> Result<&'a ArrayRef, String> {
    b.column_by_name(name)
        .ok_or_else(|| format!("the episodes table has no column {name}"))
}

fn int_at(b: &RecordBatch, name: &str, i: usize) -> Result<i64, String> {
    col(b, name)?
        .as_primitive_opt::<Int64Type>()
        .map(|a| a.value(i))
        .ok_or_else(|| format!("column {name} is not int64"))
}

fn f64_at(b: &RecordBatch, name: &str, i: usize) -> Result<f64, String> {
    col(b, name)?
        .as_primitive_opt::<Float64Type>()
        .map(|a| a.value(i))
        .ok_or_else(|| format!("column {name} is not float64"))
}

fn str_at(b: &RecordBatch, name: &str, i: usize) -> Result<String, String> {
    col(b, name)?
        .as_string_opt::<i32>()
        .map(|a| a.value(i).to_string())
        .ok_or_else(|| format!("column {name} is not a string"))
}

fn list_at(b: &RecordBatch, name: &str, i: usize) -> Result<ArrayRef, String> {
    col(b, name)?
        .as_list_opt::<i32>()
        .map(|a| a.value(i))
        .ok_or_else(|| format!("column {name} is not a list"))
}

/// Reads the rows of an episodes table back.
pub fn rows(b: &RecordBatch) -> Result<Vec<(EpisodeMeta, Placement)>, String> {
    (0..b.num_rows())
        .map(|i| {
            let durations = list_at(b, "durations", i)?;
            let durations = durations
                .as_primitive_opt::<Float64Type>()
                .ok_or("column durations does not hold float64")?
                .values()
                .to_vec();
            let strings = |name: &str| -> Result<Vec<String>, String> {
                let l = list_at(b, name, i)?;
                Ok(l.as_string_opt::<i32>()
                    .ok_or_else(|| format!("column {name} does not hold strings"))?
                    .iter()
                    .map(|s| s.unwrap_or_default().to_string())
                    .collect())
            };
            let tasks = list_at(b, "tasks", i)?;
            let task = tasks
                .as_string_opt::<i32>()
                .filter(|t| !t.is_empty())
                .map(|t| t.value(0).to_string())
                .ok_or("column tasks: an episode with no task")?;
            let meta = EpisodeMeta {
                task_id: str_at(b, "task_id", i)?,
                scene: str_at(b, "scene", i)?,
                variation: str_at(b, "variation", i)?,
                goal: str_at(b, "goal", i)?,
                task,
                seed: int_at(b, "seed", i)? as u64,
                program: str_at(b, "program", i)?,
                contact_plan: str_at(b, "contact_plan", i)?,
                modes: int_at(b, "modes", i)? as u64,
                score: f64_at(b, "score", i)?,
                cost: f64_at(b, "cost", i)?,
                residual: f64_at(b, "residual", i)?,
                jerk: f64_at(b, "jerk", i)?,
                to_iterations: int_at(b, "to_iterations", i)? as u64,
                max_violation: f64_at(b, "max_violation", i)?,
                durations,
                objects: strings("objects")?,
                search_id: str_at(b, "search_id", i)?,
                node_id: int_at(b, "node_id", i)? as u64,
                generation: int_at(b, "generation", i)? as u64,
                backend: str_at(b, "backend", i)?,
                model: str_at(b, "model", i)?,
                solver_version: str_at(b, "solver_version", i)?,
                dataset_version: str_at(b, "dataset_version", i)?,
                found_s: f64_at(b, "found_s", i)?,
                to_s: f64_at(b, "to_s", i)?,
                unit: int_at(b, "unit", i)? as u64,
                trajectory_hash: str_at(b, "trajectory_hash", i)?,
                sources: strings("source_nodes")?,
            };
            let place = Placement {
                episode_index: int_at(b, "episode_index", i)?,
                task_index: int_at(b, "task_index", i)?,
                length: int_at(b, "length", i)?,
                chunk_index: int_at(b, "data/chunk_index", i)?,
                file_index: int_at(b, "data/file_index", i)?,
                from_index: int_at(b, "dataset_from_index", i)?,
            };
            Ok((meta, place))
        })
        .collect()
}

/// `b` with LeRobot's per-episode statistics columns appended, `stats/<feature>/<stat>`
/// (lists of float64, `count` a list of one int64), for the features named in `features`,
/// in that order; `per_episode[e][f]` is episode `e`'s statistics of `features[f]` (`None`
/// for an episode without values, written as empty lists).
pub fn with_stats(
    b: &RecordBatch,
    features: &[&str],
    per_episode: &[Vec<Option<crate::stats::FeatureStats>>],
) -> Result<RecordBatch, String> {
    use arrow_array::builder::Int64Builder;
    let mut fields: Vec<Field> = b.schema().fields().iter().map(|f| (**f).clone()).collect();
    let mut cols = b.columns().to_vec();
    let names = ["min", "max", "mean", "std", "count"]
        .into_iter()
        .chain(crate::stats::QUANTILES.iter().map(|(q, _)| *q));
    for (fi, feature) in features.iter().enumerate() {
        for (si, stat) in names.clone().enumerate() {
            let name = format!("stats/{feature}/{stat}");
            let values = |e: usize| {
                per_episode
                    .get(e)
                    .and_then(|v| v.get(fi))
                    .and_then(Option::as_ref)
                    .map(|s| s.named().swap_remove(si).1)
            };
            if stat == "count" {
                let mut lb = ListBuilder::new(Int64Builder::new());
                for e in 0..b.num_rows() {
                    if let Some(s) = per_episode
                        .get(e)
                        .and_then(|v| v.get(fi))
                        .and_then(Option::as_ref)
                    {
                        lb.values().append_value(s.count as i64);
                    }
                    lb.append(true);
                }
                fields.push(list(&name, DataType::Int64));
                cols.push(Arc::new(lb.finish()));
            } else {
                let mut lb = ListBuilder::new(Float64Builder::new());
                for e in 0..b.num_rows() {
                    lb.values().append_slice(&values(e).unwrap_or_default());
                    lb.append(true);
                }
                fields.push(list(&name, DataType::Float64));
                cols.push(Arc::new(lb.finish()));
            }
        }
    }
    RecordBatch::try_new(Arc::new(Schema::new(fields)), cols).map_err(|e| e.to_string())
}
