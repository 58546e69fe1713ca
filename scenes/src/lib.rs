//! Scenes, their features and ID spaces, tasks and goals, contact modes and plans, the
//! static plan rules, plan programs and seeded variations.
//!
//! ```
//! use scenes::{SceneLibrary, TaskId};
//! let lib = SceneLibrary::builtin().unwrap();
//! let task = lib.task(&TaskId::parse("parkour_pick_place_2/default/place_box_on_table").unwrap()).unwrap();
//! assert_eq!(task.scene.features.len(), 19);
//! assert_eq!(task.scene.feature(8).unwrap().name, "table_tall_feat1");
//! ```
#![warn(missing_docs)]

pub mod contact;
pub mod geometry;
pub mod load;
pub mod program;
pub mod rules;
pub mod scene;
pub mod task;
pub mod variation;

pub use contact::{ContactPlan, ContactValue, Mode, ModeSource};
pub use load::{SceneError, parse_scene};
pub use scene::{Channel, ChannelKind, Feature, Goal, Object, Scene};
pub use task::{LibraryError, SceneLibrary, Task, TaskId};
