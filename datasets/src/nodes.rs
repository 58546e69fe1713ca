//! The search-tree table (`meta/nodes/`): one row per node of every search.

use std::path::Path;
use std::sync::Arc;

use arrow_array::builder::{ListBuilder, StringBuilder, UInt64Builder};
use arrow_array::{
    Array, ArrayRef, BooleanArray, Float64Array, Int64Array, RecordBatch, StringArray, UInt32Array,
    UInt64Array,
};
use arrow_schema::{DataType, Field, Schema};
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;

/// One node as the table stores it.
#[derive(Clone, Debug, PartialEq)]
pub struct NodeRow {
    /// The search (task and seed).
    pub search_id: String,
    /// The task (`scene/variation/goal`).
    pub task: String,
    /// Node index in its search.
    pub node_id: u64,
    /// Parent node (none for roots).
    pub parent: Option<u64>,
    /// Second parent of a crossover.
    pub other_parent: Option<u64>,
    /// The earlier node with the same program, whose evaluation this one reuses.
    pub repeat_of: Option<u64>,
    /// Inspirations shown, best last.
    pub inspirations: Vec<u64>,
    /// Island now.
    pub island: u32,
    /// Island of birth.
    pub born_on: u32,
    /// Generation.
    pub generation: u32,
    /// root, diff, full or crossover.
    pub mutation: String,
    /// The program.
    pub program: String,
    /// Score.
    pub score: f64,
    /// Band name.
    pub band: String,
    /// Feedback text.
    pub feedback: String,
    /// Valid (feasible and TO converged).
    pub valid: bool,
    /// Kinematically feasible.
    pub feasible: bool,
    /// Modes of the expanded plan.
    pub modes: Option<u64>,
    /// TO cost.
    pub cost: Option<f64>,
    /// Children.
    pub offspring: u32,
    /// Backend model.
    pub model: String,
    /// LLM calls.
    pub calls: u32,
    /// Prompt tokens.
    pub input_tokens: u64,
    /// Reply tokens.
    pub output_tokens: u64,
    /// LLM cost, USD.
    pub cost_usd: f64,
    /// Largest similarity to its island at proposal time.
    pub similarity: Option<f64>,
    /// Notes (retries, rejections, reuse).
    pub notes: Vec<String>,
    /// Seconds from the search's start to insertion.
    pub created_s: f64,
    /// LLM wall time, s.
    pub llm_s: f64,
    /// Evaluation wall time, s.
    pub eval_s: f64,
}

fn schema() -> Schema {
    let list = |name: &str, item: DataType| {
        Field::new(
            name,
            DataType::List(Arc::new(Field::new("item", item, true))),
            false,
        )
    };
    Schema::new(vec![
        Field::new("search_id", DataType::Utf8, false),
        Field::new("task", DataType::Utf8, false),
        Field::new("node_id", DataType::UInt64, false),
        Field::new("parent", DataType::Int64, true),
        Field::new("other_parent", DataType::Int64, true),
        Field::new("repeat_of", DataType::Int64, true),
        list("inspirations", DataType::UInt64),
        Field::new("island", DataType::UInt32, false),
        Field::new("born_on", DataType::UInt32, false),
        Field::new("generation", DataType::UInt32, false),
        Field::new("mutation", DataType::Utf8, false),
        Field::new("program", DataType::Utf8, false),
        Field::new("score", DataType::Float64, false),
        Field::new("band", DataType::Utf8, false),
        Field::new("feedback", DataType::Utf8, false),
        Field::new("valid", DataType::Boolean, false),
        Field::new("feasible", DataType::Boolean, false),
        Field::new("modes", DataType::Int64, true),
        Field::new("cost", DataType::Float64, true),
        Field::new("offspring", DataType::UInt32, false),
        Field::new("model", DataType::Utf8, false),
        Field::new("calls", DataType::UInt32, false),
        Field::new("input_tokens", DataType::UInt64, false),
        Field::new("output_tokens", DataType::UInt64, false),
        Field::new("cost_usd", DataType::Float64, false),
        Field::new("similarity", DataType::Float64, true),
        list("notes", DataType::Utf8),
        Field::new("created_s", DataType::Float64, false),
        Field::new("llm_s", DataType::Float64, false),
        Field::new("eval_s", DataType::Float64, false),
    ])
}

fn strings(rows: &[NodeRow], f: impl Fn(&NodeRow) -> &str) -> ArrayRef {
    Arc::new(StringArray::from_iter_values(rows.iter().map(f)))
}

fn f64s(rows: &[NodeRow], f: impl Fn(&NodeRow) -> Option<f64>) -> ArrayRef {
    Arc::new(Float64Array::from_iter(rows.iter().map(f)))
}

fn u32s(rows: &[NodeRow], f: impl Fn(&NodeRow) -> u32) -> ArrayRef {
    Arc::new(UInt32Array::from_iter_values(rows.iter().map(f)))
}

fn ids(rows: &[NodeRow], f: impl Fn(&NodeRow) -> Option<u64>) -> ArrayRef {
    Arc::new(Int64Array::from_iter(
        rows.iter().map(|r| f(r).map(|x| x as i64)),
    ))
}

fn string_lists(rows: &[NodeRow], f: impl Fn(&NodeRow) -> Vec<String>) -> ArrayRef {
    let mut b = ListBuilder::new(StringBuilder::new());
    for r in rows {
        for s in f(r) {
            b.values().append_value(s);
        }
        b.append(true);
    }
    Arc::new(b.finish())
}

/// The rows as one record batch.
pub fn batch(rows: &[NodeRow]) -> Result<RecordBatch, String> {
    let cols: Vec<ArrayRef> = vec![
        strings(rows, |r| &r.search_id),
        strings(rows, |r| &r.task),
        Arc::new(UInt64Array::from_iter_values(
            rows.iter().map(|r| r.node_id),
        )),
        ids(rows, |r| r.parent),
        ids(rows, |r| r.other_parent),
        ids(rows, |r| r.repeat_of),
        {
            let mut b = ListBuilder::new(UInt64Builder::new());
            for r in rows {
                b.values().append_slice(&r.inspirations);
                b.append(true);
            }
            Arc::new(b.finish())
        },
        u32s(rows, |r| r.island),
        u32s(rows, |r| r.born_on),
        u32s(rows, |r| r.generation),
        strings(rows, |r| &r.mutation),
        strings(rows, |r| &r.program),
        f64s(rows, |r| Some(r.score)),
        strings(rows, |r| &r.band),
        strings(rows, |r| &r.feedback),
        Arc::new(BooleanArray::from_iter(rows.iter().map(|r| Some(r.valid)))),
        Arc::new(BooleanArray::from_iter(
            rows.iter().map(|r| Some(r.feasible)),
        )),
        ids(rows, |r| r.modes),
        f64s(rows, |r| r.cost),
        u32s(rows, |r| r.offspring),
        strings(rows, |r| &r.model),
        u32s(rows, |r| r.calls),
        Arc::new(UInt64Array::from_iter_values(
            rows.iter().map(|r| r.input_tokens),
        )),
        Arc::new(UInt64Array::from_iter_values(
            rows.iter().map(|r| r.output_tokens),
        )),
        f64s(rows, |r| Some(r.cost_usd)),
        f64s(rows, |r| r.similarity),
        string_lists(rows, |r| r.notes.clone()),
        f64s(rows, |r| Some(r.created_s)),
        f64s(rows, |r| Some(r.llm_s)),
        f64s(rows, |r| Some(r.eval_s)),
    ];
    RecordBatch::try_new(Arc::new(schema()), cols).map_err(|e| e.to_string())
}

/// Writes `rows` to a Parquet file at `path`, atomically (temporary file, then rename).
pub fn write(path: &Path, rows: &[NodeRow]) -> Result<(), String> {
    let b = batch(rows)?;
    crate::io::write_parquet(path, b.schema(), &[b])
}

/// The columns of a row that readers of a search tree count by.
#[derive(Clone, Debug, PartialEq)]
pub struct Summary {
    /// The search.
    pub search_id: String,
    /// The node.
    pub node_id: u64,
    /// Its parent, `None` for a root.
    pub parent: Option<u64>,
    /// The earlier node whose program it repeats (not evaluated again), if any.
    pub repeat_of: Option<u64>,
    /// Score.
    pub score: f64,
    /// Band.
    pub band: String,
    /// Program text.
    pub program: String,
    /// The island the node lives on.
    pub island: u32,
}

impl Summary {
    /// An evaluated child: not a root (the scene's start), not a repeat.
    pub fn evaluated(&self) -> bool {
        self.parent.is_some() && self.repeat_of.is_none()
    }
}

/// Reads the `Summary` columns back, for checks.
pub fn read_summary(path: &Path) -> Result<Vec<Summary>, String> {
    let err = |e: &dyn std::fmt::Display| format!("{}: {e}", path.display());
    let file = std::fs::File::open(path).map_err(|e| err(&e))?;
    let reader = ParquetRecordBatchReaderBuilder::try_new(file)
        .map_err(|e| err(&e))?
        .build()
        .map_err(|e| err(&e))?;
    let mut out = Vec::new();
    for b in reader {
        let b = b.map_err(|e| err(&e))?;
        let col = |name: &str| {
            b.column_by_name(name)
                .cloned()
                .ok_or_else(|| err(&format!("no column {name}")))
        };
        let (sid, nid, par, rep, sc, band, prog, isl) = (
            col("search_id")?,
            col("node_id")?,
            col("parent")?,
            col("repeat_of")?,
            col("score")?,
            col("band")?,
            col("program")?,
            col("island")?,
        );
        let bad = || err(&"unexpected column type");
        let sid = sid.as_any().downcast_ref::<StringArray>().ok_or_else(bad)?;
        let nid = nid.as_any().downcast_ref::<UInt64Array>().ok_or_else(bad)?;
        let par = par.as_any().downcast_ref::<Int64Array>().ok_or_else(bad)?;
        let rep = rep.as_any().downcast_ref::<Int64Array>().ok_or_else(bad)?;
        let sc = sc.as_any().downcast_ref::<Float64Array>().ok_or_else(bad)?;
        let band = band
            .as_any()
            .downcast_ref::<StringArray>()
            .ok_or_else(bad)?;
        let prog = prog
            .as_any()
            .downcast_ref::<StringArray>()
            .ok_or_else(bad)?;
        let isl = isl.as_any().downcast_ref::<UInt32Array>().ok_or_else(bad)?;
        for i in 0..b.num_rows() {
            out.push(Summary {
                search_id: sid.value(i).to_string(),
                node_id: nid.value(i),
                parent: (!par.is_null(i)).then(|| par.value(i) as u64),
                repeat_of: (!rep.is_null(i)).then(|| rep.value(i) as u64),
                score: sc.value(i),
                band: band.value(i).to_string(),
                program: prog.value(i).to_string(),
                island: isl.value(i),
            });
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(id: u64, parent: Option<u64>) -> NodeRow {
        NodeRow {
            search_id: "s".into(),
            task: "t/default/g".into(),
            node_id: id,
            parent,
            other_parent: None,
            repeat_of: None,
            inspirations: vec![0, 1],
            island: 0,
            born_on: 0,
            generation: parent.map_or(0, |_| 1),
            mutation: "diff".into(),
            program: format!("walk(plan, {id})\n"),
            score: 1.25,
            band: "ik".into(),
            feedback: "band ik".into(),
            valid: false,
            feasible: false,
            modes: Some(7),
            cost: None,
            offspring: 0,
            model: "m".into(),
            calls: 1,
            input_tokens: 10,
            output_tokens: 20,
            cost_usd: 0.0,
            similarity: Some(0.5),
            notes: vec!["1 patch applied".into()],
            created_s: 1.0,
            llm_s: 0.1,
            eval_s: 0.2,
        }
    }

    #[test]
    fn rows_round_trip_through_parquet() {
        let dir = std::env::temp_dir().join(format!("md-nodes-{}", std::process::id()));
        let path = dir.join("meta/nodes/file.parquet");
        let mut rows = vec![row(0, None), row(1, Some(0)), row(2, Some(1))];
        rows[2].repeat_of = Some(1);
        write(&path, &rows).unwrap();
        let back = read_summary(&path).unwrap();
        assert_eq!(back.len(), 3);
        assert_eq!(
            back[2],
            Summary {
                search_id: "s".into(),
                node_id: 2,
                parent: Some(1),
                repeat_of: Some(1),
                score: 1.25,
                band: "ik".into(),
                program: "walk(plan, 2)\n".into(),
                island: rows[2].island,
            }
        );
        assert_eq!(back[0].parent, None);
        assert!(back[1].evaluated() && !back[0].evaluated() && !back[2].evaluated());
        assert!(!path.with_file_name(".file.parquet.tmp").exists());
        let _ = std::fs::remove_dir_all(dir);
    }
}
