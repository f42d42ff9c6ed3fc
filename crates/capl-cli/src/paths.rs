//! Output paths checked against the command's inputs: an output that resolves (after
//! symlinks, or as a hard link) to an input is refused, so `-o` can never destroy the data it
//! was computed from; a symlinked output is written through to its target.

use std::path::{Path, PathBuf};

use crate::error::{CliError, Result};

/// Where a file at `path` lives: its canonical path if it exists (symlinks followed), the
/// target of a dangling symlink, or the canonical directory joined with the name.
fn resolve(path: &Path) -> PathBuf {
    if let Ok(p) = path.canonicalize() {
        return p;
    }
    let parent = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    if let Ok(target) = std::fs::read_link(path) {
        let t = if target.is_absolute() {
            target
        } else {
            parent.join(target)
        };
        return resolve(&t);
    }
    let dir = parent.canonicalize().unwrap_or(parent);
    match path.file_name() {
        Some(name) => dir.join(name),
        None => dir,
    }
}

/// Whether `a` and `b` are one file (same device and inode), when both exist.
fn same_file(a: &Path, b: &Path) -> bool {
    use std::os::unix::fs::MetadataExt;
    match (std::fs::metadata(a), std::fs::metadata(b)) {
        (Ok(x), Ok(y)) => x.dev() == y.dev() && x.ino() == y.ino(),
        _ => false,
    }
}

/// The path to write the output `flag` `output` to (its symlink target when it is one).
///
/// # Errors
/// [`CliError`] with exit code 2 when it is one of `inputs`.
pub(crate) fn output(flag: &str, output: &Path, inputs: &[&Path]) -> Result<PathBuf> {
    let target = resolve(output);
    for input in inputs {
        if resolve(input) == target || same_file(output, input) {
            return Err(CliError::input(format!(
                "{flag} {} is the input {}: writing it would destroy the data it is made from; \
                 choose another output",
                output.display(),
                input.display()
            )));
        }
    }
    Ok(target)
}

/// A command's optional `-o` and `--plot` (written as `STEM.png` and `STEM.svg`) checked
/// against its `inputs` and optional `--urdf`: the path to write `-o` to.
///
/// # Errors
/// As [`output`], for any of the files.
pub(crate) fn outputs(
    out: Option<&Path>,
    plot: Option<&Path>,
    inputs: &[&Path],
    urdf: Option<&Path>,
) -> Result<Option<PathBuf>> {
    let all: Vec<&Path> = inputs.iter().copied().chain(urdf).collect();
    if let Some(stem) = plot.map(|p| p.with_extension("")) {
        for ext in ["png", "svg"] {
            output("--plot", &stem.with_extension(ext), &all)?;
        }
    }
    out.map(|o| output("-o", o, &all)).transpose()
}
