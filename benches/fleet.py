"""Recordings per second of a fleet run three ways, in one run on this machine (docs/fleet.md,
"Measured: throughput"):

- serial CLI loop: one ``odocal calibrate --each --results T.csv REC`` process per recording,
  one after the other (what a shell ``for`` loop does; each process decompresses on all cores);
- ``odocal.fleet.calibrate(engine="local")``: a process pool of one worker per core;
- ``odocal.fleet.calibrate(engine="ray")``: Ray Data on a local Ray with one CPU per core.

All three make the same rows (checked). Each path runs in its own child process, so the peak
resident set size of its workers is measured apart: getrusage(RUSAGE_CHILDREN) for the CLI
processes and the pool's workers, VmHWM of the Ray worker processes (read from /proc before
Ray shuts down) for Ray.

    .venv/bin/python benches/fleet.py [--robots 3] [--days 8] [--cli target/debug/odocal]

Run by hand (not in CI). The ``odocal`` package of the venv and the ``--cli`` binary should be
built in the same cargo profile for the ratios to compare the engines, not the builds.
"""

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from doc_section import WRITE_DOCS, WRITE_DOCS_HELP, out, write_section  # noqa: E402

PATTERN = "{robot}/{date}.mcap"


def uris(fleet):
    found = []
    for d in sorted(os.listdir(fleet)):
        p = os.path.join(fleet, d)
        if os.path.isdir(p):
            found += [os.path.join(p, f) for f in sorted(os.listdir(p)) if f.endswith(".mcap")]
    return found


def children_peak_mb():
    return resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024


def ray_workers_peak_mb():
    """Peak RSS (VmHWM) of each live Ray task worker process, MB."""
    peaks = []
    for pid in os.listdir("/proc"):
        if not pid.isdigit():
            continue
        try:
            with open(f"/proc/{pid}/cmdline", "rb") as f:
                cmd = f.read().decode(errors="replace")
            # Task workers: idle again after their tasks, or still in one. Not Ray's own
            # actors and agents (_StatsActor, DashboardAgent, ...).
            title = cmd.split("\0")[0]
            if title != "ray::IDLE" and "_ray_task" not in title:
                continue
            with open(f"/proc/{pid}/status") as f:
                for line in f:
                    if line.startswith("VmHWM:"):
                        peaks.append(int(line.split()[1]) / 1024)
        except OSError:
            continue
    return peaks


def one(mode, fleet, out, cli):
    """Runs one path in this (child) process; prints a JSON line with its measurements."""
    import odocal.fleet

    recs = uris(fleet)
    res = {"mode": mode, "n": len(recs)}
    if mode == "cli":
        t = time.perf_counter()
        for r in recs:
            p = subprocess.run([cli, "calibrate", "--each", "--quiet", "--results", out,
                                "--robot-id-from", PATTERN, r], capture_output=True, text=True)
            assert p.returncode in (0, 3), p.stderr
        res["wall_s"] = time.perf_counter() - t
        res["workers"] = 1
        res["peak_mb"] = [children_peak_mb()]
        rows = odocal.fleet.read_results(out)
    elif mode == "local":
        workers = os.cpu_count()
        t = time.perf_counter()
        rows = odocal.fleet.calibrate(recs, engine="local", workers=workers, robot_id_from=PATTERN)
        res["wall_s"] = time.perf_counter() - t
        res["workers"] = workers
        res["peak_mb"] = [children_peak_mb()]
    else:
        import ray

        t = time.perf_counter()
        ray.init(num_cpus=os.cpu_count(), include_dashboard=False, log_to_driver=False)
        res["init_s"] = time.perf_counter() - t
        t = time.perf_counter()
        rows = odocal.fleet.calibrate(recs, engine="ray", robot_id_from=PATTERN)
        res["wall_s"] = time.perf_counter() - t
        res["workers"] = os.cpu_count()
        res["peak_mb"] = ray_workers_peak_mb()
        ray.shutdown()
    with open(out + ".rows.json", "w") as f:
        json.dump(rows, f)
    print(json.dumps(res))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(WRITE_DOCS, action="store_true", help=WRITE_DOCS_HELP)
    ap.add_argument("--robots", type=int, default=3)
    ap.add_argument("--days", type=int, default=8)
    ap.add_argument("--cli", default=os.environ.get("ODOCAL_CLI", "target/debug/odocal"))
    ap.add_argument("--one", help=argparse.SUPPRESS)
    ap.add_argument("--fleet", help=argparse.SUPPRESS)
    ap.add_argument("--out", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.one:
        return one(a.one, a.fleet, a.out, a.cli)

    import odocal

    with tempfile.TemporaryDirectory(prefix="odocal-bench-fleet-") as tmp:
        fleet = os.path.join(tmp, "fleet")
        odocal.simulate(fleet, fleet=a.robots, days=a.days, seed=3, change=["r1:3:E_d:+0.003"])
        n = len(uris(fleet))
        size = sum(os.path.getsize(u) for u in uris(fleet)) / 1e6
        results = {}
        for mode in ("cli", "local", "ray"):
            table = os.path.join(tmp, f"{mode}.csv")
            p = subprocess.run([sys.executable, __file__, "--one", mode, "--fleet", fleet,
                                "--out", table, "--cli", a.cli], capture_output=True, text=True)
            assert p.returncode == 0, p.stderr[-4000:]
            results[mode] = json.loads(p.stdout.strip().splitlines()[-1])
            with open(table + ".rows.json") as f:
                results[mode]["rows"] = json.load(f)
        same = results["cli"]["rows"] == results["local"]["rows"] == results["ray"]["rows"]
        assert same, "the three paths made different rows"
        serial = n / results["cli"]["wall_s"]
        load = os.getloadavg()
        out(f"{n} recordings ({size:.0f} MB) of {a.robots} robots x {a.days} days; "
            f"{os.cpu_count()} cores, load average {load[0]:.1f} {load[1]:.1f} {load[2]:.1f}; "
            f"identical rows: {same}")
        out()
        out("| path | workers | wall, s | recordings/s | vs serial CLI | peak RSS per worker, MB |")
        out("|---|---|---|---|---|---|")
        names = {"cli": "serial CLI loop (one process per recording)",
                 "local": 'odocal.fleet, engine="local"',
                 "ray": 'odocal.fleet, engine="ray"'}
        for mode in ("cli", "local", "ray"):
            r = results[mode]
            rate = n / r["wall_s"]
            peak = r["peak_mb"]
            peak_s = f"{max(peak):.0f}" if len(peak) == 1 else \
                f"{min(peak):.0f}–{max(peak):.0f} ({len(peak)} workers)"
            extra = f" (+ {r['init_s']:.1f} s ray.init)" if "init_s" in r else ""
            out(f"| {names[mode]} | {r['workers']} | {r['wall_s']:.1f}{extra} | {rate:.2f} | "
                f"{rate / serial:.2f}× | {peak_s} |")
    write_section("fleet")


if __name__ == "__main__":
    main()
