//! The search state on disk: written atomically after every batch, read back by `--resume`.

use std::path::Path;

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use super::{Settings, State};
use crate::evaluate::Stage;

/// What a search was started against besides its settings: a resumed run must match it, or
/// its tree would mix nodes of two backends, two stages or two geometries.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Origin {
    /// `--backend`, as given.
    pub backend: String,
    /// The deepest stage nodes are evaluated to.
    pub stage: Stage,
    /// Fingerprint of the task's scene ([`scene_fingerprint`]).
    pub scene: String,
    /// Fingerprint of the robot model ([`robot_fingerprint`]).
    pub robot: String,
}

impl Origin {
    /// The origin of a search of `scene` with `backend` to `stage`.
    pub fn new(backend: &str, stage: Stage, scene: &scenes::Scene) -> Origin {
        Origin {
            backend: backend.to_string(),
            stage,
            scene: scene_fingerprint(scene),
            robot: robot_fingerprint(),
        }
    }
}

fn hex(h: Sha256) -> String {
    h.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

/// SHA-256 (hex) of what a scene is to the search: geometry, goals, channels and ranges, not
/// the path it was read from (a moved directory holds the same scene).
pub fn scene_fingerprint(scene: &scenes::Scene) -> String {
    let mut s = scene.clone();
    s.source.clear();
    let mut h = Sha256::new();
    // Scenes hold no maps, so the JSON is one fixed text per scene.
    h.update(serde_json::to_vec(&s).unwrap_or_default());
    hex(h)
}

/// SHA-256 (hex) of the built-in robot model: its URDF and side file.
pub fn robot_fingerprint() -> String {
    let mut h = Sha256::new();
    h.update(robots::g1::URDF.as_bytes());
    h.update(robots::g1::SIDE.as_bytes());
    hex(h)
}

/// Format version of the state file.
pub const VERSION: u32 = 1;

#[derive(serde::Serialize, serde::Deserialize)]
struct File {
    version: u32,
    state: State,
}

/// Writes `state` to `path` through a temporary file and a rename: a reader (or a resumed
/// search after a kill) sees the previous state or this one, never half of one.
pub fn save(path: &Path, state: &State) -> Result<(), String> {
    let text = serde_json::to_vec(&File {
        version: VERSION,
        state: state.clone(),
    })
    .map_err(|e| format!("{}: cannot encode the search state: {e}", path.display()))?;
    crate::fsutil::write_atomic(path, &text)
}

/// Reads a state written by `save`.
pub fn load(path: &Path) -> Result<State, String> {
    let bytes = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let f: File = serde_json::from_slice(&bytes)
        .map_err(|e| format!("{}: not a search state: {e}", path.display()))?;
    if f.version != VERSION {
        return Err(format!(
            "{}: search state version {} (this build reads {VERSION})",
            path.display(),
            f.version
        ));
    }
    Ok(f.state)
}

/// Whether `state` can be continued as the search `task` / `model` / `settings` / `origin`
/// describe: the task, the model, every setting that shapes the tree, the backend, the
/// stage, the scene and the robot must be the same.
pub fn check_resumable(
    path: &Path,
    state: &State,
    task: &str,
    model: &str,
    settings: &Settings,
    origin: &Origin,
) -> Result<(), String> {
    let differ = |what: &str, was: &str, now: &str| {
        Err(format!(
            "{}: the saved search has {what} {was}, this one {now}; resume with the same one or write to another --out",
            path.display()
        ))
    };
    if state.task != task {
        return differ("task", &state.task, task);
    }
    if let Some(o) = &state.origin {
        if o.backend != origin.backend {
            return differ("--backend", &o.backend, &origin.backend);
        }
        if o.stage != origin.stage {
            let name = |s: Stage| format!("{s:?}").to_lowercase();
            return differ("--stage", &name(o.stage), &name(origin.stage));
        }
    }
    if state.model != model {
        return differ("model", &state.model, model);
    }
    if state.settings != *settings {
        let was = serde_json::to_string(&state.settings).unwrap_or_default();
        let now = serde_json::to_string(settings).unwrap_or_default();
        return differ("settings", &was, &now);
    }
    if let Some(o) = &state.origin {
        if o.scene != origin.scene {
            return Err(format!(
                "{}: the scene of {task} changed since this search began (fingerprint {} then, {} now): its nodes were scored against the old geometry; restore the scene file or write to another --out",
                path.display(),
                short(&o.scene),
                short(&origin.scene)
            ));
        }
        if o.robot != origin.robot {
            return Err(format!(
                "{}: the robot model changed since this search began (fingerprint {} then, {} now; another build of motiondisco?); resume with the build that began it or write to another --out",
                path.display(),
                short(&o.robot),
                short(&origin.robot)
            ));
        }
    }
    Ok(())
}

/// The first 12 hex digits of a fingerprint, enough to tell two apart in a message.
pub fn short(fingerprint: &str) -> &str {
    fingerprint.get(..12).unwrap_or(fingerprint)
}
