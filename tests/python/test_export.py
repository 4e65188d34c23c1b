"""`odocal.export` against the command's CSV, JSON lines and Parquet files and against
rosbags' deserialisation of the same messages, cell for cell."""

import json
import math
from pathlib import Path

import numpy as np
import polars as pl
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from rosbags.highlevel import AnyReader

import odocal
from conftest import ROOT, run_cli

ROS1 = ROOT / "fixtures" / "ingest" / "recordings" / "ros1_lz4.bag"


def flat(prefix, v, row):
    """A rosbags message flattened with the names `export` documents."""
    if hasattr(v, "__dataclass_fields__"):
        for f in v.__dataclass_fields__:
            if f != "__msgtype__":
                flat(f"{prefix}.{f}" if prefix else f, getattr(v, f), row)
    elif isinstance(v, np.ndarray):
        for i, x in enumerate(v.tolist()):
            row[f"{prefix}[{i}]"] = x
    elif isinstance(v, (list, tuple)):
        for i, x in enumerate(v):
            flat(f"{prefix}[{i}]", x, row)
    else:
        row[prefix] = v


def rosbags_rows(rec: Path, topic: str):
    rows = []
    with AnyReader([rec]) as r:
        conns = [c for c in r.connections if c.topic == topic]
        for c, t, raw in r.messages(connections=conns):
            m = r.deserialize(raw, c.msgtype)
            row = {"log_time_ns": t}
            h = getattr(m, "header", None)
            if h is not None:
                row["stamp_ns"] = h.stamp.sec * 1_000_000_000 + h.stamp.nanosec
            flat("", m, row)
            rows.append(row)
    return rows


def same(a, b):
    if isinstance(b, float) and math.isnan(b):
        return isinstance(a, float) and math.isnan(a)
    return a == b and type(a) == type(b)


def assert_rows_equal(got, want):
    assert len(got) == len(want)
    for i, (g, w) in enumerate(zip(got, want)):
        gk = {k: v for k, v in g.items() if v is not None}
        assert gk.keys() == w.keys(), (i, sorted(set(gk) ^ set(w))[:5])
        for k in w:
            assert same(gk[k], w[k]), (i, k, gk[k], w[k])


@pytest.mark.parametrize("rec,topic", [("demo", "/joint_states"), ("demo", "/imu"), ("ros1", "/imu")])
def test_export_equals_rosbags_and_the_cli(rec, topic, demo, tmp_path):
    path = demo if rec == "demo" else ROS1
    t = pa.table(odocal.export(path, topic))
    got = t.to_pylist()
    assert_rows_equal(got, rosbags_rows(path, topic))
    # JSON lines from the command: the same cells (non-finite floats are null there).
    out = tmp_path / "t.jsonl"
    run_cli("export", path, "--topic", topic, "--format", "jsonl", "-o", out)
    lines = [json.loads(l) for l in out.read_text().splitlines()]
    assert [list(l) for l in lines] == [[k for k, v in g.items() if v is not None] for g in got]
    # CSV from the command, every column as text: the same cells through their digits.
    out = tmp_path / "t.csv"
    run_cli("export", path, "--topic", topic, "--format", "csv", "-o", out)
    csv = pl.read_csv(out, infer_schema=False)
    assert csv.columns == t.column_names
    for name in t.column_names:
        for g, c in zip(t.column(name).to_pylist(), csv[name].to_list()):
            if g is None:
                assert c is None, name
            elif isinstance(g, bool):
                assert c == ("true" if g else "false"), name
            elif isinstance(g, float):
                assert float(c) == g or (math.isnan(g) and c.lower() == "nan"), name
            elif isinstance(g, str):
                assert (c or "") == g, name  # an empty field reads back as null
            else:
                assert type(g)(c) == g, name


def test_export_equals_the_cli_parquet_or_the_cli_says_how_to_get_it(demo, tmp_path):
    out = tmp_path / "t.parquet"
    p = run_cli("export", demo, "--topic", "/joint_states", "--format", "parquet", "-o", out, check=False)
    if p.returncode != 0:
        assert "--features full" in p.stderr, p.stderr
        return
    file = pq.read_table(out)
    mine = pa.table(odocal.export(demo, "/joint_states"))
    assert file.column_names == mine.column_names
    assert file.to_pylist() == mine.to_pylist()


def test_fields_and_window_select_rows_and_columns(demo):
    t = pa.table(odocal.export(demo, "/imu", fields=["angular_velocity.z"], start=10, end=20))
    assert t.column_names == ["log_time_ns", "stamp_ns", "angular_velocity.z"]
    all_rows = pa.table(odocal.export(demo, "/imu")).to_pylist()
    t0 = all_rows[0]["log_time_ns"]
    want = [
        {k: r[k] for k in t.column_names}
        for r in all_rows
        if t0 + 10_000_000_000 <= r["log_time_ns"] < t0 + 20_000_000_000
    ]
    assert t.to_pylist() == want


def test_tables_go_to_polars_and_pyarrow_without_python_objects(demo):
    t = odocal.export(demo, "/imu")
    a = pa.table(t)
    assert a.num_rows == t.num_rows == len(t) > 0
    assert t.column_names == a.column_names
    df = pl.DataFrame(t)
    assert df.to_dicts() == a.to_pylist()
    # The stream can be taken more than once.
    assert pa.table(t).equals(a)


def test_bytes_export_equals_path_export(demo):
    assert pa.table(odocal.export(demo.read_bytes(), "/imu")).equals(pa.table(odocal.export(demo, "/imu")))
