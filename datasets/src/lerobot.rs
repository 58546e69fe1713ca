//! The dataset directory in the LeRobot v3.0 layout, built from per-unit staging files.
//!
//! A sweep unit (task, variation, seed) writes its episodes once, when its search is done, to
//! `units/<unit>/frames.parquet` and then `units/<unit>/unit.json` (the marker that the unit is
//! finished). [`finalize`] rebuilds the LeRobot files from every finished unit, in unit order:
//! `data/chunk-CCC/file-FFF.parquet`, `meta/episodes/chunk-000/file-000.parquet`,
//! `meta/tasks.parquet`, `meta/info.json`, `meta/stats.json`, the robot sidecar
//! `meta/robot.json` and `meta/manifest.json`. Episode and frame indices are therefore
//! contiguous and depend only on the set of finished units: shards that write into one
//! directory (each finalizing under a lock when it ends) and a resumed sweep give the same
//! files as one uninterrupted run.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_array::cast::AsArray;
use arrow_array::types::Int64Type;
use arrow_array::{ArrayRef, Int64Array, RecordBatch, StringArray};
use arrow_schema::{DataType, Field, Schema};
use serde::{Deserialize, Serialize};
use serde_json::{Value, json};

use solver::to::Trajectory;

use crate::episodes::{self, EpisodeMeta, Placement};
use crate::io::{Lock, ParquetOut, read_parquet, write_atomic, write_parquet};
use crate::stats::{Aggregate, FeatureStats};
use crate::{distinct, frames};

/// Version of the dataset layout and writer, recorded per episode and in the manifest.
pub const DATASET_VERSION: &str = concat!("motiondisco-dataset/", env!("CARGO_PKG_VERSION"));

/// LeRobot's default data file size, MB (`DEFAULT_DATA_FILE_SIZE_IN_MB`).
pub const DATA_FILE_SIZE_IN_MB: u64 = 100;

/// LeRobot's default video file size, MB (`DEFAULT_VIDEO_FILE_SIZE_IN_MB`).
pub const VIDEO_FILE_SIZE_IN_MB: u64 = 200;

/// LeRobot's files per chunk directory.
pub const CHUNK_SIZE: usize = 1000;

/// A data file is closed after the episode that takes it past this many frames (about
/// 100 MB, LeRobot's default file size, at roughly 1 kB per compressed frame).
pub const FRAMES_PER_FILE: usize = 100_000;

/// The robot sidecar (`meta/robot.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RobotInfo {
    /// Model id.
    pub model_id: String,
    /// SHA-256 of the model files (URDF, then the side file).
    pub model_sha256: String,
    /// Joint names, in the order of `joint_pos` and `joint_vel`.
    pub joint_names: Vec<String>,
    /// Body names, in the order of the `body_*` columns.
    pub body_names: Vec<String>,
    /// Per joint (same order), the body it moves.
    pub joint_child_body: Vec<String>,
    /// Per joint, the lower position limit, rad.
    pub joint_lower: Vec<f64>,
    /// Per joint, the upper position limit, rad.
    pub joint_upper: Vec<f64>,
    /// Per joint, the velocity limit, rad/s.
    pub joint_velocity_limit: Vec<f64>,
    /// Quaternion component order of every quaternion column.
    pub quaternion_order: String,
    /// Gravity, world, m/s².
    pub gravity: [f64; 3],
    /// Frames per second.
    pub fps: f64,
}

/// One finished unit's marker (`units/<unit>/unit.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct UnitRecord {
    /// The unit's index in the sweep.
    pub unit: u64,
    /// Task id.
    pub task_id: String,
    /// Seed.
    pub seed: u64,
    /// The search id.
    pub search_id: String,
    /// The robot the frames are of.
    pub robot: RobotInfo,
    /// Its episodes, in the order of their frames in `frames.parquet`.
    pub episodes: Vec<EpisodeMeta>,
    /// Frames per episode.
    pub lengths: Vec<usize>,
    /// Search wall time, s.
    pub search_s: f64,
    /// Nodes of the search.
    pub nodes: u64,
    /// Valid nodes of the search.
    pub valid_nodes: u64,
}

/// The staging directory of unit `unit`.
pub fn unit_dir(dir: &Path, unit: u64) -> PathBuf {
    dir.join("units").join(format!("u{unit:06}"))
}

/// Whether unit `unit` has been written.
pub fn unit_done(dir: &Path, unit: u64) -> bool {
    unit_dir(dir, unit).join("unit.json").exists()
}

/// Writes a finished unit: its frames, then its marker (so that a kill in between leaves the
/// unit unfinished, never half-recorded).
pub fn write_unit(
    dir: &Path,
    mut record: UnitRecord,
    trajectories: &[&Trajectory],
) -> Result<(), String> {
    if record.episodes.len() != trajectories.len() {
        return Err(format!(
            "unit {}: {} episodes and {} trajectories",
            record.unit,
            record.episodes.len(),
            trajectories.len()
        ));
    }
    let ud = unit_dir(dir, record.unit);
    let (nj, nb) = (
        record.robot.joint_names.len(),
        record.robot.body_names.len(),
    );
    let mut batches = Vec::with_capacity(trajectories.len());
    for (k, tr) in trajectories.iter().enumerate() {
        if tr.joint_names != record.robot.joint_names || tr.body_names != record.robot.body_names {
            return Err(format!(
                "unit {}: episode {k} names other joints or bodies than the robot sidecar",
                record.unit
            ));
        }
        batches.push(frames::batch(tr, k as i64, 0, 0)?);
    }
    record.lengths = trajectories.iter().map(|t| t.frames.len()).collect();
    write_parquet(&ud.join("frames.parquet"), frames::schema(nj, nb), &batches)?;
    let text = serde_json::to_string_pretty(&record).map_err(|e| e.to_string())?;
    write_atomic(&ud.join("unit.json"), text.as_bytes())
}

/// Every finished unit under `dir`, in unit order.
pub fn read_units(dir: &Path) -> Result<Vec<UnitRecord>, String> {
    let root = dir.join("units");
    let mut out = Vec::new();
    let entries = match std::fs::read_dir(&root) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(out),
        Err(e) => return Err(format!("{}: {e}", root.display())),
    };
    for e in entries {
        let e = e.map_err(|e| format!("{}: {e}", root.display()))?;
        let marker = e.path().join("unit.json");
        if !marker.exists() {
            continue; // a unit still running, or killed before its marker
        }
        let text =
            std::fs::read_to_string(&marker).map_err(|e| format!("{}: {e}", marker.display()))?;
        let r: UnitRecord =
            serde_json::from_str(&text).map_err(|e| format!("{}: {e}", marker.display()))?;
        out.push(r);
    }
    out.sort_by_key(|r| r.unit);
    Ok(out)
}

/// What [`finalize`] wrote.
#[derive(Clone, Debug, PartialEq)]
pub struct Totals {
    /// Finished units.
    pub units: usize,
    /// Episodes.
    pub episodes: usize,
    /// Frames.
    pub frames: usize,
    /// Tasks (distinct task strings).
    pub tasks: usize,
    /// Episodes of the units not stored because an earlier one of the same task has the same
    /// trajectory hash (their nodes are in its `source_nodes`).
    pub duplicates: usize,
}

/// The sweep-level facts the manifest records besides the finished units.
#[derive(Clone, Debug)]
pub struct SweepInfo {
    /// The sweep configuration, as given.
    pub config: String,
    /// Units in the whole sweep (all shards).
    pub units_total: usize,
    /// Versions (`motiondisco`, `solver`, ...).
    pub versions: BTreeMap<String, String>,
}

/// The data file `file` of chunk `chunk` (LeRobot's `data_path` template).
fn data_file(dir: &Path, chunk: i64, file: i64) -> PathBuf {
    dir.join(format!("data/chunk-{chunk:03}/file-{file:03}.parquet"))
}

/// The path, chunk and file index of the `file`-th data file.
fn data_path(dir: &Path, file: usize) -> (PathBuf, i64, i64) {
    let (c, f) = ((file / CHUNK_SIZE) as i64, (file % CHUNK_SIZE) as i64);
    (data_file(dir, c, f), c, f)
}

/// `batches` cut into one list of slices per episode, by their `episode_index` column (an
/// episode's rows are contiguous): one pass over the rows, whatever the number of episodes.
fn by_episode(
    batches: &[RecordBatch],
    what: &dyn Fn() -> String,
) -> Result<BTreeMap<i64, Vec<RecordBatch>>, String> {
    let mut out: BTreeMap<i64, Vec<RecordBatch>> = BTreeMap::new();
    for b in batches {
        let ep = b
            .column_by_name("episode_index")
            .and_then(|c| c.as_primitive_opt::<Int64Type>())
            .ok_or_else(|| format!("{}: frames without episode_index", what()))?;
        let mut lo = 0;
        while lo < b.num_rows() {
            let e = ep.value(lo);
            let hi = (lo..b.num_rows())
                .find(|&i| ep.value(i) != e)
                .unwrap_or(b.num_rows());
            out.entry(e).or_default().push(b.slice(lo, hi - lo));
            lo = hi;
        }
    }
    Ok(out)
}

/// Rebuilds the LeRobot files of `dir` from its finished units (under `meta/.lock`).
pub fn finalize(dir: &Path, sweep: &SweepInfo) -> Result<Totals, String> {
    let _lock = Lock::acquire(&dir.join("meta").join(".lock"))?;
    let units = read_units(dir)?;
    let robot = units.first().map(|u| u.robot.clone());
    if let Some(r) = &robot
        && let Some(u) = units.iter().find(|u| u.robot != *r)
    {
        return Err(format!(
            "unit {} ({}) was written for another robot or frame rate than unit {}",
            u.unit, u.task_id, units[0].unit
        ));
    }
    let (nj, nb) = robot
        .as_ref()
        .map_or((0, 0), |r| (r.joint_names.len(), r.body_names.len()));
    let mut tasks: Vec<String> = Vec::new();
    let mut placed: Vec<(EpisodeMeta, Placement)> = Vec::new();
    // LeRobot's statistics of every column that has them, per episode and aggregated.
    let stat_columns: Vec<(&str, usize)> = frames::columns(nj, nb)
        .into_iter()
        .filter_map(|(n, kind)| Some((n, kind.stat_channels()?)))
        .collect();
    let mut episode_stats: Vec<Vec<Option<FeatureStats>>> = Vec::new();
    let mut aggregates: Vec<Aggregate> = vec![Aggregate::default(); stat_columns.len()];
    // (task id, trajectory hash) -> index into `placed`: a repeat is merged, not stored.
    let mut by_hash: HashMap<(String, String), usize> = HashMap::new();
    let mut duplicates = 0usize;
    let mut written: Vec<PathBuf> = Vec::new();
    let mut file = 0usize;
    let mut out: Option<ParquetOut> = None;
    let mut total_frames = 0i64;
    for u in &units {
        let batches = read_parquet(&unit_dir(dir, u.unit).join("frames.parquet"))?;
        let mut parts = by_episode(&batches, &|| format!("unit {}", u.unit))?;
        for (k, m) in u.episodes.iter().enumerate() {
            let length = u.lengths.get(k).copied().unwrap_or(0) as i64;
            let episode = parts.remove(&(k as i64)).unwrap_or_default();
            let seen: i64 = episode.iter().map(|b| b.num_rows() as i64).sum();
            if seen != length {
                return Err(format!(
                    "unit {} ({}): episode {k} has {seen} frames, its marker says {length}",
                    u.unit, u.task_id
                ));
            }
            let mut m = m.clone();
            m.trajectory_hash = distinct::trajectory_hash(&episode)?;
            if m.sources.is_empty() {
                m.sources = vec![format!("{}:{}", m.search_id, m.node_id)];
            }
            let key = (m.task_id.clone(), m.trajectory_hash.clone());
            if let Some(&i) = by_hash.get(&key) {
                placed[i].0.sources.extend(m.sources);
                duplicates += 1;
                continue;
            }
            by_hash.insert(key, placed.len());
            let task_index = match tasks.iter().position(|t| *t == m.task) {
                Some(i) => i,
                None => {
                    tasks.push(m.task.clone());
                    tasks.len() - 1
                }
            } as i64;
            if out.as_ref().is_some_and(|o| o.rows() >= FRAMES_PER_FILE) {
                if let Some(o) = out.take() {
                    o.finish()?;
                }
                file += 1;
            }
            let (path, chunk_index, file_index) = data_path(dir, file);
            if out.is_none() {
                out = Some(ParquetOut::create(&path, frames::schema(nj, nb))?);
                written.push(path);
            }
            let ep = Placement {
                episode_index: placed.len() as i64,
                task_index,
                length,
                chunk_index,
                file_index,
                from_index: total_frames,
            };
            placed.push((m, ep));
            total_frames += length;
            let mut values: Vec<Vec<f64>> = vec![Vec::new(); stat_columns.len()];
            for part in episode {
                let fi = part
                    .column_by_name("frame_index")
                    .and_then(|c| c.as_primitive_opt::<Int64Type>())
                    .ok_or_else(|| format!("unit {}: frames without frame_index", u.unit))?
                    .clone();
                let part = reindex(&part, ep.episode_index, ep.task_index, ep.from_index, &fi)?;
                for ((name, _), v) in stat_columns.iter().zip(values.iter_mut()) {
                    v.extend(frames::f64_column(&part, name)?.0);
                }
                if let Some(o) = out.as_mut() {
                    o.write(&part)?;
                }
            }
            let mut row = Vec::with_capacity(stat_columns.len());
            for (((_, channels), v), agg) in stat_columns.iter().zip(&values).zip(&mut aggregates) {
                let st = FeatureStats::of(v, *channels, length as u64);
                if let Some(st) = &st {
                    agg.add(st)?;
                }
                row.push(st);
            }
            episode_stats.push(row);
        }
    }
    if let Some(o) = out.take() {
        o.finish()?;
    }
    remove_stale_data(dir, &written)?;
    let meta = dir.join("meta");
    let names: Vec<&str> = stat_columns.iter().map(|(n, _)| *n).collect();
    let eb = episodes::with_stats(&episodes::batch(&placed)?, &names, &episode_stats)?;
    write_parquet(
        &meta.join("episodes/chunk-000/file-000.parquet"),
        eb.schema(),
        &[eb],
    )?;
    let tasks_schema = tasks_schema();
    let tb = RecordBatch::try_new(
        tasks_schema.clone(),
        vec![
            Arc::new(Int64Array::from_iter_values(0..tasks.len() as i64)) as ArrayRef,
            Arc::new(StringArray::from_iter_values(tasks.iter())) as ArrayRef,
        ],
    )
    .map_err(|e| e.to_string())?;
    write_parquet(&meta.join("tasks.parquet"), tasks_schema, &[tb])?;
    let fps = robot.as_ref().map_or(solver::to::FPS, |r| r.fps);
    let features = robot.as_ref().map_or(json!({}), |r| {
        frames::features(&r.joint_names, &r.body_names)
    });
    // LeRobot reads fps as an integer; a fractional rate is kept as written.
    let fps_json = if fps.fract() == 0.0 && fps.abs() < 1e9 {
        json!(fps as i64)
    } else {
        json!(fps)
    };
    let info = json!({
        "codebase_version": "v3.0",
        "robot_type": "unitree_g1",
        "total_episodes": placed.len(),
        "total_frames": total_frames,
        "total_tasks": tasks.len(),
        "chunks_size": CHUNK_SIZE,
        "data_files_size_in_mb": DATA_FILE_SIZE_IN_MB,
        // No videos are written; these are LeRobot's defaults, which it requires positive.
        "video_files_size_in_mb": VIDEO_FILE_SIZE_IN_MB,
        "fps": fps_json,
        "splits": {"train": format!("0:{}", placed.len())},
        "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
        "video_path": "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4",
        "features": features,
    });
    let mut stats_json = serde_json::Map::new();
    for ((name, _), agg) in stat_columns.iter().zip(&aggregates) {
        if let Some(st) = agg.stats() {
            stats_json.insert((*name).to_string(), st.json());
        }
    }
    let manifest = json!({
        "dataset_version": DATASET_VERSION,
        "versions": sweep.versions,
        "config": sweep.config,
        "units_total": sweep.units_total,
        "units_finished": units.len(),
        "duplicate_episodes_merged": duplicates,
        "units": units.iter().map(|u| json!({
            "unit": u.unit, "task": u.task_id, "seed": u.seed, "search_id": u.search_id,
            "episodes": u.episodes.len(), "nodes": u.nodes, "valid_nodes": u.valid_nodes,
            "search_s": u.search_s,
        })).collect::<Vec<_>>(),
    });
    let pretty = |v: &Value| serde_json::to_string_pretty(v).map_err(|e| e.to_string());
    write_atomic(&meta.join("info.json"), pretty(&info)?.as_bytes())?;
    write_atomic(
        &meta.join("stats.json"),
        pretty(&Value::Object(stats_json))?.as_bytes(),
    )?;
    if let Some(r) = &robot {
        let v = serde_json::to_value(r).map_err(|e| e.to_string())?;
        write_atomic(&meta.join("robot.json"), pretty(&v)?.as_bytes())?;
    }
    write_atomic(&meta.join("manifest.json"), pretty(&manifest)?.as_bytes())?;
    Ok(Totals {
        units: units.len(),
        episodes: placed.len(),
        frames: total_frames as usize,
        tasks: tasks.len(),
        duplicates,
    })
}

/// `meta/tasks.parquet`'s schema: LeRobot reads the file with pandas and looks tasks up by
/// the text in the frame's index (`tasks.loc[text]`, `tasks.iloc[i].name`), so the `pandas`
/// metadata makes the `task` column that index, as pandas writes a frame indexed by task.
fn tasks_schema() -> Arc<Schema> {
    let pandas = json!({
        "index_columns": ["task"],
        "column_indexes": [{"name": null, "field_name": null, "pandas_type": "unicode",
                            "numpy_type": "object", "metadata": {"encoding": "UTF-8"}}],
        "columns": [
            {"name": "task_index", "field_name": "task_index", "pandas_type": "int64",
             "numpy_type": "int64", "metadata": null},
            {"name": "task", "field_name": "task", "pandas_type": "unicode",
             "numpy_type": "object", "metadata": null},
        ],
        "creator": {"library": "motiondisco", "version": env!("CARGO_PKG_VERSION")},
        "pandas_version": "2.2.0",
    });
    Arc::new(Schema::new_with_metadata(
        vec![
            Field::new("task_index", DataType::Int64, false),
            Field::new("task", DataType::Utf8, false),
        ],
        std::collections::HashMap::from([("pandas".to_string(), pandas.to_string())]),
    ))
}

fn reindex(
    b: &RecordBatch,
    episode_index: i64,
    task_index: i64,
    from_index: i64,
    frame_index: &arrow_array::PrimitiveArray<Int64Type>,
) -> Result<RecordBatch, String> {
    let index: ArrayRef = Arc::new(Int64Array::from_iter_values(
        frame_index.values().iter().map(|f| from_index + f),
    ));
    let n = b.num_rows();
    let schema = b.schema();
    let mut cols = b.columns().to_vec();
    for (name, a) in [
        (
            "episode_index",
            Arc::new(Int64Array::from(vec![episode_index; n])) as ArrayRef,
        ),
        (
            "task_index",
            Arc::new(Int64Array::from(vec![task_index; n])) as ArrayRef,
        ),
        ("index", index),
    ] {
        let i = schema
            .index_of(name)
            .map_err(|_| format!("the frame table has no column {name}"))?;
        cols[i] = a;
    }
    RecordBatch::try_new(schema.clone(), cols).map_err(|e| e.to_string())
}

/// Removes data files a previous finalize wrote that this one did not (there are never fewer
/// units, but the packing into files can change).
fn remove_stale_data(dir: &Path, keep: &[PathBuf]) -> Result<(), String> {
    let data = dir.join("data");
    let Ok(chunks) = std::fs::read_dir(&data) else {
        return Ok(());
    };
    for c in chunks.flatten() {
        let Ok(files) = std::fs::read_dir(c.path()) else {
            continue;
        };
        for f in files.flatten() {
            let p = f.path();
            if p.extension().is_some_and(|e| e == "parquet") && !keep.contains(&p) {
                std::fs::remove_file(&p).map_err(|e| format!("{}: {e}", p.display()))?;
            }
        }
    }
    Ok(())
}

/// A finalized dataset, read back.
pub struct Dataset {
    /// The directory.
    pub dir: PathBuf,
    /// `meta/info.json`.
    pub info: Value,
    /// `meta/robot.json` (absent when the dataset has no episode).
    pub robot: Option<RobotInfo>,
    /// Every episode, by episode index.
    pub episodes: Vec<(EpisodeMeta, Placement)>,
}

impl Dataset {
    /// Opens the dataset at `dir`.
    pub fn open(dir: &Path) -> Result<Dataset, String> {
        let meta = dir.join("meta");
        let read =
            |p: &Path| std::fs::read_to_string(p).map_err(|e| format!("{}: {e}", p.display()));
        let info_path = meta.join("info.json");
        let info: Value = serde_json::from_str(&read(&info_path)?)
            .map_err(|e| format!("{}: {e}", info_path.display()))?;
        let robot_path = meta.join("robot.json");
        let robot = if robot_path.exists() {
            Some(
                serde_json::from_str(&read(&robot_path)?)
                    .map_err(|e| format!("{}: {e}", robot_path.display()))?,
            )
        } else {
            None
        };
        let mut episodes = Vec::new();
        for b in read_parquet(&meta.join("episodes/chunk-000/file-000.parquet"))? {
            episodes.extend(episodes::rows(&b)?);
        }
        episodes.sort_by_key(|(_, p)| p.episode_index);
        Ok(Dataset {
            dir: dir.to_path_buf(),
            info,
            robot,
            episodes,
        })
    }

    /// The frames of episode `e` (an index into [`Dataset::episodes`]), as record batches.
    /// To visit every episode, [`Dataset::each_episode`] reads each data file once.
    pub fn frames(&self, e: usize) -> Result<Vec<RecordBatch>, String> {
        let (_, p) = self
            .episodes
            .get(e)
            .ok_or_else(|| format!("no episode {e}"))?;
        let path = self.data_file(p);
        let mut parts = by_episode(&read_parquet(&path)?, &|| path.display().to_string())?;
        checked(&path, p, parts.remove(&p.episode_index))
    }

    /// Calls `f` with every episode's index (into [`Dataset::episodes`]) and frames, in order,
    /// reading each data file once.
    pub fn each_episode(
        &self,
        mut f: impl FnMut(usize, Vec<RecordBatch>) -> Result<(), String>,
    ) -> Result<(), String> {
        let mut open: Option<(PathBuf, BTreeMap<i64, Vec<RecordBatch>>)> = None;
        for (e, (_, p)) in self.episodes.iter().enumerate() {
            let path = self.data_file(p);
            if open.as_ref().is_none_or(|(o, _)| *o != path) {
                let parts = by_episode(&read_parquet(&path)?, &|| path.display().to_string())?;
                open = Some((path.clone(), parts));
            }
            let parts = open.as_mut().and_then(|(_, m)| m.remove(&p.episode_index));
            f(e, checked(&path, p, parts)?)?;
        }
        Ok(())
    }

    fn data_file(&self, p: &Placement) -> PathBuf {
        data_file(&self.dir, p.chunk_index, p.file_index)
    }
}

/// An episode's slices, refused unless they hold as many frames as `meta/episodes` says.
fn checked(
    path: &Path,
    p: &Placement,
    parts: Option<Vec<RecordBatch>>,
) -> Result<Vec<RecordBatch>, String> {
    let out = parts.unwrap_or_default();
    let n: usize = out.iter().map(|b| b.num_rows()).sum();
    if n as i64 != p.length {
        return Err(format!(
            "{}: episode {} has {n} frames, meta/episodes says {}",
            path.display(),
            p.episode_index,
            p.length
        ));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use solver::to::{Frame, Trajectory};

    /// A two-joint, two-body trajectory of `n` frames whose first joint moves as `wave(t)`.
    fn trajectory(n: usize, wave: impl Fn(f64) -> f64) -> Trajectory {
        let frames = (0..n)
            .map(|i| {
                let t = i as f64 / 50.0;
                Frame {
                    t,
                    root_pos: [0.1 * t, 0.0, 0.8],
                    root_quat_wxyz: [1.0, 0.0, 0.0, 0.0],
                    joint_pos: vec![wave(t), -0.5],
                    joint_vel: vec![0.0, 0.0],
                    root_lin_vel: [0.1, 0.0, 0.0],
                    root_ang_vel: [0.0; 3],
                    body_pos: vec![[0.1 * t, 0.0, 0.8], [0.1 * t, 0.1, 0.0]],
                    body_quat_wxyz: vec![[1.0, 0.0, 0.0, 0.0]; 2],
                    body_lin_vel: vec![[0.1, 0.0, 0.0]; 2],
                    body_ang_vel: vec![[0.0; 3]; 2],
                    contact: [i % 2 == 0, true, false, false],
                    contact_force: [[0.0; 3]; 4],
                    object_pos: Vec::new(),
                    object_quat_wxyz: Vec::new(),
                    mode: 0,
                }
            })
            .collect();
        Trajectory {
            fps: 50.0,
            joint_names: vec!["a".into(), "b".into()],
            body_names: vec!["pelvis".into(), "foot".into()],
            object_names: Vec::new(),
            durations: vec![(n - 1) as f64 / 50.0],
            frames,
        }
    }

    fn robot() -> RobotInfo {
        RobotInfo {
            model_id: "test".into(),
            model_sha256: "0".repeat(64),
            joint_names: vec!["a".into(), "b".into()],
            body_names: vec!["pelvis".into(), "foot".into()],
            joint_child_body: vec!["foot".into(), "foot".into()],
            joint_lower: vec![-3.0; 2],
            joint_upper: vec![3.0; 2],
            joint_velocity_limit: vec![10.0; 2],
            quaternion_order: "wxyz".into(),
            gravity: [0.0, 0.0, -9.81],
            fps: 50.0,
        }
    }

    fn meta(unit: u64, node: u64) -> EpisodeMeta {
        EpisodeMeta {
            task_id: "s/default/g".into(),
            scene: "s".into(),
            variation: "default".into(),
            goal: "g".into(),
            task: "reach the goal".into(),
            seed: unit,
            program: "p".into(),
            contact_plan: "{}".into(),
            modes: 1,
            score: 1.0,
            cost: 1.0,
            residual: 0.5,
            jerk: 0.5,
            to_iterations: 1,
            max_violation: 0.0,
            durations: vec![0.38],
            objects: Vec::new(),
            search_id: format!("search{unit}"),
            node_id: node,
            generation: 1,
            backend: "builtin".into(),
            model: String::new(),
            solver_version: "0".into(),
            dataset_version: DATASET_VERSION.into(),
            found_s: 0.0,
            to_s: 0.0,
            unit,
            trajectory_hash: String::new(),
            sources: Vec::new(),
        }
    }

    fn unit(dir: &Path, u: u64, episodes: &[(u64, &Trajectory)]) {
        let record = UnitRecord {
            unit: u,
            task_id: "s/default/g".into(),
            seed: u,
            search_id: format!("search{u}"),
            robot: robot(),
            episodes: episodes.iter().map(|(n, _)| meta(u, *n)).collect(),
            lengths: Vec::new(),
            search_s: 0.0,
            nodes: 3,
            valid_nodes: 2,
        };
        let trs: Vec<&Trajectory> = episodes.iter().map(|(_, t)| *t).collect();
        write_unit(dir, record, &trs).expect("unit written");
    }

    #[test]
    fn a_trajectory_two_seeds_found_is_stored_once_with_both_nodes() {
        let dir = std::env::temp_dir().join(format!("md-lerobot-dedupe-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let a = trajectory(20, |t| t.sin());
        let b = trajectory(20, |t| t.cos());
        // Another seed's copy of `a`, and a motion ten quanta away from it (distinct).
        let a2 = a.clone();
        let c = trajectory(20, |t| t.sin() + 10.0 * distinct::HASH_QUANTUM);
        unit(&dir, 0, &[(4, &a), (7, &b)]);
        unit(&dir, 1, &[(2, &a2), (3, &c)]);
        let sweep = SweepInfo {
            config: String::new(),
            units_total: 2,
            versions: BTreeMap::new(),
        };
        let totals = finalize(&dir, &sweep).expect("finalized");
        assert_eq!(
            (totals.episodes, totals.duplicates, totals.frames),
            (3, 1, 60)
        );
        let ds = Dataset::open(&dir).expect("opens");
        let (first, second) = (&ds.episodes[0].0, &ds.episodes[1].0);
        assert_eq!(first.sources, vec!["search0:4", "search1:2"]);
        assert_eq!(second.sources, vec!["search0:7"]);
        assert_eq!(ds.episodes[2].0.sources, vec!["search1:3"]);
        assert_ne!(first.trajectory_hash, ds.episodes[2].0.trajectory_hash);
        assert_eq!(first.trajectory_hash.len(), 64);

        // LeRobot's statistics: per episode in the episodes table, over the dataset in
        // stats.json, reduced to the last axis (body_pos_w: x, y, z).
        let eb = read_parquet(&dir.join("meta/episodes/chunk-000/file-000.parquet")).expect("read");
        let col = |name: &str| {
            eb[0]
                .column_by_name(name)
                .unwrap_or_else(|| panic!("no column {name}"))
                .as_list::<i32>()
                .value(1)
        };
        let max = col("stats/body_pos_w/max");
        let max = max.as_primitive::<arrow_array::types::Float64Type>();
        // Episode 1 (b): bodies at x = 0.1 t for t up to 19/50 s, y 0 and 0.1, z 0.8 and 0.
        assert_eq!(max.len(), 3);
        assert!((max.value(0) - 0.1 * 19.0 / 50.0).abs() < 1e-12);
        assert_eq!((max.value(1), max.value(2)), (0.1, 0.8));
        let q50 = col("stats/contact/q50");
        // Left foot in contact on even frames, 10 of 20: the inverse-CDF median is 0.
        assert_eq!(
            q50.as_primitive::<arrow_array::types::Float64Type>()
                .value(0),
            0.0
        );
        let stats: Value = serde_json::from_str(
            &std::fs::read_to_string(dir.join("meta/stats.json")).expect("stats"),
        )
        .expect("JSON");
        assert_eq!(
            stats["body_pos_w"]["mean"].as_array().map(Vec::len),
            Some(3)
        );
        assert_eq!(
            stats["observation.state"]["q99"].as_array().map(Vec::len),
            Some(9)
        );
        assert_eq!(stats["joint_pos"]["count"], json!([60]));
        let info: Value = serde_json::from_str(
            &std::fs::read_to_string(dir.join("meta/info.json")).expect("info"),
        )
        .expect("JSON");
        assert_eq!(info["fps"], json!(50));
        assert!(info["video_files_size_in_mb"].as_u64() > Some(0));

        // tasks.parquet: the text, indexed for pandas.
        let file = std::fs::File::open(dir.join("meta/tasks.parquet")).expect("tasks");
        let reader = parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::try_new(file)
            .expect("parquet");
        let pandas: Value = serde_json::from_str(
            reader
                .schema()
                .metadata()
                .get("pandas")
                .expect("pandas metadata"),
        )
        .expect("JSON");
        assert_eq!(pandas["index_columns"], json!(["task"]));
        let _ = std::fs::remove_dir_all(dir);
    }
}
