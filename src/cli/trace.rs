//! `--trace FILE.csv` of `serve` and `device`: one CSV row per tick, streamed to the file.
//!
//! The file is created (and its header written) before the loop starts, so a bad path fails
//! at once; each tick's row goes through a buffered writer, so memory does not grow with the
//! session's length. A write error is kept, the rows after it are dropped, and the error is
//! reported by [`TraceWriter::finish`] at the end instead of stopping the loop.

use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};

/// A CSV trace being written; see the module docs.
#[derive(Debug)]
pub struct TraceWriter {
    path: PathBuf,
    out: BufWriter<File>,
    columns: usize,
    error: Option<io::Error>,
}

impl TraceWriter {
    /// Creates `path` and writes the header line.
    pub fn create(path: &Path, header: Vec<String>) -> Result<Self, String> {
        let file = File::create(path)
            .map_err(|e| format!("cannot create trace file {}: {e}", path.display()))?;
        let mut out = BufWriter::with_capacity(1 << 16, file);
        let error = writeln!(out, "{}", header.join(",")).err();
        Ok(Self { path: path.to_owned(), out, columns: header.len(), error })
    }

    /// Creates the trace if `path` is given.
    pub fn create_if(path: Option<&Path>, header: Vec<String>) -> Result<Option<Self>, String> {
        path.map(|p| Self::create(p, header)).transpose()
    }

    /// Writes one row (its values in column order). After a write error, does nothing.
    pub fn push(&mut self, row: impl IntoIterator<Item = f64>) {
        if self.error.is_some() {
            return;
        }
        if let Err(e) = self.write_row(row) {
            self.error = Some(e);
        }
    }

    fn write_row(&mut self, row: impl IntoIterator<Item = f64>) -> io::Result<()> {
        let mut n = 0;
        for v in row {
            if n > 0 {
                self.out.write_all(b",")?;
            }
            write!(self.out, "{v}")?;
            n += 1;
        }
        debug_assert_eq!(n, self.columns, "a trace row must have one value per column");
        self.out.write_all(b"\n")
    }

    /// Flushes the file; the first write error of the whole run, if any, naming the file.
    pub fn finish(mut self) -> Result<(), String> {
        let result = match self.error.take() {
            Some(e) => Err(e),
            None => self.out.flush(),
        };
        result.map_err(|e| format!("cannot write trace file {}: {e}", self.path.display()))
    }

    /// [`TraceWriter::finish`] if there is a trace.
    pub fn finish_if(trace: Option<Self>) -> Result<(), String> {
        trace.map_or(Ok(()), Self::finish)
    }
}

/// `trace.csv` → `trace.near.csv`: one file per user.
pub fn user_path(path: &Path, user: &str) -> PathBuf {
    let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let name = match path.extension() {
        Some(ext) => format!("{stem}.{user}.{}", ext.to_string_lossy()),
        None => format!("{stem}.{user}"),
    };
    path.with_file_name(name)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_are_streamed_after_the_header() {
        let path =
            std::env::temp_dir().join(format!("steadyhand-trace-{}.csv", std::process::id()));
        let mut w = TraceWriter::create(&path, vec!["t".into(), "x".into()]).unwrap();
        w.push([0.0, 1.5]);
        w.push([0.001, -2.0]);
        w.finish().unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "t,x\n0,1.5\n0.001,-2\n");
        std::fs::remove_file(&path).unwrap();
    }

    #[test]
    fn a_bad_path_fails_at_creation_naming_it() {
        let e =
            TraceWriter::create(Path::new("/nonexistent-dir/x.csv"), vec!["t".into()]).unwrap_err();
        assert!(e.contains("/nonexistent-dir/x.csv"), "{e}");
    }

    #[cfg(target_os = "linux")]
    #[test]
    fn a_write_error_is_reported_at_the_end() {
        let mut w = TraceWriter::create(Path::new("/dev/full"), vec!["t".into()]).unwrap();
        for i in 0..100_000 {
            w.push([i as f64]);
        }
        let e = w.finish().unwrap_err();
        assert!(e.contains("/dev/full"), "{e}");
    }
}
