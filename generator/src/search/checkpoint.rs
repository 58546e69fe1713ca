//! The search state on disk: written atomically after every batch, read back by `--resume`.

use std::path::Path;

use super::{Settings, State};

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

/// Whether `state` can be continued as the search `task` / `model` / `settings` describe:
/// the task, the model and every setting that shapes the tree must be the same.
pub fn check_resumable(
    path: &Path,
    state: &State,
    task: &str,
    model: &str,
    settings: &Settings,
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
    if state.model != model {
        return differ("model", &state.model, model);
    }
    if state.settings != *settings {
        let was = serde_json::to_string(&state.settings).unwrap_or_default();
        let now = serde_json::to_string(settings).unwrap_or_default();
        return differ("settings", &was, &now);
    }
    Ok(())
}
