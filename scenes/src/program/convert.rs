//! Conversions between Starlark values and plan types, and of Starlark errors to feedback.

use starlark::values::dict::{AllocDict, DictRef};
use starlark::values::list::{AllocList, ListRef};
use starlark::values::tuple::{AllocTuple, TupleRef};
use starlark::values::{FrozenHeap, FrozenValue, Heap, Value};

use super::ctx::Ctx;
use super::{ErrorKind, Limits, ProgramError};
use crate::contact::{ContactPlan, ContactValue, Mode, ModeSource};
use crate::scene::{ChannelKind, Scene};

/// A contact value as its Python tuple.
pub(crate) fn contact_to_value<'v>(heap: Heap<'v>, v: &ContactValue) -> Value<'v> {
    let items: Vec<i32> = v.as_tuple().into_iter().map(|x| x as i32).collect();
    heap.alloc(AllocTuple(items))
}

/// Reads a channel value written by a program: a tuple (or list) of integers.
pub(crate) fn contact_from_value(
    scene: &Scene,
    channel: usize,
    v: Value,
) -> Result<ContactValue, String> {
    let ch = &scene.channels[channel];
    if v.is_none() {
        return Err(format!("'{}' got None; write () for free", ch.name));
    }
    let items: &[Value] = if let Some(t) = TupleRef::from_value(v) {
        t.content()
    } else if let Some(l) = ListRef::from_value(v) {
        l.content()
    } else {
        return Err(format!(
            "'{}' got {} ({}); values are tuples: () for free, {}",
            ch.name,
            v.to_repr(),
            v.get_type(),
            form(ch.kind)
        ));
    };
    let mut ints = Vec::with_capacity(items.len());
    for x in items {
        match x.unpack_i32() {
            Some(i) if i >= 1 => ints.push(i as u32),
            Some(i) if i < 1 => {
                return Err(format!(
                    "'{}' got {}: IDs are positive integers, found {i}",
                    ch.name,
                    v.to_repr()
                ));
            }
            _ => {
                return Err(format!(
                    "'{}' got {}: tuple entries must be integers, found {} ({})",
                    ch.name,
                    v.to_repr(),
                    x.to_repr(),
                    x.get_type()
                ));
            }
        }
    }
    let bad_type = |t: u32| {
        format!(
            "'{}' got {}: contact_type must be 1 (unilateral, the only supported type), not {t}",
            ch.name,
            v.to_repr()
        )
    };
    match (ch.kind, ints.as_slice()) {
        (_, []) => Ok(ContactValue::Free),
        (ChannelKind::Sole | ChannelKind::Ee, [e, t]) => {
            if *t != 1 {
                return Err(bad_type(*t));
            }
            Ok(ContactValue::Env { env_id: *e })
        }
        (ChannelKind::Object(_), [s, e, t]) => {
            if *t != 1 {
                return Err(bad_type(*t));
            }
            Ok(ContactValue::Object {
                self_id: *s,
                env_id: *e,
            })
        }
        (kind, _) => Err(format!(
            "'{name}' got {}: '{name}' is {} channel; its values are () or {}",
            v.to_repr(),
            match kind {
                ChannelKind::Object(_) => "an object",
                _ => "a sole/EE",
            },
            form(kind),
            name = ch.name
        )),
    }
}

fn form(kind: ChannelKind) -> &'static str {
    match kind {
        ChannelKind::Object(_) => "(self_id, env_id, 1), e.g. (6, 8, 1)",
        _ => "(env_id, 1), e.g. (15, 1)",
    }
}

fn alloc_json(heap: &FrozenHeap, v: &serde_json::Value) -> FrozenValue {
    match v {
        serde_json::Value::Null => FrozenValue::new_none(),
        serde_json::Value::Bool(b) => FrozenValue::new_bool(*b),
        serde_json::Value::Number(n) => match n.as_i64().and_then(|i| i32::try_from(i).ok()) {
            Some(i) => heap.alloc(i),
            None => heap.alloc(n.as_f64().unwrap_or(0.0)),
        },
        serde_json::Value::String(s) => heap.alloc(s.as_str()),
        serde_json::Value::Array(a) => {
            let items: Vec<FrozenValue> = a.iter().map(|x| alloc_json(heap, x)).collect();
            heap.alloc(AllocList(items))
        }
        serde_json::Value::Object(o) => {
            let pairs: Vec<(&str, FrozenValue)> = o
                .iter()
                .map(|(k, x)| (k.as_str(), alloc_json(heap, x)))
                .collect();
            heap.alloc(AllocDict(pairs))
        }
    }
}

/// What a program can read of the scene, as plain data.
pub fn scene_json(scene: &Scene) -> serde_json::Value {
    let mut objects = serde_json::Map::new();
    for o in &scene.objects {
        let mut env = serde_json::Map::new();
        let mut own = serde_json::Map::new();
        for f in o.faces() {
            env.insert(f.tag().into(), o.env_id(*f).unwrap_or(0).into());
            own.insert(f.tag().into(), o.self_id(*f).unwrap_or(0).into());
        }
        let size: Vec<f64> = match o.shape {
            crate::geometry::Shape::Floor { half } => half.to_vec(),
            crate::geometry::Shape::Box { half } => half.to_vec(),
        };
        objects.insert(
            o.name.clone(),
            serde_json::json!({
                "kind": if matches!(o.shape, crate::geometry::Shape::Floor { .. }) { "floor" } else { "box" },
                "movable": o.is_movable(),
                "xyz": o.xyz,
                "size": size,
                "top_z": o.top_z(),
                "env_ids": env,
                "self_ids": own,
            }),
        );
    }
    serde_json::json!({
        "name": scene.name,
        "variation": scene.variation,
        "robot_base": scene.robot.base_xyz,
        "robot_yaw": scene.robot.base_yaw,
        "channels": scene.channels.iter().map(|c| c.name.clone()).collect::<Vec<_>>(),
        "objects": objects,
    })
}

/// The scene as a frozen (read-only) Starlark value on `heap`.
pub(crate) fn frozen_scene(heap: &FrozenHeap, scene: &Scene) -> FrozenValue {
    alloc_json(heap, &scene_json(scene))
}

fn line_of(e: &starlark::Error, off: u32) -> (Option<u32>, Option<u32>) {
    match e.span() {
        Some(span) => {
            let r = span.resolve_span();
            let line = (r.begin.line as u32 + 1)
                .checked_sub(off)
                .filter(|l| *l >= 1);
            (line, line.map(|_| r.begin.column as u32 + 1))
        }
        None => (None, None),
    }
}

fn clean(msg: String) -> String {
    let m = msg.trim();
    let m = m.strip_prefix("error: ").unwrap_or(m);
    m.lines().next().unwrap_or("").trim().to_string()
}

/// A parse error.
pub(crate) fn starlark_error(kind: ErrorKind, e: &starlark::Error, off: u32) -> ProgramError {
    let (line, column) = line_of(e, off);
    ProgramError {
        kind,
        line,
        column,
        message: clean(format!("{}", e.without_diagnostic())),
    }
}

/// An error while running, classified into budget overruns and ordinary failures.
pub(crate) fn run_error(
    e: &starlark::Error,
    off: u32,
    limits: &Limits,
    steps: u64,
) -> ProgramError {
    let (line, column) = line_of(e, off);
    let raw = clean(format!("{}", e.without_diagnostic()));
    let lower = raw.to_lowercase();
    let (kind, message) = if lower.contains("execution duration limit") || lower.contains("ticks") {
        (
            ErrorKind::Budget,
            format!(
                "the program ran past its step budget ({} steps, used {steps}): an endless or very long loop? Plan programs need only a few thousand steps",
                limits.max_steps
            ),
        )
    } else if lower.contains("cancelled") {
        (
            ErrorKind::Budget,
            format!(
                "the program ran past its time budget of {} ms: an endless or very long loop?",
                limits.wall.as_millis()
            ),
        )
    } else if lower.contains("heap") && (lower.contains("limit") || lower.contains("exceed")) {
        (
            ErrorKind::Budget,
            format!(
                "the program used more than {} MiB of memory: a huge list or string?",
                limits.max_heap_bytes >> 20
            ),
        )
    } else if lower.contains("call stack") {
        (
            ErrorKind::Budget,
            format!(
                "calls nest deeper than {}: recursion is not allowed, use a for loop",
                limits.max_call_depth
            ),
        )
    } else if raw == "Immutable" {
        (ErrorKind::Runtime, "the scene value is read-only: copy what you need first (e.g. list(scene[\"objects\"][name][\"xyz\"]))".into())
    } else {
        (ErrorKind::Runtime, raw)
    };
    ProgramError {
        kind,
        line,
        column,
        message,
    }
}

fn output_error(message: String) -> ProgramError {
    ProgramError {
        kind: ErrorKind::Output,
        line: None,
        column: None,
        message,
    }
}

/// Reads the returned `contact_mode_seq` dict into a plan.
pub(crate) fn plan_from_value(
    scene: &Scene,
    v: Value,
    ctx: &Ctx,
    off: u32,
) -> Result<ContactPlan, ProgramError> {
    if v.is_none() {
        return Err(output_error(
            "generate_contact_plan returned None: end it with `return plan`".into(),
        ));
    }
    let dict = DictRef::from_value(v).ok_or_else(|| {
        output_error(format!(
            "generate_contact_plan returned a {}, not the contact_mode_seq dict (channel -> list of tuples)",
            v.get_type()
        ))
    })?;
    for (k, _) in dict.iter() {
        let ok = k
            .unpack_str()
            .is_some_and(|s| scene.channel_index(s).is_some());
        if !ok {
            return Err(output_error(format!(
                "the returned plan has an unknown channel {} (channels: {})",
                k.to_repr(),
                scene.channel_list()
            )));
        }
    }
    let mut columns: Vec<Vec<ContactValue>> = Vec::with_capacity(scene.channels.len());
    for (c, ch) in scene.channels.iter().enumerate() {
        let seq = dict.get_str(&ch.name).ok_or_else(|| {
            output_error(format!(
                "the returned plan has no '{}' channel; every channel is required: {}",
                ch.name,
                scene.channel_list()
            ))
        })?;
        let items: &[Value] = if let Some(l) = ListRef::from_value(seq) {
            l.content()
        } else if let Some(t) = TupleRef::from_value(seq) {
            t.content()
        } else {
            return Err(output_error(format!(
                "plan['{}'] is a {}, not a list of tuples",
                ch.name,
                seq.get_type()
            )));
        };
        if items.len() > ctx.limits.max_helper_modes {
            return Err(output_error(format!(
                "plan['{}'] has {} modes; a plan may have at most 400",
                ch.name,
                items.len()
            )));
        }
        let mut col = Vec::with_capacity(items.len());
        for (m, x) in items.iter().enumerate() {
            col.push(
                contact_from_value(scene, c, *x)
                    .map_err(|msg| output_error(format!("mode {m}: {msg}")))?,
            );
        }
        columns.push(col);
    }
    let len = columns[0].len();
    if let Some((c, col)) = columns.iter().enumerate().find(|(_, col)| col.len() != len) {
        return Err(output_error(format!(
            "the returned plan's channels have different lengths: '{}' has {} modes, '{}' has {}",
            scene.channels[0].name,
            len,
            scene.channels[c].name,
            col.len()
        )));
    }
    if len == 0 {
        return Err(output_error(
            "the returned plan has no modes; start from get_initial_mode()".into(),
        ));
    }
    let modes: Vec<Mode> = (0..len)
        .map(|m| Mode {
            values: columns.iter().map(|col| col[m]).collect(),
        })
        .collect();
    let mut sources = vec![ModeSource::Other; len];
    sources[0] = ModeSource::Initial;
    for e in ctx.events.borrow().iter() {
        if e.start + e.count > len {
            continue;
        }
        for i in 0..e.count {
            sources[e.start + i] = match &e.source {
                ModeSource::Walk { line, steps, .. } => ModeSource::Walk {
                    line: line.and_then(|l| l.checked_sub(off)),
                    half: i as u32,
                    steps: *steps,
                },
                ModeSource::Append { line } => ModeSource::Append {
                    line: line.and_then(|l| l.checked_sub(off)),
                },
                other => other.clone(),
            };
        }
    }
    Ok(ContactPlan {
        channels: scene.channels.iter().map(|c| c.name.clone()).collect(),
        modes,
        sources,
    })
}
