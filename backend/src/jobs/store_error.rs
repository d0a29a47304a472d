//! The store's error and its atomic file write (shared by the database, the files and the store).

use std::io::Write;
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("database: {0}")]
    Db(#[from] rusqlite::Error),
    #[error("database: {0}")]
    Sql(String),
    /// The database connection was lost (its transaction did not commit).
    #[error("database connection: {0}")]
    Connection(String),
    #[error("object store: {0}")]
    Object(String),
    #[error("file {path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("stored JSON: {0}")]
    Json(#[from] serde_json::Error),
    #[error("invalid job id")]
    BadId,
    #[error("database lock poisoned")]
    Poisoned,
}

/// Writes `bytes` to `path` atomically: temp file in the same folder, fsync, rename, fsync the folder.
///
/// # Errors
/// [`StoreError::Io`] on any file-system failure.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), StoreError> {
    let io = |source| StoreError::Io { path: path.to_owned(), source };
    // A bare file name (`-o scene.glb`) has the empty path as its parent: the current folder.
    let dir = match path.parent().ok_or_else(|| io(std::io::Error::other("no parent folder")))? {
        d if d.as_os_str().is_empty() => Path::new("."),
        d => d,
    };
    std::fs::create_dir_all(dir).map_err(io)?;
    let tmp = dir.join(format!(
        ".{}.tmp-{:016x}",
        path.file_name().map(|n| n.to_string_lossy()).unwrap_or_default(),
        rand::random::<u64>()
    ));
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        drop(f);
        std::fs::rename(&tmp, path)?;
        std::fs::File::open(dir)?.sync_all()
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result.map_err(io)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_bare_file_name_is_written_in_the_current_folder() {
        let name = format!("zs-write-atomic-{:016x}.txt", rand::random::<u64>());
        write_atomic(Path::new(&name), b"bytes").unwrap();
        assert_eq!(std::fs::read(&name).unwrap(), b"bytes");
        std::fs::remove_file(&name).unwrap();
    }
}
