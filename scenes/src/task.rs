//! Tasks (`scene/variation/goal`) and the scene library that resolves them.

use std::collections::BTreeMap;
use std::fmt;
use std::path::Path;

use crate::load::{MAX_SCENE_FILE_BYTES, SceneError, parse_scene};
use crate::scene::{Goal, Scene};
use crate::variation::{Variation, apply};

/// A task id: `scene/variation/goal`.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct TaskId {
    /// Scene name.
    pub scene: String,
    /// Variation name.
    pub variation: String,
    /// Goal name.
    pub goal: String,
}

impl TaskId {
    /// Parses `scene/variation/goal`.
    pub fn parse(s: &str) -> Result<TaskId, String> {
        let parts: Vec<&str> = s.split('/').collect();
        match parts.as_slice() {
            [a, b, c] if !a.is_empty() && !b.is_empty() && !c.is_empty() => Ok(TaskId {
                scene: a.to_string(),
                variation: b.to_string(),
                goal: c.to_string(),
            }),
            _ => Err(format!(
                "'{s}' is not a task id: expected scene/variation/goal, e.g. parkour_pick_place_2/default/place_box_on_table"
            )),
        }
    }
}

impl fmt::Display for TaskId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}/{}", self.scene, self.variation, self.goal)
    }
}

/// A resolved task: the (varied) scene and the index of its goal.
#[derive(Debug, Clone, PartialEq)]
pub struct Task {
    /// The id.
    pub id: TaskId,
    /// The scene with the variation applied.
    pub scene: Scene,
    /// Index into `scene.goals`.
    pub goal: usize,
}

impl Task {
    /// The task's goal.
    pub fn goal(&self) -> &Goal {
        &self.scene.goals[self.goal]
    }
}

/// Why a task or scene could not be had.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LibraryError {
    /// A scene file is invalid.
    #[error("{0}")]
    Scene(#[from] SceneError),
    /// A scene directory or file could not be read.
    #[error("{path}: {message}")]
    Io {
        /// The path.
        path: String,
        /// What went wrong.
        message: String,
    },
    /// The task id names something that does not exist.
    #[error("{0}")]
    Unknown(String),
}

/// The benchmark scene files, built into the binary so it runs from any directory.
pub const BUILTIN_SCENES: [(&str, &str); 8] = [
    (
        "scenes/data/banana.toml",
        include_str!("../data/banana.toml"),
    ),
    (
        "scenes/data/box_stacking.toml",
        include_str!("../data/box_stacking.toml"),
    ),
    (
        "scenes/data/climb_table_box.toml",
        include_str!("../data/climb_table_box.toml"),
    ),
    (
        "scenes/data/long_distance_pick_place.toml",
        include_str!("../data/long_distance_pick_place.toml"),
    ),
    (
        "scenes/data/move_through_clutter.toml",
        include_str!("../data/move_through_clutter.toml"),
    ),
    (
        "scenes/data/parkour_pick_place_1.toml",
        include_str!("../data/parkour_pick_place_1.toml"),
    ),
    (
        "scenes/data/parkour_pick_place_2.toml",
        include_str!("../data/parkour_pick_place_2.toml"),
    ),
    (
        "scenes/data/under_table_pick_place.toml",
        include_str!("../data/under_table_pick_place.toml"),
    ),
];

/// The text of a scene file, refused past [`MAX_SCENE_FILE_BYTES`] without reading it all.
fn read_scene_file(f: &Path) -> Result<String, LibraryError> {
    use std::io::Read;
    let io = |message: String| LibraryError::Io {
        path: f.display().to_string(),
        message,
    };
    let file = std::fs::File::open(f).map_err(|e| io(e.to_string()))?;
    let mut bytes = Vec::new();
    file.take(MAX_SCENE_FILE_BYTES + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| io(e.to_string()))?;
    if bytes.len() as u64 > MAX_SCENE_FILE_BYTES {
        return Err(io(format!(
            "larger than {MAX_SCENE_FILE_BYTES} bytes, the most a scene file may hold"
        )));
    }
    String::from_utf8(bytes).map_err(|e| {
        io(format!(
            "not UTF-8 text (invalid byte at offset {})",
            e.utf8_error().valid_up_to()
        ))
    })
}

/// All known scenes by name.
#[derive(Debug, Clone, Default)]
pub struct SceneLibrary {
    scenes: BTreeMap<String, Scene>,
}

impl SceneLibrary {
    /// The eight builtin scenes.
    pub fn builtin() -> Result<SceneLibrary, LibraryError> {
        let mut lib = SceneLibrary::default();
        for (file, text) in BUILTIN_SCENES {
            lib.insert(parse_scene(file, text)?);
        }
        Ok(lib)
    }

    /// The builtin scenes plus every `*.toml` in each directory (later ones replace
    /// earlier scenes of the same name, so a copy of a builtin scene can be edited).
    pub fn with_dirs(dirs: &[impl AsRef<Path>]) -> Result<SceneLibrary, LibraryError> {
        let mut lib = SceneLibrary::builtin()?;
        for dir in dirs {
            let dir = dir.as_ref();
            let io = |e: std::io::Error| LibraryError::Io {
                path: dir.display().to_string(),
                message: e.to_string(),
            };
            let mut files: Vec<_> = std::fs::read_dir(dir)
                .map_err(io)?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().is_some_and(|x| x == "toml"))
                .collect();
            files.sort();
            for f in files {
                let text = read_scene_file(&f)?;
                lib.insert(parse_scene(&f.display().to_string(), &text)?);
            }
        }
        Ok(lib)
    }

    fn insert(&mut self, s: Scene) {
        self.scenes.insert(s.name.clone(), s);
    }

    /// Scenes in name order.
    pub fn scenes(&self) -> impl Iterator<Item = &Scene> {
        self.scenes.values()
    }

    /// The scene as written.
    pub fn scene(&self, name: &str) -> Option<&Scene> {
        self.scenes.get(name)
    }

    /// The default-variation task of every goal of every scene, with its scene and goal.
    pub fn default_task_goals(&self) -> impl Iterator<Item = (TaskId, &Scene, &Goal)> {
        self.scenes.values().flat_map(|s| {
            s.goals.iter().map(move |g| {
                let id = TaskId {
                    scene: s.name.clone(),
                    variation: "default".into(),
                    goal: g.name.clone(),
                };
                (id, s, g)
            })
        })
    }

    /// The default task id of every goal of every scene.
    pub fn default_tasks(&self) -> Vec<TaskId> {
        self.default_task_goals().map(|(id, _, _)| id).collect()
    }

    /// Resolves a task id.
    pub fn task(&self, id: &TaskId) -> Result<Task, LibraryError> {
        let base = self.scenes.get(&id.scene).ok_or_else(|| {
            LibraryError::Unknown(format!(
                "unknown scene '{}' in task '{id}' (scenes: {})",
                id.scene,
                self.scenes.keys().cloned().collect::<Vec<_>>().join(", ")
            ))
        })?;
        let goal = base
            .goals
            .iter()
            .position(|g| g.name == id.goal)
            .ok_or_else(|| {
                LibraryError::Unknown(format!(
                    "unknown goal '{}' in task '{id}' (goals of '{}': {})",
                    id.goal,
                    id.scene,
                    base.goals
                        .iter()
                        .map(|g| g.name.as_str())
                        .collect::<Vec<_>>()
                        .join(", ")
                ))
            })?;
        let v = Variation::parse(&id.variation)
            .map_err(|m| LibraryError::Unknown(format!("task '{id}': {m}")))?;
        let scene = apply(base, v).map_err(LibraryError::Unknown)?;
        Ok(Task {
            id: id.clone(),
            scene,
            goal,
        })
    }
}
