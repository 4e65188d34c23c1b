"""The code blocks of README.md, docs/python.md and docs/fleet.md, run as a reader would run
them, so the docs cannot go stale: ``python`` blocks with this Python (the installed
package), ``sh`` blocks with bash and the package's ``odocal`` command on PATH, ``toml``
blocks as configs odocal reads, each in a fresh directory where ``fixtures/`` is the
repository's. A ``text`` block after a block that ran is its output: every line it shows
must be a line the block printed. A block that cannot run here (a cluster, object storage,
a build, a synopsis with placeholders) is marked in the doc on the line above it with
``<!-- no-test: why -->``; those are skipped with their reason (``pytest -rs`` lists them),
and a block of another language must be marked too."""

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

import odocal
from conftest import DEMO, ROOT

DOCS = ["README.md", "docs/python.md", "docs/fleet.md"]
RUNNABLE = {"python", "sh", "toml"}
MARK = re.compile(r"^<!--\s*no-test:\s*(.+?)\s*-->$")


def blocks(doc: str):
    """(doc, line, language, code, no-test reason or None, expected output or None) for
    every fenced block but the output blocks themselves."""
    lines = (ROOT / doc).read_text().splitlines()
    found, i, last_runnable = [], 0, None
    while i < len(lines):
        m = re.match(r"^```(\w*)\s*$", lines[i])
        if not m:
            i += 1
            continue
        lang, start = m.group(1), i
        j = i + 1
        while not lines[j].startswith("```"):
            j += 1
        code = "\n".join(lines[i + 1 : j]) + "\n"
        k = start - 1
        while k >= 0 and not lines[k].strip():
            k -= 1
        mark = MARK.match(lines[k].strip()) if k >= 0 else None
        reason = mark.group(1) if mark else None
        if lang == "text" and reason is None and last_runnable is not None:
            last_runnable[5] = code  # the output of the block before it
            last_runnable = None
        else:
            entry = [doc, start + 1, lang, code, reason, None]
            found.append(entry)
            last_runnable = entry if lang in RUNNABLE and reason is None else None
        i = j + 1
    return [tuple(b) for b in found]


ALL = [b for d in DOCS for b in blocks(d)]


def where(b) -> str:
    return f"{b[0]}:{b[1]} {b[2]}"


def workdir(tmp_path: Path) -> Path:
    (tmp_path / "fixtures").symlink_to(ROOT / "fixtures")
    return tmp_path


def run(lang: str, code: str, cwd: Path) -> str:
    env = dict(os.environ, PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}")
    if lang == "python":
        script = cwd / "block.py"
        script.write_text(code)
        cmd = [sys.executable, str(script)]
    elif lang == "sh":
        cmd = ["bash", "-euo", "pipefail", "-c", code]
    else:  # toml: a config odocal reads (unknown keys and bad values are errors)
        cfg = cwd / "block.toml"
        cfg.write_text(code)
        odocal.inspect(DEMO, config=cfg)
        return ""
    p = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=1200)
    assert p.returncode in (0, 3), f"exited {p.returncode}:\n{p.stdout}\n{p.stderr}"
    return p.stdout


@pytest.mark.parametrize("block", ALL, ids=[where(b) for b in ALL])
def test_doc_block(block, tmp_path):
    doc, line, lang, code, reason, expected = block
    if reason is not None:
        pytest.skip(f"{doc}:{line}: {reason}")
    assert lang in RUNNABLE, (
        f"{doc}:{line}: a ```{lang} block is not run; mark it <!-- no-test: why --> if it cannot be"
    )
    out = run(lang, code, workdir(tmp_path))
    if expected is not None:
        printed = {l.strip() for l in out.splitlines()}
        missing = [l for l in expected.splitlines() if l.strip() and l.strip() not in printed]
        assert not missing, f"{doc}:{line}: the doc shows {missing}, the block printed:\n{out}"


def test_the_docs_blocks_are_counted():
    skipped = [b for b in ALL if b[4] is not None]
    ran = [b for b in ALL if b[4] is None]
    print(f"{len(ran)} blocks run, {len(skipped)} skipped:")
    for b in skipped:
        print(f"  {where(b)}: {b[4]}")
    # Every doc has blocks that run, and every output block belongs to one.
    for d in DOCS:
        assert any(b[0] == d for b in ran), d
    assert sum(b[5] is not None for b in ran) >= 2
