//! Output writers on a large scene (issue 10: the measurements that were ignored tests):
//! a synthetic 100 k-pose scene (10 runs, 4 trajectories) written as TUM, JSON (and CSV,
//! Parquet with `tables`), as SVG plots, and as a Rerun `.rrd` (with `viz`).
//!
//! Baseline in the same run: the same poses formatted as plain text lines (`t x y yaw`) into
//! a buffered file, the least any text writer must do. Targets (checked; exit status 1 on a
//! miss): every trajectory file within [`RATIO_TARGET`] × the baseline; the plots and the
//! `.rrd` within [`SCENE_TARGET_S`] each.
//!
//! ```sh
//! cargo bench --no-default-features --bench outputs
//! cargo bench --bench outputs            # with CSV, Parquet and the .rrd (slow to build)
//! ```

#[path = "../tests/support/demo.rs"]
mod demo;
use demo::synthetic_scene;
use odocal::output::{write_plots, write_trajectory, Trajectory, TrajectoryFormat};
use std::io::Write;
use std::time::Instant;

/// A trajectory writer may take at most this many times the plain-text baseline.
const RATIO_TARGET: f64 = 4.0;
/// Plots of the whole scene, and its `.rrd`, at most this long, s.
const SCENE_TARGET_S: f64 = 5.0;

fn baseline_s(t: &Trajectory, path: &std::path::Path) -> f64 {
    let t0 = Instant::now();
    let mut w = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    for i in 0..t.t_ns.len() {
        writeln!(w, "{} {} {} {}", t.t_ns[i], t.x[i], t.y[i], t.yaw[i]).unwrap();
    }
    w.flush().unwrap();
    t0.elapsed().as_secs_f64()
}

fn best_of<F: FnMut() -> f64>(n: usize, mut f: F) -> f64 {
    (0..n).map(|_| f()).fold(f64::INFINITY, f64::min)
}

fn main() {
    let scene = synthetic_scene(10, 1248);
    let traj = &scene.trajectories[1];
    let dir = tempfile::tempdir().unwrap();
    let base = best_of(3, || baseline_s(traj, &dir.path().join("base.txt")));
    println!(
        "scene: {} trajectories × {} poses; baseline (plain text lines): {:.3} s",
        scene.trajectories.len(),
        traj.t_ns.len(),
        base
    );
    let mut formats = vec![TrajectoryFormat::Tum, TrajectoryFormat::Json];
    if cfg!(feature = "tables") {
        formats.extend([TrajectoryFormat::Csv, TrajectoryFormat::Parquet]);
    }
    let mut misses = Vec::new();
    println!("| output | MB | time s | ratio to baseline | target |");
    println!("|---|---:|---:|---:|---|");
    for f in formats {
        let path = dir.path().join(format!("big.{f}"));
        let secs = best_of(3, || {
            let _ = std::fs::remove_file(&path);
            let t0 = Instant::now();
            write_trajectory(traj, &path, f, false).unwrap();
            t0.elapsed().as_secs_f64()
        });
        let mb = std::fs::metadata(&path).unwrap().len() as f64 / 1e6;
        let ratio = secs / base;
        let ok = ratio <= RATIO_TARGET;
        println!(
            "| {f} | {mb:.2} | {secs:.3} | {ratio:.2} | ≤ {RATIO_TARGET} {} |",
            if ok { "ok" } else { "MISS" }
        );
        if !ok {
            misses.push(format!("{f}: {ratio:.2}× the baseline"));
        }
    }
    let t0 = Instant::now();
    let files = write_plots(&scene, &dir.path().join("plots"), false).unwrap();
    let secs = t0.elapsed().as_secs_f64();
    let mb: f64 = files
        .iter()
        .map(|f| std::fs::metadata(f).unwrap().len() as f64 / 1e6)
        .sum();
    let ok = secs <= SCENE_TARGET_S;
    println!(
        "| {} SVG plots | {mb:.2} | {secs:.3} | {:.1} | ≤ {SCENE_TARGET_S} s {} |",
        files.len(),
        secs / base,
        if ok { "ok" } else { "MISS" }
    );
    if !ok {
        misses.push(format!("plots: {secs:.2} s"));
    }
    #[cfg(feature = "viz")]
    {
        use odocal::output::rerun_log::{log_scene, RerunTarget};
        let path = dir.path().join("big.rrd");
        let t0 = Instant::now();
        log_scene(&scene, &RerunTarget::Save(path.clone()), false).unwrap();
        let secs = t0.elapsed().as_secs_f64();
        let mb = std::fs::metadata(&path).unwrap().len() as f64 / 1e6;
        let ok = secs <= SCENE_TARGET_S;
        println!(
            "| .rrd (whole scene) | {mb:.2} | {secs:.3} | {:.1} | ≤ {SCENE_TARGET_S} s {} |",
            secs / base,
            if ok { "ok" } else { "MISS" }
        );
        if !ok {
            misses.push(format!(".rrd: {secs:.2} s"));
        }
    }
    if !misses.is_empty() {
        eprintln!("targets missed: {}", misses.join("; "));
        std::process::exit(1);
    }
}
