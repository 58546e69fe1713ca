//! The static rules of a contact plan (DESIGN.md section 3), checked before any optimisation.

use serde::{Deserialize, Serialize};

use crate::contact::{ContactPlan, ContactValue};
use crate::scene::{ChannelKind, LEFT_EE, LEFT_SOLE, RIGHT_EE, RIGHT_SOLE, Scene};

/// The most modes a plan may have after expansion.
pub const MAX_MODES: usize = 400;

/// One broken rule at one mode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Violation {
    /// Rule number (1-6, DESIGN.md section 3).
    pub rule: u8,
    /// Mode index in the expanded plan (mode 0 is the initial mode).
    pub mode: usize,
    /// The channel at fault.
    pub channel: String,
    /// What is wrong, in words an LLM can act on.
    pub message: String,
}

impl std::fmt::Display for Violation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "mode {}, channel '{}': {}",
            self.mode, self.channel, self.message
        )
    }
}

/// Checks every rule; returns all violations in mode order (empty when the plan is valid).
pub fn check(scene: &Scene, plan: &ContactPlan) -> Vec<Violation> {
    let mut out = Vec::new();
    let name = |c: usize| scene.channels[c].name.clone();
    let mut push = |rule: u8, mode: usize, channel: usize, message: String| {
        out.push(Violation {
            rule,
            mode,
            channel: name(channel),
            message,
        })
    };
    let modes = &plan.modes;
    if modes.len() > MAX_MODES {
        push(
            6,
            MAX_MODES,
            LEFT_SOLE,
            format!(
                "the plan has {} modes after expansion; at most {MAX_MODES} are allowed (use fewer walk steps or combine concurrent events into one mode)",
                modes.len()
            ),
        );
        return out;
    }
    let init = scene.initial_mode();
    let n_env = scene.features.len() as u32;

    for (m, mode) in modes.iter().enumerate() {
        // Rule 4: the IDs exist, and values have the right shape.
        for (c, v) in mode.values.iter().enumerate() {
            if let Err(msg) = check_arity(scene, c, v) {
                push(4, m, c, msg);
                continue;
            }
            match (scene.channels[c].kind, *v) {
                (_, ContactValue::Free) => {}
                (ChannelKind::Object(o), ContactValue::Object { self_id, env_id }) => {
                    let obj = &scene.objects[o];
                    if obj.face(self_id).is_none() {
                        push(
                            4,
                            m,
                            c,
                            format!(
                                "self_id {self_id} does not exist: '{}' has self_ids 1..{}",
                                obj.name,
                                obj.faces().len()
                            ),
                        );
                    }
                    match scene.feature(env_id) {
                        None => push(
                            4,
                            m,
                            c,
                            format!(
                                "env_id {env_id} does not exist: this scene has env_ids 1..{n_env}"
                            ),
                        ),
                        Some(f) if f.object == o => push(
                            3,
                            m,
                            c,
                            format!(
                                "'{}' cannot rest on its own face ({})",
                                obj.name,
                                scene.describe_env(env_id)
                            ),
                        ),
                        Some(_) => {}
                    }
                }
                (_, ContactValue::Env { env_id }) if scene.feature(env_id).is_none() => {
                    push(
                        4,
                        m,
                        c,
                        format!(
                            "env_id {env_id} does not exist: this scene has env_ids 1..{n_env}"
                        ),
                    );
                }
                _ => {}
            }
        }
        // Rule 1: a sole always in contact.
        if mode.values[LEFT_SOLE].is_free() && mode.values[RIGHT_SOLE].is_free() {
            push(
                1,
                m,
                LEFT_SOLE,
                "both soles are free; at least one sole must be in contact in every mode".into(),
            );
        }
        if m == 0 {
            if *mode != init {
                let diff = (0..mode.values.len())
                    .find(|&c| mode.values[c] != init.values[c])
                    .unwrap_or(0);
                push(
                    5,
                    0,
                    diff,
                    format!(
                        "mode 0 must equal the scene's initial mode: '{}' is {} but starts as {}; begin the plan with get_initial_mode()",
                        name(diff),
                        mode.values[diff],
                        init.values[diff]
                    ),
                );
            }
            continue;
        }
        let prev = &modes[m - 1];
        // Rule 5: no repeats.
        if mode == prev {
            push(
                5,
                m,
                LEFT_SOLE,
                format!(
                    "mode {m} repeats mode {}: every mode must change at least one contact",
                    m - 1
                ),
            );
        }
        for (c, ch) in scene.channels.iter().enumerate() {
            let ChannelKind::Object(o) = ch.kind else {
                continue;
            };
            let (before, now) = (prev.values[c], mode.values[c]);
            let obj = &scene.objects[o];
            let holds = |mv: &crate::contact::Mode, ee: usize| {
                mv.values[ee]
                    .env_id()
                    .and_then(|e| scene.feature(e))
                    .is_some_and(|f| f.object == o)
            };
            // The EEs that are not on one of the object's faces in a mode.
            let missing_ees = |mv: &crate::contact::Mode| -> Vec<&str> {
                [(LEFT_EE, "left_ee"), (RIGHT_EE, "right_ee")]
                    .into_iter()
                    .filter(|(ee, _)| !holds(mv, *ee))
                    .map(|(_, n)| n)
                    .collect()
            };
            match (before, now) {
                (ContactValue::Object { .. }, ContactValue::Free) => {
                    // Rule 2 at the lift; rule 3: nothing may rest on it.
                    let miss_before = missing_ees(prev);
                    if !miss_before.is_empty() {
                        push(
                            2,
                            m,
                            c,
                            format!(
                                "'{}' is lifted (-> ()) but in mode {} {} not on its faces; both EEs must be on the object before the lift (a single flat palm cannot hold it)",
                                obj.name,
                                m - 1,
                                join_is(&miss_before)
                            ),
                        );
                    }
                    for (c2, ch2) in scene.channels.iter().enumerate() {
                        if let (ChannelKind::Object(o2), ContactValue::Object { env_id, .. }) =
                            (ch2.kind, prev.values[c2])
                            && o2 != o
                            && scene.feature(env_id).is_some_and(|f| f.object == o)
                        {
                            push(
                                3,
                                m,
                                c,
                                format!(
                                    "'{}' is lifted while '{}' rests on it ({}); move '{}' first",
                                    obj.name,
                                    ch2.name,
                                    scene.describe_env(env_id),
                                    ch2.name
                                ),
                            );
                        }
                    }
                }
                (
                    ContactValue::Object {
                        self_id: s0,
                        env_id: e0,
                    },
                    ContactValue::Object {
                        self_id: s1,
                        env_id: e1,
                    },
                ) if (s0, e0) != (s1, e1) => {
                    push(
                        3,
                        m,
                        c,
                        format!(
                            "'{}' changes its support from {before} to {now} without being lifted; an object's contact changes only by a lift (-> ()) and a place (() -> (self_id, env_id, 1))",
                            obj.name
                        ),
                    );
                }
                _ => {}
            }
            if now.is_free() {
                // Reported where the grip is lost, not again for every mode of the carry;
                // a lift without both EEs is already reported above.
                let miss = missing_ees(mode);
                if !miss.is_empty() && missing_ees(prev).is_empty() {
                    push(
                        2,
                        m,
                        c,
                        format!(
                            "'{}' is free (held in the air) but {} not on its faces; both EEs must stay on a free object until it is placed again",
                            obj.name,
                            join_is(&miss)
                        ),
                    );
                }
            }
            if let ContactValue::Object { env_id, .. } = now
                && before.is_free()
            {
                // Rule 3: no support cycle.
                if supports_transitively(scene, mode, env_id, o) {
                    push(
                        3,
                        m,
                        c,
                        format!(
                            "'{}' is placed on {}, which rests on '{}' itself",
                            obj.name,
                            scene.describe_env(env_id),
                            obj.name
                        ),
                    );
                }
            }
        }
    }
    out
}

fn join_is(names: &[&str]) -> String {
    match names {
        [one] => format!("{one} is"),
        _ => format!("{} are", names.join(" and ")),
    }
}

/// True when the object owning `env_id` rests (directly or through a stack) on object `o`.
fn supports_transitively(
    scene: &Scene,
    mode: &crate::contact::Mode,
    env_id: u32,
    o: usize,
) -> bool {
    let mut cur = scene.feature(env_id).map(|f| f.object);
    for _ in 0..scene.objects.len() {
        let Some(k) = cur else { return false };
        if k == o {
            return true;
        }
        let Some(c) = scene.object_channel(k) else {
            return false;
        };
        cur = mode.values[c]
            .env_id()
            .and_then(|e| scene.feature(e))
            .map(|f| f.object);
    }
    false
}

/// Checks that a value has the arity its channel needs; returns a message naming what is wrong.
pub fn check_arity(scene: &Scene, channel: usize, value: &ContactValue) -> Result<(), String> {
    let ch = &scene.channels[channel];
    match (ch.kind, value) {
        (_, ContactValue::Free) => Ok(()),
        (ChannelKind::Sole | ChannelKind::Ee, ContactValue::Env { .. }) => Ok(()),
        (ChannelKind::Object(_), ContactValue::Object { .. }) => Ok(()),
        (ChannelKind::Object(_), v) => Err(format!(
            "channel '{}' is an object channel: its values are () or (self_id, env_id, 1), not {v}",
            ch.name
        )),
        (_, v) => Err(format!(
            "channel '{}' takes () or (env_id, 1), not {v}",
            ch.name
        )),
    }
}
