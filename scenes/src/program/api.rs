//! The helpers plan programs call: `get_initial_mode`, `walk`, `append_mode`.

use anyhow::anyhow;
use starlark::collections::SmallMap;
use starlark::environment::GlobalsBuilder;
use starlark::eval::Evaluator;
use starlark::starlark_module;
use starlark::values::dict::{AllocDict, DictRef};
use starlark::values::list::{AllocList, ListRef};
use starlark::values::none::NoneType;
use starlark::values::{Heap, Value};

use super::convert::{contact_from_value, contact_to_value};
use super::ctx::{Ctx, Event};
use crate::contact::{ContactValue, ModeSource};
use crate::scene::{LEFT_SOLE, RIGHT_SOLE, Scene};

fn ctx<'a>(eval: &'a Evaluator) -> anyhow::Result<&'a Ctx> {
    eval.extra
        .and_then(|e| e.downcast_ref::<Ctx>())
        .ok_or_else(|| anyhow!("internal: plan helpers called without a scene"))
}

/// The 1-based line of the helper call being executed, in the prepared module.
fn call_line(eval: &Evaluator) -> Option<u32> {
    eval.call_stack_top_location()
        .map(|s| s.resolve_span().begin.line as u32 + 1)
}

/// The channel lists of `plan`, checked to be the shape `get_initial_mode()` builds.
fn channel_lists<'v>(ctx: &Ctx, helper: &str, plan: Value<'v>) -> anyhow::Result<Vec<Value<'v>>> {
    let scene = &ctx.scene;
    let dict = DictRef::from_value(plan).ok_or_else(|| {
        anyhow!(
            "{helper}: `plan` must be the dict built from get_initial_mode() (plan = {{ch: list(seq) for ch, seq in get_initial_mode().items()}}), not a {}",
            plan.get_type()
        )
    })?;
    for (k, _) in dict.iter() {
        let name = k.unpack_str().unwrap_or("?");
        if scene.channel_index(name).is_none() {
            return Err(anyhow!(
                "{helper}: plan has an unknown channel {} (channels: {})",
                k.to_repr(),
                scene.channel_list()
            ));
        }
    }
    let mut lists = Vec::with_capacity(scene.channels.len());
    let mut len = None;
    for ch in &scene.channels {
        let v = dict.get_str(&ch.name).ok_or_else(|| {
            anyhow!(
                "{helper}: plan has no '{}' channel; start from plan = {{ch: list(seq) for ch, seq in get_initial_mode().items()}}",
                ch.name
            )
        })?;
        let l = ListRef::from_value(v).ok_or_else(|| {
            anyhow!(
                "{helper}: plan['{}'] must be a list (copy with list(seq)), not a {}",
                ch.name,
                v.get_type()
            )
        })?;
        match len {
            None => len = Some(l.len()),
            Some(n) if n != l.len() => {
                return Err(anyhow!(
                    "{helper}: plan's channels have different lengths ('{}' has {} modes, '{}' has {}); change channels only through walk() and append_mode()",
                    scene.channels[0].name,
                    n,
                    ch.name,
                    l.len()
                ));
            }
            _ => {}
        }
        lists.push(v);
    }
    if len == Some(0) {
        return Err(anyhow!(
            "{helper}: plan is empty; it must start with the initial mode from get_initial_mode()"
        ));
    }
    Ok(lists)
}

fn last<'v>(list: Value<'v>) -> Value<'v> {
    ListRef::from_value(list)
        .and_then(|l| l.content().last().copied())
        .unwrap_or_else(Value::new_none)
}

fn push<'v>(
    eval: &mut Evaluator<'v, '_, '_>,
    list: Value<'v>,
    item: Value<'v>,
) -> anyhow::Result<()> {
    let heap = eval.heap();
    let append = list
        .get_attr("append", heap)
        .map_err(|e| e.into_anyhow())?
        .ok_or_else(|| anyhow!("internal: list without append"))?;
    eval.eval_function(append, &[item], &[])
        .map_err(|e| e.into_anyhow())?;
    Ok(())
}

fn plan_len(lists: &[Value]) -> usize {
    ListRef::from_value(lists[0]).map_or(0, |l| l.len())
}

fn check_growth(ctx: &Ctx, helper: &str, have: usize, add: usize) -> anyhow::Result<()> {
    if have + add > ctx.limits.max_helper_modes {
        return Err(anyhow!(
            "{helper}: the plan would grow past {} modes (a plan may have at most 400); is a loop running away?",
            ctx.limits.max_helper_modes
        ));
    }
    Ok(())
}

#[starlark_module]
pub(crate) fn plan_api(builder: &mut GlobalsBuilder) {
    /// The scene's compiled starting mode as a length-1 contact_mode_seq dict.
    fn get_initial_mode<'v>(eval: &mut Evaluator<'v, '_, '_>) -> anyhow::Result<Value<'v>> {
        let heap: Heap<'v> = eval.heap();
        let ctx = ctx(eval)?;
        let init = ctx.scene.initial_mode();
        let pairs: Vec<(&str, Value<'v>)> = ctx
            .scene
            .channels
            .iter()
            .zip(init.values.iter())
            .map(|(ch, v)| {
                (
                    ch.name.as_str(),
                    heap.alloc(AllocList([contact_to_value(heap, v)])),
                )
            })
            .collect();
        Ok(heap.alloc(AllocDict(pairs)))
    }

    /// Appends 2 * n_steps modes: each step lifts one sole and plants it again on the same
    /// surface, right foot first, alternating; every other channel holds its value.
    fn walk<'v>(
        plan: Value<'v>,
        n_steps: Value<'v>,
        eval: &mut Evaluator<'v, '_, '_>,
    ) -> anyhow::Result<NoneType> {
        let heap = eval.heap();
        let line = call_line(eval);
        let (lists, steps, start) = {
            let ctx = ctx(eval)?;
            let max = ctx.limits.max_walk_steps;
            let steps = n_steps
                .unpack_i32()
                .filter(|n| (0..=max).contains(n))
                .ok_or_else(|| {
                    anyhow!(
                        "walk(plan, n_steps): n_steps must be an integer from 0 to {max}, not {}",
                        n_steps.to_repr()
                    )
                })?;
            let lists = channel_lists(ctx, "walk", plan)?;
            let start = plan_len(&lists);
            for (c, name) in [(LEFT_SOLE, "left_sole"), (RIGHT_SOLE, "right_sole")] {
                let v = contact_from_value(&ctx.scene, c, last(lists[c]))
                    .map_err(|m| anyhow!("walk: {m}"))?;
                if v == ContactValue::Free {
                    return Err(anyhow!(
                        "walk() needs both soles planted, but {name} is () in the last mode (mode {}); plant it first with append_mode(plan, {name}=(env_id, 1))",
                        start - 1
                    ));
                }
            }
            check_growth(ctx, "walk", start, 2 * steps as usize)?;
            (lists, steps, start)
        };
        let held: Vec<Value<'v>> = lists.iter().map(|l| last(*l)).collect();
        let free = contact_to_value(heap, &ContactValue::Free);
        for step in 0..steps {
            let foot = if step % 2 == 0 { RIGHT_SOLE } else { LEFT_SOLE };
            for phase in 0..2 {
                for (c, list) in lists.iter().enumerate() {
                    let v = if c == foot && phase == 0 {
                        free
                    } else {
                        held[c]
                    };
                    push(eval, *list, v)?;
                }
            }
        }
        ctx(eval)?.events.borrow_mut().push(Event {
            start,
            count: 2 * steps as usize,
            source: ModeSource::Walk {
                line,
                half: 0,
                steps: steps as u32,
            },
        });
        Ok(NoneType)
    }

    /// Appends exactly one mode; channels not mentioned keep their previous value.
    fn append_mode<'v>(
        plan: Value<'v>,
        #[starlark(kwargs)] updates: SmallMap<String, Value<'v>>,
        eval: &mut Evaluator<'v, '_, '_>,
    ) -> anyhow::Result<NoneType> {
        let heap = eval.heap();
        let line = call_line(eval);
        let (lists, values, start) = {
            let ctx = ctx(eval)?;
            let scene = &ctx.scene;
            if updates.is_empty() {
                return Err(anyhow!(
                    "append_mode(plan, ...) needs at least one channel update, e.g. append_mode(plan, left_ee=(15, 1))"
                ));
            }
            let lists = channel_lists(ctx, "append_mode", plan)?;
            let mut values: Vec<Value<'v>> = lists.iter().map(|l| last(*l)).collect();
            for (name, v) in updates.iter() {
                let c = scene.channel_index(name).ok_or_else(|| {
                    anyhow!(
                        "append_mode: unknown channel '{name}' (channels: {}){}",
                        scene.channel_list(),
                        suggest(scene, name)
                    )
                })?;
                let value =
                    contact_from_value(scene, c, *v).map_err(|m| anyhow!("append_mode: {m}"))?;
                values[c] = contact_to_value(heap, &value);
            }
            let start = plan_len(&lists);
            check_growth(ctx, "append_mode", start, 1)?;
            (lists, values, start)
        };
        for (list, v) in lists.iter().zip(values) {
            push(eval, *list, v)?;
        }
        ctx(eval)?.events.borrow_mut().push(Event {
            start,
            count: 1,
            source: ModeSource::Append { line },
        });
        Ok(NoneType)
    }
}

/// "; did you mean 'white_box'?" for a near miss.
fn suggest(scene: &Scene, name: &str) -> String {
    let best = scene
        .channels
        .iter()
        .map(|c| (edit_distance(&c.name, name), &c.name))
        .min();
    match best {
        Some((d, n)) if d <= 3 => format!("; did you mean '{n}'?"),
        _ => String::new(),
    }
}

fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut row: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut prev = row[0];
        row[0] = i + 1;
        for j in 0..b.len() {
            let cur = row[j + 1];
            row[j + 1] = (prev + usize::from(ca != b[j]))
                .min(row[j] + 1)
                .min(cur + 1);
            prev = cur;
        }
    }
    row[b.len()]
}
