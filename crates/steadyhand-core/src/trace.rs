//! The simulator's output: one row per step, stored column by column.
//!
//! Vector signals of an N-DOF run are stored row-major (`steps × N`), so a column for one
//! step is `&col[k*N..(k+1)*N]`. The CSV form has exactly the columns of [`COLUMNS`], in that
//! order, in SI units; for N > 1 each vector column `c` becomes `c_0,…,c_{N−1}`.

use std::io::{self, BufRead, Write};

use crate::analysis::HandImpedance;
use crate::column_pool;
use crate::environment::WallParams;
use crate::error::ParamError;
use crate::world::ProbeContact;

/// Column names of a trace, in CSV order. `tau1`/`tau2` are the delays (s) in force for the
/// samples sent at that step; `f_e_recv` is the feedback rendered at the device in F_e's sign
/// convention (α·F_e(t − τ2) for MMSP and none).
pub const COLUMNS: [&str; 14] = [
    "t", "f_h", "x_m", "v_m", "x_h", "v_h", "x_mr", "v_mr", "x_e", "v_e", "f_e", "f_e_recv",
    "tau1", "tau2",
];

/// Columns that hold one value per DOF (all but `t`, `tau1`, `tau2`).
fn is_vector_column(name: &str) -> bool {
    !matches!(name, "t" | "tau1" | "tau2")
}

/// A recorded run. Metadata (`dof`, `dt`, `walls`) is what the metrics need besides the
/// columns.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Trace {
    /// Degrees of freedom N.
    pub dof: usize,
    /// Step (s).
    pub dt: f64,
    /// The VE's walls, for penetration and contact in the metrics.
    pub walls: Vec<WallParams>,
    /// Time (s).
    pub t: Vec<f64>,
    /// Operator force F_h (N).
    pub f_h: Vec<f64>,
    /// Device position x_m (m).
    pub x_m: Vec<f64>,
    /// Device velocity ẋ_m (m/s).
    pub v_m: Vec<f64>,
    /// Position sent to the VE: x_h (MMSP) or x_m (none) (m).
    pub x_h: Vec<f64>,
    /// Its velocity (m/s).
    pub v_h: Vec<f64>,
    /// Reference fed to the VE, x_mr (m).
    pub x_mr: Vec<f64>,
    /// Its velocity (m/s).
    pub v_mr: Vec<f64>,
    /// Probe position x_e (m).
    pub x_e: Vec<f64>,
    /// Probe velocity (m/s).
    pub v_e: Vec<f64>,
    /// F_e computed by the VE (N).
    pub f_e: Vec<f64>,
    /// Feedback rendered at the device (N), see [`COLUMNS`].
    pub f_e_recv: Vec<f64>,
    /// τ1 (s) for the sample sent at this step.
    pub tau1: Vec<f64>,
    /// τ2 (s) for the sample sent at this step.
    pub tau2: Vec<f64>,
    /// The probe's contact at each step as its world found it (see
    /// [`crate::World::probe_contact`]); empty when the metrics find contact from `walls`
    /// instead. Not a CSV column.
    pub contacts: Vec<ProbeContact>,
    /// The online hand estimate (K̂_h, B̂_h) at each step (`[model.hand] estimate =
    /// "online"`, [`crate::hand::HandEstimator`]); empty otherwise. Not a CSV column.
    pub hand: Vec<HandImpedance>,
}

impl Trace {
    /// An empty trace with room for `steps` rows.
    ///
    /// The columns reuse storage that traces dropped earlier on this thread left behind
    /// (module `column_pool`): memory already mapped, so a sweep of runs does not take a page
    /// fault for every 4 KiB it writes.
    pub fn with_capacity(dof: usize, dt: f64, walls: Vec<WallParams>, steps: usize) -> Self {
        let v = || column_pool::take(steps * dof);
        let s = || column_pool::take(steps);
        Self {
            dof,
            dt,
            walls,
            t: s(),
            f_h: v(),
            x_m: v(),
            v_m: v(),
            x_h: v(),
            v_h: v(),
            x_mr: v(),
            v_mr: v(),
            x_e: v(),
            v_e: v(),
            f_e: v(),
            f_e_recv: v(),
            tau1: s(),
            tau2: s(),
            contacts: Vec::new(),
            hand: Vec::new(),
        }
    }

    /// Number of rows (steps).
    pub fn len(&self) -> usize {
        self.t.len()
    }

    /// Whether the probe touches something at step `k`, and how deep (m): the world's own
    /// contact where it recorded one ([`Trace::contacts`]), else the deepest penetration of
    /// x_e into the walls.
    pub fn contact_at(&self, k: usize) -> (bool, f64) {
        self.contact_given_norms(k, self.walls.iter().map(WallParams::normal_norm))
    }

    /// [`Trace::contact_at`] with each wall's ‖normal‖ given (in the order of `walls`),
    /// for a loop over every step that computes them once.
    pub(crate) fn contact_given_norms(
        &self,
        k: usize,
        normal_norms: impl IntoIterator<Item = f64>,
    ) -> (bool, f64) {
        match self.contacts.get(k) {
            Some(c) => (c.touching, c.depth),
            None => {
                let n = self.dof.max(1);
                let x_e = &self.x_e[k * n..(k + 1) * n];
                let depth = self
                    .walls
                    .iter()
                    .zip(normal_norms)
                    .map(|(w, norm)| w.penetration_given_norm(x_e, norm))
                    .fold(0.0, f64::max);
                (depth > 0.0, depth)
            }
        }
    }

    /// Whether the trace has no rows.
    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }

    /// A column by its CSV name (see [`COLUMNS`]).
    pub fn column(&self, name: &str) -> Option<&[f64]> {
        Some(match name {
            "t" => &self.t,
            "f_h" => &self.f_h,
            "x_m" => &self.x_m,
            "v_m" => &self.v_m,
            "x_h" => &self.x_h,
            "v_h" => &self.v_h,
            "x_mr" => &self.x_mr,
            "v_mr" => &self.v_mr,
            "x_e" => &self.x_e,
            "v_e" => &self.v_e,
            "f_e" => &self.f_e,
            "f_e_recv" => &self.f_e_recv,
            "tau1" => &self.tau1,
            "tau2" => &self.tau2,
            _ => return None,
        })
    }

    fn column_mut(&mut self, name: &str) -> Option<&mut Vec<f64>> {
        Some(match name {
            "t" => &mut self.t,
            "f_h" => &mut self.f_h,
            "x_m" => &mut self.x_m,
            "v_m" => &mut self.v_m,
            "x_h" => &mut self.x_h,
            "v_h" => &mut self.v_h,
            "x_mr" => &mut self.x_mr,
            "v_mr" => &mut self.v_mr,
            "x_e" => &mut self.x_e,
            "v_e" => &mut self.v_e,
            "f_e" => &mut self.f_e,
            "f_e_recv" => &mut self.f_e_recv,
            "tau1" => &mut self.tau1,
            "tau2" => &mut self.tau2,
            _ => return None,
        })
    }

    /// The vector value of column `name` at step `k` (one entry per DOF).
    pub fn at(&self, name: &str, k: usize) -> Option<&[f64]> {
        let col = self.column(name)?;
        let width = if is_vector_column(name) { self.dof } else { 1 };
        col.get(k * width..(k + 1) * width)
    }

    /// A trace built from its columns: `column(name)` gives every name of [`COLUMNS`] its
    /// values, `steps` per scalar column and `steps × dof` (row-major) per vector column,
    /// else the error names the column. For traces that crossed into another language and
    /// back (the Python package writes its CSV with this and [`Trace::write_csv`]).
    pub fn from_columns(
        dof: usize,
        dt: f64,
        walls: Vec<WallParams>,
        mut column: impl FnMut(&str) -> Option<Vec<f64>>,
    ) -> Result<Self, ParamError> {
        let bad = |name: &str, reason: String| ParamError::Invalid { field: name.into(), reason };
        let mut trace = Trace::with_capacity(dof, dt, walls, 0);
        let mut steps = None;
        for name in COLUMNS {
            let values = column(name).ok_or_else(|| bad(name, "missing".into()))?;
            let width = if is_vector_column(name) { dof.max(1) } else { 1 };
            let rows = values.len() / width;
            if values.len() % width != 0 || steps.is_some_and(|s| s != rows) {
                return Err(bad(
                    name,
                    format!(
                        "has {} values; expected {} steps × {width}",
                        values.len(),
                        steps.unwrap_or(rows)
                    ),
                ));
            }
            steps = Some(rows);
            if let Some(col) = trace.column_mut(name) {
                *col = values;
            }
        }
        Ok(trace)
    }

    /// The CSV header for this trace's DOF.
    pub fn csv_header(&self) -> Vec<String> {
        csv_header(self.dof)
    }

    /// Writes the trace as CSV (header + one line per step). Numbers are printed with the
    /// shortest representation that reads back to the same f64.
    pub fn write_csv<W: Write>(&self, mut w: W) -> io::Result<()> {
        writeln!(w, "{}", self.csv_header().join(","))?;
        let mut line = String::with_capacity(256);
        for k in 0..self.len() {
            line.clear();
            for (c, name) in COLUMNS.iter().enumerate() {
                for value in self.at(name, k).unwrap_or_default() {
                    if c > 0 || !line.is_empty() {
                        line.push(',');
                    }
                    line.push_str(&value.to_string());
                }
            }
            writeln!(w, "{line}")?;
        }
        // (A buffered writer's last block would otherwise be written on drop, where an error
        // such as a full disk is lost.)
        w.flush()
    }

    /// Reads a CSV written by [`Trace::write_csv`] back (metadata: `dt` from the first two
    /// rows, no walls).
    pub fn read_csv<R: BufRead>(r: R) -> Result<Self, ParamError> {
        let bad = |reason: String| ParamError::Invalid { field: "csv".into(), reason };
        let mut lines = r.lines();
        let header = lines.next().ok_or_else(|| bad("empty file".into()))?;
        let header = header.map_err(|e| bad(e.to_string()))?;
        let names: Vec<&str> = header.trim().split(',').collect();
        let dof = (1..=crate::MAX_DOF)
            .find(|&n| csv_header(n) == names)
            .ok_or_else(|| bad(format!("unexpected header `{header}`")))?;
        let mut trace = Trace::with_capacity(dof, 0.0, Vec::new(), 0);
        for (row, line) in lines.enumerate() {
            let line = line.map_err(|e| bad(e.to_string()))?;
            let values: Vec<f64> = line
                .split(',')
                .map(|s| s.trim().parse::<f64>())
                .collect::<Result<_, _>>()
                .map_err(|e| bad(format!("row {}: {e}", row + 1)))?;
            if values.len() != names.len() {
                return Err(bad(format!("row {} has {} fields", row + 1, values.len())));
            }
            let mut it = values.into_iter();
            for name in COLUMNS {
                let width = if is_vector_column(name) { dof } else { 1 };
                let col = trace.column_mut(name).expect("COLUMNS are all known");
                col.extend(it.by_ref().take(width));
            }
        }
        trace.dt = match trace.t.as_slice() {
            [t0, t1, ..] => t1 - t0,
            _ => 0.0,
        };
        Ok(trace)
    }
}

impl Drop for Trace {
    /// Leaves the columns' storage to the next trace of this thread (module `column_pool`).
    fn drop(&mut self) {
        for name in COLUMNS {
            if let Some(column) = self.column_mut(name) {
                column_pool::give(std::mem::take(column));
            }
        }
    }
}

/// The CSV header for `dof` degrees of freedom.
pub fn csv_header(dof: usize) -> Vec<String> {
    let mut out = Vec::new();
    for name in COLUMNS {
        if dof > 1 && is_vector_column(name) {
            out.extend((0..dof).map(|i| format!("{name}_{i}")));
        } else {
            out.push(name.to_owned());
        }
    }
    out
}
