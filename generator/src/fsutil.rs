//! Files that are never seen half-written (the dataset crate's writer, shared), and files
//! read with a cap on their size.

use std::io::Read;
use std::path::Path;

pub use datasets::io::write_atomic;

/// Largest configuration file read (`SWEEP.toml`), bytes: a sweep's config is a few hundred
/// bytes; 1 MiB leaves room for long task lists and bounds what a wrong file costs.
pub const MAX_CONFIG_BYTES: u64 = 1 << 20;

/// The bytes of `path`, refused past `max` bytes (without reading more than one past it).
pub fn read_capped(path: &Path, max: u64) -> Result<Vec<u8>, String> {
    let f = std::fs::File::open(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut buf = Vec::new();
    f.take(max.saturating_add(1))
        .read_to_end(&mut buf)
        .map_err(|e| format!("{}: {e}", path.display()))?;
    if buf.len() as u64 > max {
        return Err(format!(
            "{}: larger than {max} bytes, the most this file may hold",
            path.display()
        ));
    }
    Ok(buf)
}

/// The text of `path`, refused past `max` bytes or when it is not UTF-8.
pub fn read_text_capped(path: &Path, max: u64) -> Result<String, String> {
    String::from_utf8(read_capped(path, max)?).map_err(|e| {
        format!(
            "{}: not UTF-8 text (invalid byte at offset {})",
            path.display(),
            e.utf8_error().valid_up_to()
        )
    })
}

/// An exclusive lock on a file, held until dropped; the system drops it when the process
/// ends in any way (kill -9 included), so a lock is never left stale.
#[derive(Debug)]
pub struct Lock {
    _file: std::fs::File,
}

/// Takes the lock file `path` for `what` (e.g. `generate --shard 0/1`), or says who holds
/// it. The holder writes its pid, host and start time into the file for that message.
pub fn lock(path: &Path, what: &str) -> Result<Lock, String> {
    use std::io::{Seek, Write};
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    }
    let mut file = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(path)
        .map_err(|e| format!("{}: {e}", path.display()))?;
    match file.try_lock() {
        Ok(()) => {}
        Err(std::fs::TryLockError::WouldBlock) => {
            let mut holder = String::new();
            // The holder's own description: a few dozen bytes, capped against a stray file.
            let _ = (&file).take(1024).read_to_string(&mut holder);
            let holder = holder.trim();
            return Err(format!(
                "{} is held by another motiondisco ({}): two runs on the same output would write over each other; wait for it to end, or stop it",
                path.display(),
                if holder.is_empty() {
                    "it has not said which yet"
                } else {
                    holder
                }
            ));
        }
        Err(std::fs::TryLockError::Error(e)) => {
            return Err(format!("{}: cannot lock: {e}", path.display()));
        }
    }
    let since = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let host = std::fs::read_to_string("/proc/sys/kernel/hostname").unwrap_or_default();
    let note = format!(
        "{what}, pid {} on host {}, since unix time {since}",
        std::process::id(),
        host.trim()
    );
    file.set_len(0)
        .and_then(|_| file.rewind())
        .and_then(|_| file.write_all(note.as_bytes()))
        .map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(Lock { _file: file })
}

/// The lock file of `name` (a sweep shard, a search) under the output directory `out`.
pub fn lock_path(out: &Path, name: &str) -> std::path::PathBuf {
    out.join("locks").join(format!("{name}.lock"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_held_lock_refuses_a_second_holder_naming_the_first_and_frees_on_drop() {
        let dir = std::env::temp_dir().join(format!("md-lock-{}", std::process::id()));
        let path = lock_path(&dir, "generate-0-of-1");
        let first = lock(&path, "generate --shard 0/1").expect("free");
        // flock locks belong to the open file, so a second open in this process conflicts
        // as another process's would.
        let e = lock(&path, "generate --shard 0/1").unwrap_err();
        assert!(
            e.contains(&format!("pid {}", std::process::id()))
                && e.contains("generate --shard 0/1"),
            "{e}"
        );
        drop(first);
        let again = lock(&path, "search x").expect("free again once dropped");
        drop(again);
        let _ = std::fs::remove_dir_all(dir);
    }

    #[test]
    fn a_file_past_its_cap_is_refused_unread() {
        let path = std::env::temp_dir().join(format!("md-capped-{}.toml", std::process::id()));
        std::fs::write(&path, vec![b'x'; 2049]).expect("write");
        assert_eq!(read_capped(&path, 2049).expect("at the cap").len(), 2049);
        let e = read_capped(&path, 2048).unwrap_err();
        assert!(e.contains("larger than 2048 bytes"), "{e}");
        let _ = std::fs::remove_file(path);
    }
}
