//! The small files the bench keeps between runs (the allocation table, the
//! emulated ESCs' parameters): read when present, written whole.

use std::io::ErrorKind;
use std::path::Path;

/// The file's text; `None` when it does not exist yet (the first run).
pub fn read_if_present(path: &Path) -> std::io::Result<Option<String>> {
    match std::fs::read_to_string(path) {
        Ok(text) => Ok(Some(text)),
        Err(error) if error.kind() == ErrorKind::NotFound => Ok(None),
        Err(error) => Err(error),
    }
}

/// Writes `text` whole: its folder made if missing, a temporary file beside
/// it, then a rename, so a crash leaves the old file or the new one, never
/// half of one.
pub fn write_whole(path: &Path, text: &str) -> std::io::Result<()> {
    if let Some(folder) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(folder)?;
    }
    let mut temporary = path.as_os_str().to_owned();
    temporary.push(".tmp");
    std::fs::write(&temporary, text)?;
    std::fs::rename(&temporary, path)
}
