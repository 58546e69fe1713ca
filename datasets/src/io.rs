//! Files that are never seen half-written, Parquet through the same door, and the directory
//! lock that serialises shards rebuilding a shared dataset's metadata.

use std::fs::File;
use std::path::{Path, PathBuf};

use arrow_array::RecordBatch;
use arrow_schema::SchemaRef;
use parquet::arrow::ArrowWriter;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use parquet::basic::Compression;
use parquet::file::properties::WriterProperties;

fn tmp_path(path: &Path) -> Result<PathBuf, String> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .ok_or_else(|| format!("{}: not a file path", path.display()))?;
    Ok(path.with_file_name(format!(".{name}.tmp")))
}

fn create_parent(path: &Path) -> Result<(), String> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)
            .map_err(|e| format!("{}: cannot create: {e}", dir.display()))?;
    }
    Ok(())
}

/// Writes `bytes` to `path` through a temporary file beside it and a rename, so that a reader
/// (or a run resumed after a kill) sees the old file or the new one, never a truncated one.
/// Missing parent directories are created.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), String> {
    create_parent(path)?;
    let tmp = tmp_path(path)?;
    std::fs::write(&tmp, bytes)
        .and_then(|()| std::fs::rename(&tmp, path))
        .map_err(|e| {
            let _ = std::fs::remove_file(&tmp);
            format!("{}: cannot write: {e}", path.display())
        })
}

/// A Parquet file written batch by batch into a temporary file and renamed into place by
/// [`ParquetOut::finish`]; dropped unfinished, it leaves nothing behind.
pub struct ParquetOut {
    path: PathBuf,
    tmp: PathBuf,
    writer: Option<ArrowWriter<File>>,
    rows: usize,
}

impl ParquetOut {
    /// Starts `path` with `schema` (Snappy-compressed).
    pub fn create(path: &Path, schema: SchemaRef) -> Result<Self, String> {
        create_parent(path)?;
        let tmp = tmp_path(path)?;
        let err = |e: &dyn std::fmt::Display| format!("{}: {e}", path.display());
        let file = File::create(&tmp).map_err(|e| err(&e))?;
        let props = WriterProperties::builder()
            .set_compression(Compression::SNAPPY)
            .build();
        let writer = ArrowWriter::try_new(file, schema, Some(props)).map_err(|e| err(&e))?;
        Ok(ParquetOut {
            path: path.to_path_buf(),
            tmp,
            writer: Some(writer),
            rows: 0,
        })
    }

    /// Appends a batch.
    pub fn write(&mut self, b: &RecordBatch) -> Result<(), String> {
        let w = self
            .writer
            .as_mut()
            .ok_or_else(|| format!("{}: already finished", self.path.display()))?;
        w.write(b)
            .map_err(|e| format!("{}: {e}", self.path.display()))?;
        self.rows += b.num_rows();
        Ok(())
    }

    /// Rows written so far.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Closes the file and renames it into place.
    pub fn finish(mut self) -> Result<(), String> {
        let err = |e: &dyn std::fmt::Display| format!("{}: {e}", self.path.display());
        if let Some(w) = self.writer.take() {
            w.close().map_err(|e| err(&e))?;
        }
        std::fs::rename(&self.tmp, &self.path).map_err(|e| err(&e))
    }
}

impl Drop for ParquetOut {
    fn drop(&mut self) {
        if self.writer.is_some() {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

/// Writes `batches` (one schema) to `path` atomically.
pub fn write_parquet(
    path: &Path,
    schema: SchemaRef,
    batches: &[RecordBatch],
) -> Result<(), String> {
    let mut out = ParquetOut::create(path, schema)?;
    for b in batches {
        out.write(b)?;
    }
    out.finish()
}

/// Every batch of the Parquet file at `path`.
pub fn read_parquet(path: &Path) -> Result<Vec<RecordBatch>, String> {
    let err = |e: &dyn std::fmt::Display| format!("{}: {e}", path.display());
    let file = File::open(path).map_err(|e| err(&e))?;
    let reader = ParquetRecordBatchReaderBuilder::try_new(file)
        .map_err(|e| err(&e))?
        .build()
        .map_err(|e| err(&e))?;
    reader.map(|b| b.map_err(|e| err(&e))).collect()
}

/// An exclusive advisory lock on a file (created if missing), held until dropped. Shards on
/// one machine or on a shared file system that honours `flock` take turns through it.
pub struct Lock {
    _file: File,
}

impl Lock {
    /// Blocks until `path` is locked.
    pub fn acquire(path: &Path) -> Result<Lock, String> {
        create_parent(path)?;
        let file = std::fs::OpenOptions::new()
            .create(true)
            .truncate(false)
            .write(true)
            .open(path)
            .map_err(|e| format!("{}: cannot open the lock: {e}", path.display()))?;
        use std::os::fd::AsRawFd;
        // SAFETY: flock on a descriptor we own; the lock goes with the descriptor on drop.
        let rc = unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX) };
        if rc != 0 {
            return Err(format!(
                "{}: cannot lock: {}",
                path.display(),
                std::io::Error::last_os_error()
            ));
        }
        Ok(Lock { _file: file })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_atomic_write_replaces_the_file_and_leaves_no_temporary() {
        let dir = std::env::temp_dir().join(format!("md-io-{}", std::process::id()));
        let p = dir.join("a/b.json");
        write_atomic(&p, b"one").unwrap();
        write_atomic(&p, b"two").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"two");
        assert!(!p.with_file_name(".b.json.tmp").exists());
        let _ = std::fs::remove_dir_all(dir);
    }

    #[test]
    fn an_unfinished_parquet_file_leaves_nothing() {
        let dir = std::env::temp_dir().join(format!("md-io-pq-{}", std::process::id()));
        let p = dir.join("x.parquet");
        let schema =
            std::sync::Arc::new(arrow_schema::Schema::new(vec![arrow_schema::Field::new(
                "a",
                arrow_schema::DataType::Int64,
                false,
            )]));
        let b = RecordBatch::try_new(
            schema.clone(),
            vec![std::sync::Arc::new(arrow_array::Int64Array::from(vec![
                1, 2,
            ]))],
        )
        .unwrap();
        {
            let mut out = ParquetOut::create(&p, schema.clone()).unwrap();
            out.write(&b).unwrap();
        }
        assert!(!p.exists() && !dir.join(".x.parquet.tmp").exists());
        write_parquet(&p, schema, &[b]).unwrap();
        let back = read_parquet(&p).unwrap();
        assert_eq!(back.iter().map(|b| b.num_rows()).sum::<usize>(), 2);
        let _ = std::fs::remove_dir_all(dir);
    }
}
