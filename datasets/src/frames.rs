//! The frame table (`data/…parquet`): one row per 50 Hz frame of every episode, in the columns
//! of DESIGN.md section 9. Multi-dimensional features are nested fixed-size lists (a `[30, 3]`
//! feature is 30 lists of 3); the per-object columns are variable-length lists, as scenes have
//! different objects (their names are per episode, in `meta/episodes`).

use std::sync::Arc;

use arrow_array::builder::{
    BooleanBuilder, FixedSizeListBuilder, Float32Builder, Float64Builder, ListBuilder,
};
use arrow_array::cast::AsArray;
use arrow_array::types::{Float32Type, Float64Type, Int64Type};
use arrow_array::{Array, ArrayRef, Float32Array, Int64Array, RecordBatch};
use arrow_schema::{DataType, Field, Schema, SchemaRef};
use serde_json::{Value, json};

use solver::to::Trajectory;

/// LeRobot's state key: the root position (3), the root quaternion (wxyz, 4) and the joint
/// positions, float32, as LeRobot policies read them.
pub const OBSERVATION_STATE: &str = "observation.state";

/// LeRobot's action key: the next frame's joint positions (the last frame repeats its own),
/// float32; a policy trained on it outputs joint position targets at the dataset's rate.
pub const ACTION: &str = "action";

/// The root part of [`OBSERVATION_STATE`]: position and quaternion.
pub const STATE_ROOT: usize = 7;

/// The contact channels of the `contact` and `contact_force_w` columns, in order.
pub const CONTACTS: [&str; 4] = ["left_foot", "right_foot", "left_palm", "right_palm"];

fn fsl(item: DataType, n: usize) -> DataType {
    DataType::FixedSizeList(Arc::new(Field::new("item", item, false)), n as i32)
}

fn f64v(n: usize) -> DataType {
    fsl(DataType::Float64, n)
}

fn list_of(item: DataType) -> DataType {
    DataType::List(Arc::new(Field::new("item", item, false)))
}

/// What one column holds per frame.
#[derive(Clone, Debug, PartialEq)]
pub enum Kind {
    /// A float32 scalar.
    F32,
    /// An int64 scalar.
    I64,
    /// A float32 vector of this length (LeRobot's `observation.state` and `action`).
    F32s(usize),
    /// Float64 values of this shape (`[n]` a vector, `[rows, n]` nested lists).
    F64(Vec<usize>),
    /// `n` booleans.
    Bool(usize),
    /// One float64 vector of this length per movable object of the episode's scene.
    PerObject(usize),
}

impl Kind {
    /// The arrow type of the column.
    pub fn data_type(&self) -> DataType {
        match self {
            Kind::F32 => DataType::Float32,
            Kind::I64 => DataType::Int64,
            Kind::F32s(n) => fsl(DataType::Float32, *n),
            Kind::F64(shape) => shape
                .iter()
                .rev()
                .fold(DataType::Float64, |inner, &n| fsl(inner, n)),
            Kind::Bool(n) => fsl(DataType::Boolean, *n),
            Kind::PerObject(n) => list_of(f64v(*n)),
        }
    }

    /// The `shape` of `meta/info.json` (`null` for the per-object count).
    pub fn shape(&self) -> Value {
        match self {
            Kind::F32 | Kind::I64 => json!([1]),
            Kind::F32s(n) => json!([n]),
            Kind::F64(shape) => json!(shape),
            Kind::Bool(n) => json!([n]),
            Kind::PerObject(n) => json!([null, n]),
        }
    }

    /// The channels of the column's statistics (`meta/stats.json`, the episodes' `stats/…`):
    /// LeRobot reduces every axis but the last, so a `[30, 3]` feature has 3 (x, y, z over
    /// all bodies and frames) and a scalar 1. `None` for the per-object columns, whose
    /// object count varies between episodes.
    pub fn stat_channels(&self) -> Option<usize> {
        match self {
            Kind::F32 | Kind::I64 => Some(1),
            Kind::F32s(n) | Kind::Bool(n) => Some(*n),
            Kind::F64(shape) => shape.last().copied(),
            Kind::PerObject(_) => None,
        }
    }

    fn dtype(&self) -> &'static str {
        match self {
            Kind::F32 | Kind::F32s(_) => "float32",
            Kind::I64 => "int64",
            Kind::Bool(_) => "bool",
            Kind::F64(_) | Kind::PerObject(_) => "float64",
        }
    }
}

/// The frame table's columns, in order, for `joints` joints and `bodies` bodies: the one list
/// the schema, `meta/info.json`'s features and `meta/stats.json` are derived from.
pub fn columns(joints: usize, bodies: usize) -> Vec<(&'static str, Kind)> {
    use Kind::*;
    vec![
        ("timestamp", F32),
        ("frame_index", I64),
        ("episode_index", I64),
        ("index", I64),
        ("task_index", I64),
        (OBSERVATION_STATE, F32s(STATE_ROOT + joints)),
        (ACTION, F32s(joints)),
        ("root_pos_w", F64(vec![3])),
        ("root_quat_w", F64(vec![4])),
        ("joint_pos", F64(vec![joints])),
        ("joint_vel", F64(vec![joints])),
        ("root_lin_vel_w", F64(vec![3])),
        ("root_ang_vel_w", F64(vec![3])),
        ("body_pos_w", F64(vec![bodies, 3])),
        ("body_quat_w", F64(vec![bodies, 4])),
        ("body_lin_vel_w", F64(vec![bodies, 3])),
        ("body_ang_vel_w", F64(vec![bodies, 3])),
        ("contact", Bool(CONTACTS.len())),
        ("contact_force_w", F64(vec![CONTACTS.len(), 3])),
        ("object_pos_w", PerObject(3)),
        ("object_quat_w", PerObject(4)),
        ("mode_index", I64),
    ]
}

/// The table's schema for `joints` joints and `bodies` bodies.
pub fn schema(joints: usize, bodies: usize) -> SchemaRef {
    Arc::new(Schema::new(
        columns(joints, bodies)
            .into_iter()
            .map(|(name, kind)| Field::new(name, kind.data_type(), false))
            .collect::<Vec<_>>(),
    ))
}

/// The `features` object of `meta/info.json` (dtype, shape, names) for the schema.
pub fn features(joint_names: &[String], body_names: &[String]) -> Value {
    let xyz = json!(["x", "y", "z"]);
    let wxyz = json!(["w", "x", "y", "z"]);
    let per_body = |axes: &Value| json!({"body": body_names, "axis": axes});
    // One entry per movable object of the episode's scene (names in meta/episodes).
    let per_object = |axes: &Value| json!({"object": "meta/episodes objects", "axis": axes});
    let names = |name: &str| match name {
        "root_pos_w" | "root_lin_vel_w" | "root_ang_vel_w" => xyz.clone(),
        "root_quat_w" => wxyz.clone(),
        "joint_pos" | "joint_vel" | ACTION => json!(joint_names),
        OBSERVATION_STATE => json!(
            [
                "root_x", "root_y", "root_z", "root_qw", "root_qx", "root_qy", "root_qz"
            ]
            .into_iter()
            .map(String::from)
            .chain(joint_names.iter().cloned())
            .collect::<Vec<_>>()
        ),
        "body_pos_w" | "body_lin_vel_w" | "body_ang_vel_w" => per_body(&xyz),
        "body_quat_w" => per_body(&wxyz),
        "contact" => json!(CONTACTS),
        "contact_force_w" => json!({"contact": CONTACTS, "axis": xyz}),
        "object_pos_w" => per_object(&xyz),
        "object_quat_w" => per_object(&wxyz),
        _ => Value::Null,
    };
    Value::Object(
        columns(joint_names.len(), body_names.len())
            .into_iter()
            .map(|(name, kind)| {
                let f = json!({"dtype": kind.dtype(), "shape": kind.shape(), "names": names(name)});
                (name.to_string(), f)
            })
            .collect(),
    )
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
    let floats32 = |len: usize, g: &dyn Fn(usize, &mut Vec<f64>)| -> ArrayRef {
        let mut b = FixedSizeListBuilder::new(Float32Builder::new(), len as i32)
            .with_field(Arc::new(Field::new("item", DataType::Float32, false)));
        let mut row = Vec::with_capacity(len);
        for i in 0..n {
            row.clear();
            g(i, &mut row);
            // Narrowed to float32 on purpose: LeRobot's state and action dtype.
            b.values().extend(row.iter().map(|&x| Some(x as f32)));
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
        floats32(STATE_ROOT + nj, &|i, out| {
            let f = &tr.frames[i];
            out.extend(
                f.root_pos
                    .iter()
                    .chain(&f.root_quat_wxyz)
                    .chain(&f.joint_pos),
            );
        }),
        floats32(nj, &|i, out| {
            // The next frame's joint positions; the last frame holds its own.
            out.extend(&tr.frames[(i + 1).min(n - 1)].joint_pos);
        }),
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

/// A column of `b` flattened to its leaves as float64 (booleans as 0 and 1), row-major
/// (`rows × width`), with the width.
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
            DataType::Boolean => {
                let v = a.as_boolean();
                return Ok((
                    v.iter()
                        .map(|x| f64::from(u8::from(x == Some(true))))
                        .collect(),
                    width,
                ));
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
