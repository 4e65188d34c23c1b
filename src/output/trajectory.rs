//! Trajectory files for other tools: TUM (evo, rpg tools), CSV and Parquet (pandas, polars,
//! spreadsheets; Parquet through arrow-rs' `parquet`, feature `tables`) and JSON. All are written atomically and
//! refuse to overwrite without `force` (see [`super::atomic`]).
//!
//! Columns of the table formats (CSV, Parquet, JSON):
//!
//! | column    | type | meaning                                              |
//! |-----------|------|------------------------------------------------------|
//! | `t_ns`    | i64  | recording time, ns since the Unix epoch              |
//! | `t_s`     | f64  | the same in seconds                                  |
//! | `x_m`     | f64  | position x in the world (ground-truth map) frame, m |
//! | `y_m`     | f64  | position y, m                                        |
//! | `yaw_rad` | f64  | heading, rad (not wrapped)                           |
//! | `run`     | i64  | run index (−1: not in a run)                         |
//! | `leg`     | i64  | leg index within the run (−1: not in a leg)          |
//!
//! JSON is one object of columns (compact, and `polars.DataFrame(obj["columns"])` or
//! `pandas.DataFrame(obj["columns"])` reads it directly):
//! `{"method": "umbmark", "num_poses": N, "columns": {"t_ns": [...], "t_s": [...], ...}}`.
//! Non-finite numbers are written as `null` in JSON and as NaN in CSV/Parquet; TUM leaves
//! such poses out. TUM time is seconds with exactly nine decimals (exact nanoseconds).

use super::atomic::write_atomic;
use super::Trajectory;
use anyhow::{bail, Result};
use std::fmt;
use std::io::Write;
use std::path::Path;
use std::str::FromStr;

/// A trajectory file format.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum TrajectoryFormat {
    /// `t x y z qx qy qz qw` per line (t in s), z = 0.
    Tum,
    /// Comma-separated with a header (feature `tables`).
    Csv,
    /// Apache Parquet (feature `tables`).
    Parquet,
    /// One JSON object of columns.
    Json,
}

impl TrajectoryFormat {
    /// All formats, for help texts.
    pub const ALL: [TrajectoryFormat; 4] = [Self::Tum, Self::Csv, Self::Parquet, Self::Json];

    /// The lower-case name used on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::Tum => "tum",
            Self::Csv => "csv",
            Self::Parquet => "parquet",
            Self::Json => "json",
        }
    }

    /// Guesses the format from a file extension (`.tum`/`.txt`, `.csv`, `.parquet`/`.pq`,
    /// `.json`).
    pub fn from_path(path: &Path) -> Option<Self> {
        let ext = path.extension()?.to_str()?.to_ascii_lowercase();
        match ext.as_str() {
            "tum" | "txt" => Some(Self::Tum),
            "csv" => Some(Self::Csv),
            "parquet" | "pq" => Some(Self::Parquet),
            "json" => Some(Self::Json),
            _ => None,
        }
    }
}

impl fmt::Display for TrajectoryFormat {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for TrajectoryFormat {
    type Err = anyhow::Error;

    fn from_str(s: &str) -> Result<Self> {
        let lower = s.trim().to_ascii_lowercase();
        Self::ALL
            .into_iter()
            .find(|f| f.name() == lower)
            .ok_or_else(|| {
                anyhow::anyhow!(
                    "unknown trajectory format {s:?}; use one of tum, csv, parquet, json"
                )
            })
    }
}

/// Writes `traj` to `path` in `format`, atomically; refuses to replace an existing file
/// unless `force`.
pub fn write_trajectory(
    traj: &Trajectory,
    path: &Path,
    format: TrajectoryFormat,
    force: bool,
) -> Result<()> {
    let cols =
        Columns::new(traj).map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))?;
    match format {
        TrajectoryFormat::Tum => write_atomic(path, force, |w| write_tum(&cols, w)),
        TrajectoryFormat::Json => write_atomic(path, force, |w| write_json(&cols, w)),
        TrajectoryFormat::Csv => write_atomic(path, force, |w| write_csv(&cols, w)),
        TrajectoryFormat::Parquet => write_parquet(&cols, path, force),
    }
}

/// A validated view of a trajectory with `run`/`leg` filled in (−1 when the trajectory
/// carries no run/leg ids).
struct Columns<'a> {
    method: &'a str,
    t_ns: &'a [i64],
    x: &'a [f64],
    y: &'a [f64],
    yaw: &'a [f64],
    run: Vec<i64>,
    leg: Vec<i64>,
}

impl<'a> Columns<'a> {
    fn new(t: &'a Trajectory) -> Result<Self> {
        let n = t.t_ns.len();
        for (name, len) in [("x", t.x.len()), ("y", t.y.len()), ("yaw", t.yaw.len())] {
            if len != n {
                bail!(
                    "trajectory {:?} has {n} timestamps but {len} {name} values",
                    t.method
                );
            }
        }
        Ok(Columns {
            method: &t.method,
            t_ns: &t.t_ns,
            x: &t.x,
            y: &t.y,
            yaw: &t.yaw,
            run: ids_or_unset(&t.run, n, "run", &t.method)?,
            leg: ids_or_unset(&t.leg, n, "leg", &t.method)?,
        })
    }

    fn len(&self) -> usize {
        self.t_ns.len()
    }

    fn t_s(&self) -> Vec<f64> {
        self.t_ns.iter().map(|&t| t as f64 * 1e-9).collect()
    }
}

/// An empty id column means "unknown" (−1 everywhere); otherwise it must match `n`.
fn ids_or_unset(ids: &[i64], n: usize, name: &str, method: &str) -> Result<Vec<i64>> {
    match ids.len() {
        0 => Ok(vec![-1; n]),
        len if len == n => Ok(ids.to_vec()),
        len => bail!("trajectory {method:?} has {n} timestamps but {len} {name} ids"),
    }
}

/// Seconds with exactly nine decimals, exact for any i64 nanosecond stamp (also negative).
pub fn format_seconds(t_ns: i64) -> String {
    let sign = if t_ns < 0 { "-" } else { "" };
    let abs = t_ns.unsigned_abs();
    format!("{sign}{}.{:09}", abs / 1_000_000_000, abs % 1_000_000_000)
}

/// Unit quaternion (qx, qy, qz, qw) of a rotation by `yaw` about z.
pub fn yaw_quaternion(yaw: f64) -> [f64; 4] {
    let (s, c) = (0.5 * yaw).sin_cos();
    [0.0, 0.0, s, c]
}

/// TUM: a `#` header, then `t x y z qx qy qz qw` per pose, space separated. Poses with a
/// non-finite x, y or yaw are left out (TUM readers cannot parse them).
fn write_tum(c: &Columns<'_>, w: &mut impl Write) -> Result<()> {
    writeln!(w, "# odocal trajectory: {}", c.method)?;
    writeln!(w, "# timestamp tx ty tz qx qy qz qw")?;
    for i in 0..c.len() {
        if !(c.x[i].is_finite() && c.y[i].is_finite() && c.yaw[i].is_finite()) {
            continue;
        }
        let [qx, qy, qz, qw] = yaw_quaternion(c.yaw[i]);
        writeln!(
            w,
            "{} {} {} 0 {qx} {qy} {qz} {qw}",
            format_seconds(c.t_ns[i]),
            c.x[i],
            c.y[i]
        )?;
    }
    Ok(())
}

#[derive(serde::Serialize)]
struct JsonColumns<'a> {
    t_ns: &'a [i64],
    t_s: Vec<f64>,
    x_m: &'a [f64],
    y_m: &'a [f64],
    yaw_rad: &'a [f64],
    run: &'a [i64],
    leg: &'a [i64],
}

#[derive(serde::Serialize)]
struct JsonTrajectory<'a> {
    method: &'a str,
    num_poses: usize,
    columns: JsonColumns<'a>,
}

fn write_json(c: &Columns<'_>, w: &mut impl Write) -> Result<()> {
    let doc = JsonTrajectory {
        method: c.method,
        num_poses: c.len(),
        columns: JsonColumns {
            t_ns: c.t_ns,
            t_s: c.t_s(),
            x_m: c.x,
            y_m: c.y,
            yaw_rad: c.yaw,
            run: &c.run,
            leg: &c.leg,
        },
    };
    serde_json::to_writer(&mut *w, &doc)?;
    writeln!(w)?;
    Ok(())
}

/// CSV with a header, floats in their shortest round-trip form (`zmij`, as polars writes
/// them: the same bytes as polars' `CsvWriter`), integers exact.
fn write_csv(c: &Columns<'_>, w: &mut impl Write) -> Result<()> {
    let mut w = std::io::BufWriter::new(w);
    writeln!(w, "t_ns,t_s,x_m,y_m,yaw_rad,run,leg")?;
    let mut ints = itoa::Buffer::new();
    let mut floats = zmij::Buffer::new();
    for (i, t_s) in c.t_s().into_iter().enumerate() {
        w.write_all(ints.format(c.t_ns[i]).as_bytes())?;
        for v in [t_s, c.x[i], c.y[i], c.yaw[i]] {
            w.write_all(b",")?;
            w.write_all(floats.format(v).as_bytes())?;
        }
        for id in [c.run[i], c.leg[i]] {
            w.write_all(b",")?;
            w.write_all(ints.format(id).as_bytes())?;
        }
        w.write_all(b"\n")?;
    }
    w.flush()?;
    Ok(())
}

/// The columns as an Arrow record batch: t_ns int64, t_s/x_m/y_m/yaw_rad float64, run/leg
/// int64.
#[cfg(feature = "tables")]
fn record_batch(c: &Columns<'_>) -> Result<arrow_array::RecordBatch> {
    use arrow_array::{ArrayRef, Float64Array, Int64Array};
    use std::sync::Arc;
    let f = |v: Vec<f64>| Arc::new(Float64Array::from(v)) as ArrayRef;
    let i = |v: Vec<i64>| Arc::new(Int64Array::from(v)) as ArrayRef;
    Ok(arrow_array::RecordBatch::try_from_iter([
        ("t_ns", i(c.t_ns.to_vec())),
        ("t_s", f(c.t_s())),
        ("x_m", f(c.x.to_vec())),
        ("y_m", f(c.y.to_vec())),
        ("yaw_rad", f(c.yaw.to_vec())),
        ("run", i(c.run.to_vec())),
        ("leg", i(c.leg.to_vec())),
    ])?)
}

#[cfg(feature = "tables")]
fn write_parquet(c: &Columns<'_>, path: &Path, force: bool) -> Result<()> {
    let rb = record_batch(c)?;
    write_atomic(path, force, |w| {
        let props = crate::export::batch::parquet_properties();
        let mut pw = parquet::arrow::ArrowWriter::try_new(w, rb.schema(), Some(props))?;
        pw.write(&rb)?;
        pw.close()?;
        Ok(())
    })
}

#[cfg(not(feature = "tables"))]
fn write_parquet(_c: &Columns<'_>, path: &Path, _force: bool) -> Result<()> {
    bail!(
        "cannot write {}: {}; or use --format csv|tum|json",
        path.display(),
        crate::features::missing("Parquet output", "tables")
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn traj(n: usize) -> Trajectory {
        Trajectory {
            method: "nominal".into(),
            t_ns: (0..n as i64)
                .map(|i| 1_700_000_000_123_456_789 + i * 10_000_000)
                .collect(),
            x: (0..n).map(|i| i as f64 * 0.01).collect(),
            y: (0..n).map(|i| (i as f64 * 0.1).sin()).collect(),
            yaw: (0..n).map(|i| i as f64 * 0.05).collect(),
            run: vec![],
            leg: vec![],
        }
    }

    #[test]
    fn format_parse_and_names() {
        for f in TrajectoryFormat::ALL {
            assert_eq!(f.name().parse::<TrajectoryFormat>().unwrap(), f);
        }
        assert_eq!(
            " TUM ".parse::<TrajectoryFormat>().unwrap(),
            TrajectoryFormat::Tum
        );
        let e = "xls".parse::<TrajectoryFormat>().unwrap_err().to_string();
        assert!(e.contains("tum, csv, parquet, json"), "{e}");
        assert_eq!(
            TrajectoryFormat::from_path(Path::new("a/b.PQ")),
            Some(TrajectoryFormat::Parquet)
        );
    }

    #[test]
    fn seconds_are_exact() {
        assert_eq!(
            format_seconds(1_700_000_000_123_456_789),
            "1700000000.123456789"
        );
        assert_eq!(format_seconds(5), "0.000000005");
        assert_eq!(format_seconds(-1_500_000_000), "-1.500000000");
        assert_eq!(format_seconds(i64::MIN), "-9223372036.854775808");
    }

    #[test]
    fn quaternion_is_unit_and_recovers_yaw() {
        for yaw in [-3.0, -0.5, 0.0, 1.0, 3.1, 7.0] {
            let [qx, qy, qz, qw] = yaw_quaternion(yaw);
            assert!((qx * qx + qy * qy + qz * qz + qw * qw - 1.0).abs() < 1e-12);
            let back = 2.0 * qz.atan2(qw);
            assert!(crate::model::odometry::wrap_angle(back - yaw).abs() < 1e-12);
        }
    }

    #[test]
    fn tum_lines() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("t.tum");
        write_trajectory(&traj(3), &p, TrajectoryFormat::Tum, false).unwrap();
        let s = std::fs::read_to_string(&p).unwrap();
        let rows: Vec<&str> = s.lines().filter(|l| !l.starts_with('#')).collect();
        assert_eq!(rows.len(), 3);
        let f: Vec<&str> = rows[1].split(' ').collect();
        assert_eq!(f.len(), 8);
        assert_eq!(f[0], "1700000000.133456789");
        assert_eq!(f[3], "0");
        let mut t = traj(3);
        t.x[1] = f64::NAN;
        write_trajectory(&t, &p, TrajectoryFormat::Tum, true).unwrap();
        let s = std::fs::read_to_string(&p).unwrap();
        assert_eq!(s.lines().filter(|l| !l.starts_with('#')).count(), 2);
    }

    #[test]
    fn json_columns() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("t.json");
        write_trajectory(&traj(4), &p, TrajectoryFormat::Json, false).unwrap();
        let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&p).unwrap()).unwrap();
        assert_eq!(v["num_poses"], 4);
        assert_eq!(v["method"], "nominal");
        assert_eq!(v["columns"]["run"][2], -1);
        assert_eq!(v["columns"]["t_ns"][0], 1_700_000_000_123_456_789_i64);
        assert_eq!(v["columns"]["x_m"].as_array().unwrap().len(), 4);
    }

    #[test]
    fn mismatched_lengths_are_an_error() {
        let mut t = traj(3);
        t.yaw.pop();
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("t.tum");
        let e = write_trajectory(&t, &p, TrajectoryFormat::Tum, false).unwrap_err();
        assert!(e.to_string().contains("2 yaw values"), "{e}");
        assert!(!p.exists());
        t.yaw.push(0.0);
        t.run = vec![1];
        assert!(write_trajectory(&t, &p, TrajectoryFormat::Json, false).is_err());
    }

    #[test]
    fn csv_lines() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("t.csv");
        let mut t = traj(2);
        t.x[1] = 0.1 + 0.2;
        t.yaw[0] = f64::NAN;
        write_trajectory(&t, &p, TrajectoryFormat::Csv, false).unwrap();
        let text = std::fs::read_to_string(&p).unwrap();
        let mut lines = text.lines();
        assert_eq!(lines.next(), Some("t_ns,t_s,x_m,y_m,yaw_rad,run,leg"));
        let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
        assert_eq!(rows.len(), 2);
        assert_eq!(rows[1][2], "0.30000000000000004");
        assert_eq!(rows[0][4], "NaN");
        for (r, i) in rows.iter().zip(0..) {
            assert_eq!(r[0], t.t_ns[i].to_string());
            assert_eq!(r[1].parse::<f64>().unwrap(), t.t_ns[i] as f64 * 1e-9);
            assert_eq!(r[3].parse::<f64>().unwrap(), t.y[i]);
            // No run/leg ids in this trajectory: −1.
            assert_eq!((r[5], r[6]), ("-1", "-1"));
        }
    }

    #[cfg(not(feature = "tables"))]
    #[test]
    fn tables_need_feature() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("t.parquet");
        let e = write_trajectory(&traj(2), &p, TrajectoryFormat::Parquet, false).unwrap_err();
        assert!(e.to_string().contains("--features full"), "{e}");
    }
}
