"""Python package overhead, measured against the command line in one run.

1. `odocal.calibrate(rec)` against `odocal calibrate rec --json` (a process: start-up, JSON
   printed and parsed) on a simulated session of about four hours (122 runs): target ratio <= 1.05.
2. `odocal.export(rec, topic)` into a pyarrow table against `odocal export --format parquet`
   (the command writing the same rows to a Parquet file), on the same session's /imu topic:
   the ratio is reported (the Arrow table has no encoding or compression to do).

Each measurement alternates the two sides, `--reps` times, and compares medians. Prints the
numbers and exits 1 when the overhead target is missed.

    .venv/bin/python benches/python_overhead.py [--cli target/release/odocal] [--reps 5]

`--cli` is the command compared with (default: the package's own `odocal`); the Parquet part
needs one built with Parquet (`cargo build --release --features full`).
"""

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pyarrow as pa

import odocal

sys.path.insert(0, str(Path(__file__).resolve().parent))
from doc_section import WRITE_DOCS, WRITE_DOCS_HELP, out, write_section  # noqa: E402


def timed(f):
    t0 = time.perf_counter()
    out = f()
    return time.perf_counter() - t0, out


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument(WRITE_DOCS, action="store_true", help=WRITE_DOCS_HELP)
    ap.add_argument("--cli", default=str(Path(sys.executable).parent / "odocal"))
    ap.add_argument("--reps", type=int, default=5)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        rec = Path(d) / "hour.mcap"
        # 100 back-and-forth runs of 10 m and 10+10 squares: about four hours at the simulator's pace.
        s = odocal.simulate(rec, seed=1, back_and_forth=100, squares=10)
        out(f"session: {s['duration_s'] / 60:.1f} min, {s['file_bytes'] / 1e6:.1f} MB, "
            f"{s['runs']} runs")

        py_t, cli_t = [], []
        for _ in range(args.reps):
            t, doc = timed(lambda: odocal.calibrate(rec))
            py_t.append(t)
            t, p = timed(lambda: subprocess.run([args.cli, "calibrate", str(rec), "--json"],
                                                capture_output=True, text=True, check=True))
            cli_t.append(t)
            assert doc == json.loads(p.stdout), "the package and the command disagree"
        ratio = statistics.median(py_t) / statistics.median(cli_t)
        out(f"calibrate: python {statistics.median(py_t):.3f} s, command "
            f"{statistics.median(cli_t):.3f} s, ratio {ratio:.3f} (target <= 1.05)")

        arrow_t, parquet_t = [], []
        pq_path = Path(d) / "imu.parquet"
        parquet = True
        for _ in range(args.reps):
            t, table = timed(lambda: pa.table(odocal.export(rec, "/imu")))
            arrow_t.append(t)
            t, p = timed(lambda: subprocess.run(
                [args.cli, "export", str(rec), "--topic", "/imu", "--format", "parquet",
                 "-o", str(pq_path), "--force", "--quiet"], capture_output=True, text=True))
            if p.returncode != 0:
                parquet = False
                out(f"export: the command has no Parquet ({p.stderr.strip()[:120]}...)")
                break
            parquet_t.append(t)
        if parquet:
            r = statistics.median(arrow_t) / statistics.median(parquet_t)
            out(f"export /imu ({table.num_rows} rows): to Arrow {statistics.median(arrow_t):.3f} s, "
                f"command to Parquet {statistics.median(parquet_t):.3f} s, ratio {r:.3f}")
        write_section("python_overhead", code_block=True)
        return 0 if ratio <= 1.05 else 1


if __name__ == "__main__":
    sys.exit(main())
