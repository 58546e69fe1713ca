//! The frame table (`data/…parquet`): one row per 50 Hz frame of every episode, in the columns
//! of DESIGN.md section 9. Multi-dimensional features are nested fixed-size lists (a `[30, 3]`
//! feature is 30 lists of 3); the per-object columns are variable-length lists, as scenes have
//! different objects (their names are per episode, in `meta/episodes`).

use std::sync::Arc;

use arrow_array::builder::{BooleanBuilder, FixedSizeListBuilder, Float64Builder, ListBuilder};
use arrow_array::cast::AsArray;
use arrow_array::types::{Float32Type, Float64Type, Int64Type};
use arrow_array::{Array, ArrayRef, Float32Array, Int64Array, RecordBatch};
use arrow_schema::{DataType, Field, Schema, SchemaRef};
use serde_json::{Value, json};

use solver::to::Trajectory;

/// The contact channels of the `contact` and `contact_force_w` columns, in order.
pub const CONTACTS: [&str; 4] = ["left_foot", "right_foot", "left_palm", "right_palm"];

fn fsl(item: DataType, n: usize) -> DataType {
    DataType::FixedSizeList(Arc::new(Field::new("item", item, false)), n as i32)
}

fn f64v(n: usize) -> DataType {
    fsl(DataType::Float64, n)
}

fn f64m(rows: usize, n: usize) -> DataType {
    fsl(f64v(n), rows)
}

fn list_of(item: DataType) -> DataType {
    DataType::List(Arc::new(Field::new("item", item, false)))
}

/// The table's schema for `joints` joints and `bodies` bodies.
pub fn schema(joints: usize, bodies: usize) -> SchemaRef {
    let f = |name: &str, t: DataType| Field::new(name, t, false);
    Arc::new(Schema::new(vec![
        f("timestamp", DataType::Float32),
        f("frame_index", DataType::Int64),
        f("episode_index", DataType::Int64),
        f("index", DataType::Int64),
        f("task_index", DataType::Int64),
        f("root_pos_w", f64v(3)),
        f("root_quat_w", f64v(4)),
        f("joint_pos", f64v(joints)),
        f("joint_vel", f64v(joints)),
        f("root_lin_vel_w", f64v(3)),
        f("root_ang_vel_w", f64v(3)),
        f("body_pos_w", f64m(bodies, 3)),
        f("body_quat_w", f64m(bodies, 4)),
        f("body_lin_vel_w", f64m(bodies, 3)),
        f("body_ang_vel_w", f64m(bodies, 3)),
        f("contact", fsl(DataType::Boolean, 4)),
        f("contact_force_w", f64m(4, 3)),
        f("object_pos_w", list_of(f64v(3))),
        f("object_quat_w", list_of(f64v(4))),
        f("mode_index", DataType::Int64),
    ]))
}

/// The `features` object of `meta/info.json` (dtype, shape, names) for the schema.
pub fn features(joint_names: &[String], body_names: &[String]) -> Value {
    let (nj, nb) = (joint_names.len(), body_names.len());
    let xyz = json!(["x", "y", "z"]);
    let wxyz = json!(["w", "x", "y", "z"]);
    let scalar = |dtype: &str| json!({"dtype": dtype, "shape": [1], "names": null});
    let vec =
        |shape: Value, names: Value| json!({"dtype": "float64", "shape": shape, "names": names});
    let per_body = |axes: &Value| json!({"body": body_names, "axis": axes});
    json!({
        "timestamp": scalar("float32"),
        "frame_index": scalar("int64"),
        "episode_index": scalar("int64"),
        "index": scalar("int64"),
        "task_index": scalar("int64"),
        "root_pos_w": vec(json!([3]), xyz.clone()),
        "root_quat_w": vec(json!([4]), wxyz.clone()),
        "joint_pos": vec(json!([nj]), json!(joint_names)),
        "joint_vel": vec(json!([nj]), json!(joint_names)),
        "root_lin_vel_w": vec(json!([3]), xyz.clone()),
        "root_ang_vel_w": vec(json!([3]), xyz.clone()),
        "body_pos_w": vec(json!([nb, 3]), per_body(&xyz)),
        "body_quat_w": vec(json!([nb, 4]), per_body(&wxyz)),
        "body_lin_vel_w": vec(json!([nb, 3]), per_body(&xyz)),
        "body_ang_vel_w": vec(json!([nb, 3]), per_body(&xyz)),
        "contact": {"dtype": "bool", "shape": [4], "names": CONTACTS},
        "contact_force_w": vec(json!([4, 3]), json!({"contact": CONTACTS, "axis": xyz})),
        // One entry per movable object of the episode's scene (names in meta/episodes).
        "object_pos_w": vec(json!([null, 3]), json!({"object": "meta/episodes objects", "axis": xyz})),
        "object_quat_w": vec(json!([null, 4]), json!({"object": "meta/episodes objects", "axis": wxyz})),
        "mode_index": scalar("int64"),
    })
}

/// A builder of fixed-size float64 lists of `len`.
fn row_builder(len: usize) -> FixedSizeListBuilder<Float64Builder> {
    FixedSizeListBuilder::new(Float64Builder::new(), len as i32).with_field(Arc::new(Field::new(
        "item",
        DataType::Float64,
        false,
    )))
}

fn push_rows(b: &mut FixedSizeListBuilder<Float64Builder>, rows: Vec<&[f64]>) {
    for row in rows {
        b.values().append_slice(row);
        b.append(true);
    }
}

/// The frames of one episode as a record batch: `episode_index`, `task_index` and the global
/// `index` of its first frame as given.
pub fn batch(
    tr: &Trajectory,
    episode_index: i64,
    task_index: i64,
    first_index: i64,
) -> Result<RecordBatch, String> {
    let n = tr.frames.len();
    let (nj, nb) = (tr.joint_names.len(), tr.body_names.len());
    for f in &tr.frames {
        if f.joint_pos.len() != nj || f.joint_vel.len() != nj || f.body_pos.len() != nb {
            return Err(format!(
                "a frame at {:.3} s has {} joints and {} bodies, the trajectory {nj} and {nb}",
                f.t,
                f.joint_pos.len(),
                f.body_pos.len()
            ));
        }
    }
    let ints = |g: &dyn Fn(usize) -> i64| -> ArrayRef {
        Arc::new(Int64Array::from_iter_values((0..n).map(g)))
    };
    let vecs = |len: usize, g: &dyn Fn(&solver::to::Frame, &mut Float64Builder)| -> ArrayRef {
        let mut b = row_builder(len);
        for f in &tr.frames {
            g(f, b.values());
            b.append(true);
        }
        Arc::new(b.finish())
    };
    // `[rows, len]` per frame, fixed (`mats`) or variable (`lists`) in the number of rows.
    let mats =
        |rows: usize, len: usize, g: &dyn Fn(&solver::to::Frame) -> Vec<&[f64]>| -> ArrayRef {
            let mut b = FixedSizeListBuilder::new(row_builder(len), rows as i32)
                .with_field(Arc::new(Field::new("item", f64v(len), false)));
            for f in &tr.frames {
                push_rows(b.values(), g(f));
                b.append(true);
            }
            Arc::new(b.finish())
        };
    let lists = |len: usize, g: &dyn Fn(&solver::to::Frame) -> Vec<&[f64]>| -> ArrayRef {
        let mut b = ListBuilder::new(row_builder(len)).with_field(Arc::new(Field::new(
            "item",
            f64v(len),
            false,
        )));
        for f in &tr.frames {
            push_rows(b.values(), g(f));
            b.append(true);
        }
        Arc::new(b.finish())
    };
    let contact: ArrayRef = {
        let mut b = FixedSizeListBuilder::new(BooleanBuilder::new(), 4)
            .with_field(Arc::new(Field::new("item", DataType::Boolean, false)));
        for f in &tr.frames {
            b.values().append_slice(&f.contact);
            b.append(true);
        }
        Arc::new(b.finish())
    };
    let cols: Vec<ArrayRef> = vec![
        // float32 timestamps, as LeRobot has them; i / fps is exact to float32's precision.
        Arc::new(Float32Array::from_iter_values(
            (0..n).map(|i| (i as f64 / tr.fps) as f32),
        )),
        ints(&|i| i as i64),
        ints(&|_| episode_index),
        ints(&|i| first_index + i as i64),
        ints(&|_| task_index),
        vecs(3, &|f, b| b.append_slice(&f.root_pos)),
        vecs(4, &|f, b| b.append_slice(&f.root_quat_wxyz)),
        vecs(nj, &|f, b| b.append_slice(&f.joint_pos)),
        vecs(nj, &|f, b| b.append_slice(&f.joint_vel)),
        vecs(3, &|f, b| b.append_slice(&f.root_lin_vel)),
        vecs(3, &|f, b| b.append_slice(&f.root_ang_vel)),
        mats(nb, 3, &|f| f.body_pos.iter().map(|x| &x[..]).collect()),
        mats(nb, 4, &|f| {
            f.body_quat_wxyz.iter().map(|x| &x[..]).collect()
        }),
        mats(nb, 3, &|f| f.body_lin_vel.iter().map(|x| &x[..]).collect()),
        mats(nb, 3, &|f| f.body_ang_vel.iter().map(|x| &x[..]).collect()),
        contact,
        mats(4, 3, &|f| f.contact_force.iter().map(|x| &x[..]).collect()),
        lists(3, &|f| f.object_pos.iter().map(|x| &x[..]).collect()),
        lists(4, &|f| f.object_quat_wxyz.iter().map(|x| &x[..]).collect()),
        ints(&|i| tr.frames[i].mode as i64),
    ];
    RecordBatch::try_new(schema(nj, nb), cols).map_err(|e| e.to_string())
}

/// A column of `b` flattened to its float64 leaves, row-major (`rows × width`), with the width.
pub fn f64_column(b: &RecordBatch, name: &str) -> Result<(Vec<f64>, usize), String> {
    let col = b
        .column_by_name(name)
        .ok_or_else(|| format!("the frame table has no column {name}"))?;
    let mut a: ArrayRef = col.clone();
    let mut width = 1usize;
    loop {
        match a.data_type() {
            DataType::FixedSizeList(_, k) => {
                width *= *k as usize;
                let l = a.as_fixed_size_list().clone();
                let off = l.offset() * (*k as usize);
                let len = l.len() * (*k as usize);
                a = l.values().slice(off, len);
            }
            DataType::Float64 => {
                let v = a.as_primitive::<Float64Type>();
                return Ok((v.values().to_vec(), width));
            }
            DataType::Float32 => {
                let v = a.as_primitive::<Float32Type>();
                return Ok((v.values().iter().map(|&x| x as f64).collect(), width));
            }
            DataType::Int64 => {
                let v = a.as_primitive::<Int64Type>();
                return Ok((v.values().iter().map(|&x| x as f64).collect(), width));
            }
            t => {
                return Err(format!(
                    "column {name}: {t} is not a fixed-size float column"
                ));
            }
        }
    }
}

/// A variable-length per-object column (`object_pos_w`, `object_quat_w`): per row, the
/// objects' values flattened.
pub fn object_column(b: &RecordBatch, name: &str) -> Result<Vec<Vec<f64>>, String> {
    let col = b
        .column_by_name(name)
        .ok_or_else(|| format!("the frame table has no column {name}"))?;
    let l = col
        .as_list_opt::<i32>()
        .ok_or_else(|| format!("column {name} is not a list"))?;
    (0..l.len())
        .map(|i| {
            let row = l.value(i);
            let inner = row
                .as_fixed_size_list_opt()
                .ok_or_else(|| format!("column {name} does not hold fixed-size lists"))?;
            let k = inner.value_length() as usize;
            let v = inner.values().slice(inner.offset() * k, inner.len() * k);
            let v = v
                .as_primitive_opt::<Float64Type>()
                .ok_or_else(|| format!("column {name} is not float64"))?;
            Ok(v.values().to_vec())
        })
        .collect()
}

/// The `contact` column: per row, the four flags.
pub fn contact_column(b: &RecordBatch) -> Result<Vec<[bool; 4]>, String> {
    let col = b
        .column_by_name("contact")
        .ok_or("the frame table has no column contact")?;
    let l = col
        .as_fixed_size_list_opt()
        .ok_or("column contact is not a fixed-size list")?;
    let v = l.values().slice(l.offset() * 4, l.len() * 4);
    let v = v.as_boolean_opt().ok_or("column contact is not boolean")?;
    Ok((0..l.len())
        .map(|i| std::array::from_fn(|c| v.value(4 * i + c)))
        .collect())
}
