//! The host data plan helpers read while a program runs, and the plan growth they record.

use std::cell::RefCell;

use starlark::any::ProvidesStaticType;

use super::Limits;
use crate::contact::ModeSource;
use crate::scene::Scene;

/// One helper call that grew the plan: modes `start..start + count` came from `source`.
pub(crate) struct Event {
    pub start: usize,
    pub count: usize,
    pub source: ModeSource,
}

/// Host data the helpers read, reached through `Evaluator::extra`.
#[derive(ProvidesStaticType)]
pub(crate) struct Ctx {
    pub scene: Scene,
    pub limits: Limits,
    pub events: RefCell<Vec<Event>>,
}

impl Ctx {
    pub fn new(scene: &Scene, limits: &Limits) -> Ctx {
        Ctx {
            scene: scene.clone(),
            limits: *limits,
            events: RefCell::new(Vec::new()),
        }
    }
}
