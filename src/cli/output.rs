//! What every command shares: [`Failure`] (a message and the exit code it maps to: 2 for bad
//! input, naming the file and the problem; 1 for an I/O failure writing an output), and the checks
//! on output paths made before the work that fills them.
//!
//! Limits: the checks look at folders and names only; permissions are left to the write itself.

use std::path::Path;

/// A failure with the exit code it maps to.
pub struct Failure {
    pub code: u8,
    pub message: String,
}

/// Refuses an output path that cannot be written before the work that fills it (a fit can
/// take minutes, and it was lost when the write failed at the end): its folder must exist, and
/// the path must not be a folder. Permissions are left to the write itself.
pub fn check_output(path: &Path) -> Result<(), Failure> {
    let folder = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    let problem = if path.is_dir() {
        "is a folder, not a file to write".to_string()
    } else if !folder.is_dir() {
        format!(
            "cannot be written: the folder {} does not exist",
            folder.display()
        )
    } else {
        return Ok(());
    };
    Err(Failure {
        code: 2,
        message: format!("{}: {problem}", path.display()),
    })
}

/// Whether two paths name one file, whether or not it exists yet (outputs need not): their
/// folders resolved, then the file names compared.
pub fn same_file(a: &Path, b: &Path) -> bool {
    let resolve = |p: &Path| {
        let folder = match p.parent() {
            Some(f) if !f.as_os_str().is_empty() => f,
            _ => Path::new("."),
        };
        let name = p.file_name()?;
        let real = std::fs::canonicalize(p).ok();
        real.or_else(|| Some(std::fs::canonicalize(folder).ok()?.join(name)))
    };
    match (resolve(a), resolve(b)) {
        (Some(x), Some(y)) => x == y,
        _ => a == b,
    }
}

pub fn input_error(path: &Path, problem: impl std::fmt::Display) -> Failure {
    Failure {
        code: 2,
        message: format!("{}: {problem}", path.display()),
    }
}

/// Writes an output file; a failure is exit code 1, naming the file.
pub fn write_file(path: &Path, bytes: &[u8]) -> Result<(), Failure> {
    std::fs::write(path, bytes).map_err(|e| Failure {
        code: 1,
        message: format!("{}: {e}", path.display()),
    })
}
