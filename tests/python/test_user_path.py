"""A new user's path from Python (issue 27): damaged and mistaken input raise the right
odocal.Error with its fields, the fleet helpers fail early and clearly, the documented
behaviour is the behaviour, and the benchmarks leave the checkout alone."""

import array
import importlib.metadata
import mmap
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import odocal
import odocal.fleet
from conftest import ROOT, run_cli

PATTERN = "{robot}/{date}.mcap"


def test_the_wheel_has_no_test_hook(demo, tmp_path, monkeypatch):
    # The dev-profile wheel is what the tests install: the hook that truncates a recording
    # right after mapping it (cargo feature test-hooks) must not be in it.
    copy = tmp_path / "copy.mcap"
    shutil.copy(demo, copy)
    monkeypatch.setenv("ODOCAL_TEST_TRUNCATE_AFTER_MAP", "1")
    doc = odocal.inspect(copy)
    assert copy.stat().st_size == demo.stat().st_size
    assert doc["message_count"] > 0


def test_garbage_after_the_magic_is_a_damaged_file(tmp_path):
    bad = tmp_path / "garbage.mcap"
    bad.write_bytes(b"\x89MCAP0\r\n" + bytes(range(256)) * 40)
    with pytest.raises(odocal.DamagedFileError) as e:
        odocal.calibrate(bad)
    assert "no wheel encoder topic" not in str(e.value)
    assert "is damaged" in str(e.value)
    assert e.value.file == str(bad)
    p = run_cli("calibrate", bad, check=False)
    assert p.returncode == 1 and f"error: {e.value}" in p.stderr


def test_a_truncated_recording_reports_its_data_loss(demo, tmp_path):
    cut = tmp_path / "cut.mcap"
    whole = demo.read_bytes()
    cut.write_bytes(whole[: len(whole) * 3 // 4])
    report = odocal.calibrate(cut)
    assert report["data_loss"] is True
    assert any(w["code"] == "ingest-warning" for w in report["warnings"])
    assert odocal.calibrate(demo)["data_loss"] is False


def test_a_start_past_the_end_says_so(demo):
    with pytest.raises(odocal.BadInputError, match="holds no message.*spans 0 to 1886.4 s"):
        odocal.calibrate(demo, start=5000)
    with pytest.raises(odocal.BadInputError, match="before it starts"):
        odocal.calibrate(demo, start=100, end=50)


def test_a_folder_is_not_a_recording(demo, tmp_path):
    shutil.copy(demo, tmp_path / "session.mcap")
    (tmp_path / "session.truth.json").write_text("{}")
    (tmp_path / "old.mcap").write_bytes(b"\x89MCAP0\r\n")
    with pytest.raises(odocal.BadInputError, match="directory without metadata.yaml is not a recording"):
        odocal.calibrate(tmp_path)


def test_topic_errors_name_file_and_topic(demo):
    with pytest.raises(odocal.BadInputError) as e:
        odocal.calibrate(demo, config={"gyro": {"topic": "/imu/nope"}})
    assert (e.value.topic, e.value.file) == ("/imu/nope", str(demo))
    with pytest.raises(odocal.BadInputError) as e:
        odocal.export(demo, "/nope")
    assert (e.value.topic, e.value.file) == ("/nope", str(demo))


def test_any_buffer_is_a_recording(demo):
    want = odocal.inspect(demo.read_bytes())
    with open(demo, "rb") as f, mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as m:
        assert odocal.inspect(m) == want
    assert odocal.inspect(array.array("B", demo.read_bytes())) == want
    assert odocal.inspect(memoryview(bytearray(demo.read_bytes()))) == want
    stub = (Path(odocal.__file__).parent / "__init__.pyi").read_text()
    assert "Recording = Union[str, os.PathLike[str], Buffer]" in stub


def test_the_version_is_the_packages_and_the_commands():
    assert odocal.__version__ == importlib.metadata.version("odocal")
    p = subprocess.run([str(Path(sys.executable).parent / "odocal"), "--version"],
                       capture_output=True, text=True)
    assert p.stdout.split() == ["odocal", odocal.__version__]


def test_force_is_said_as_python_says_it(tmp_path):
    out = tmp_path / "s.mcap"
    odocal.simulate(out, back_and_forth=1, squares=0, verification=0)
    with pytest.raises(odocal.BadInputError) as e:
        odocal.simulate(out, back_and_forth=1, squares=0, verification=0)
    assert "force=True" in str(e.value) and "--force" not in str(e.value)
    with pytest.raises(odocal.BadInputError, match="force=True"):
        odocal.simulate(tmp_path / "fleet", fleet=1, days=1)
        odocal.simulate(tmp_path / "fleet", fleet=1, days=1)


def test_the_wheels_parquet_refusal_names_what_works(tmp_path):
    if "tables" in odocal.features():
        pytest.skip("this package was built with Parquet")
    p = subprocess.run([str(Path(sys.executable).parent / "odocal"), "history",
                        str(tmp_path / "results.parquet")], capture_output=True, text=True)
    assert p.returncode == 1
    assert 'MATURIN_PEP517_ARGS="--features full" pip install .' in p.stderr
    assert "odocal.history" in p.stderr
    assert "config-settings" not in p.stderr


def test_history_of_a_missing_table_is_a_file_error(tmp_path):
    for name in ("missing.csv", "missing.parquet"):
        with pytest.raises(odocal.FileIOError) as e:
            odocal.history(tmp_path / name)
        assert e.value.file == str(tmp_path / name)


@pytest.fixture(scope="module")
def two(tmp_path_factory):
    d = tmp_path_factory.mktemp("two") / "fleet"
    odocal.simulate(d, fleet=1, days=2, seed=5)
    return sorted(str(p) for p in d.glob("r*/*.mcap"))


def test_fleet_options_wrong_for_every_recording_raise_before_any_task(two):
    # A pattern that fits no path stops the run, naming the path, as the command does.
    with pytest.raises(odocal.BadInputError, match="does not match robot_id_from") as e:
        odocal.fleet.calibrate(two, robot_id_from="{robot}_{date}.mcap")
    assert two[0] in str(e.value) and "--robot-id" not in str(e.value)
    with pytest.raises(odocal.BadInputError, match="before it starts"):
        odocal.fleet.calibrate(two, robot_id_from=PATTERN, start=100, end=10)
    with pytest.raises(odocal.BadInputError, match='"local" or "ray"'):
        odocal.fleet.calibrate(two, engine="spark")


def test_ray_without_ray_data_says_what_to_install(two, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray.data", None)
    with pytest.raises(odocal.BadInputError, match=r'pip install "odocal\[ray\]"'):
        odocal.fleet.calibrate(two, engine="ray", robot_id_from=PATTERN)


def _script(body: str) -> str:
    return "import odocal.fleet\n" + body + "\n"


@pytest.mark.parametrize("how", ["stdin", "no-guard"])
def test_the_local_engine_needs_a_script_with_the_guard(two, tmp_path, how):
    call = f"rows = odocal.fleet.calibrate({two!r}, workers=2, robot_id_from={PATTERN!r})\nprint(len(rows))"
    src = _script(call)
    if how == "stdin":
        p = subprocess.run([sys.executable, "-"], input=src, capture_output=True, text=True,
                           cwd=tmp_path, timeout=300)
    else:
        f = tmp_path / "job.py"
        f.write_text(src)
        p = subprocess.run([sys.executable, str(f)], capture_output=True, text=True,
                           cwd=tmp_path, timeout=300)
    assert p.returncode == 1, p.stdout + p.stderr
    assert "odocal._errors.BadInputError" in p.stderr
    assert 'if __name__ == "__main__":' in p.stderr
    assert len(p.stderr.splitlines()) < 30, p.stderr
    # With the guard the same script runs.
    f = tmp_path / "guarded.py"
    f.write_text(_script("if __name__ == '__main__':\n    " + call.replace("\n", "\n    ")))
    p = subprocess.run([sys.executable, str(f)], capture_output=True, text=True, cwd=tmp_path,
                       timeout=600)
    assert p.returncode == 0 and p.stdout.split() == ["2"], p.stderr


def test_a_benchmark_writes_the_docs_only_when_asked(tmp_path, monkeypatch):
    sys.path.insert(0, str(ROOT / "benches"))
    try:
        import doc_section
    finally:
        sys.path.pop(0)
    doc = tmp_path / "benchmarks.md"
    doc.write_text("# Benchmarks\n")
    monkeypatch.setattr(doc_section, "DOC", doc)
    monkeypatch.setattr(doc_section, "LINES", ["ratio 1.00"])
    monkeypatch.setattr(sys, "argv", ["benches/python_overhead.py", "--reps", "1"])
    doc_section.write_section("python_overhead", code_block=True)
    assert doc.read_text() == "# Benchmarks\n"
    monkeypatch.setattr(sys, "argv", ["benches/python_overhead.py", "--write-docs"])
    doc_section.write_section("python_overhead", code_block=True)
    assert "<!-- bench:python_overhead -->" in doc.read_text() and "ratio 1.00" in doc.read_text()


def test_the_free_drive_reference_is_found_without_a_config(tmp_path):
    out = tmp_path / "drive.mcap"
    odocal.simulate(out, free_drive=True, duration_s=240, seed=4)
    t = odocal.calibrate(out)["methods"]["trajectory"]
    assert abs(t["sensor_x_m"] - 0.2) < 0.01 and abs(t["sensor_y_m"] + 0.1) < 0.01
