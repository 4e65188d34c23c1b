"""Benchmark output that is also documentation, for the Python benchmarks (as
benches/doc_section.rs is for the Rust ones): every line printed with `out` is kept, and
with ``--write-docs`` on the bench's command line `write_section` puts them into
docs/benchmarks.md between the bench's markers (``<!-- bench:NAME -->`` ...
``<!-- /bench:NAME -->``), under a line that says the command, the machine and the date. The
file is replaced atomically. Without the flag the checkout is left as it is."""

WRITE_DOCS = "--write-docs"
WRITE_DOCS_HELP = "also write the result into docs/benchmarks.md (its section of this bench)"

import datetime
import os
import platform
import sys
from pathlib import Path

LINES = []
DOC = Path(__file__).resolve().parent.parent / "docs" / "benchmarks.md"


def out(line: str = "") -> None:
    """`print` that also keeps the line for `write_section`."""
    print(line, flush=True)
    LINES.append(line)


def machine() -> str:
    """CPU model, cores, kernel and load average, in one line."""
    cpu = platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(l.split(":", 1)[1].strip() for l in f if l.startswith("model name"))
    except (OSError, StopIteration):
        pass
    load = " ".join(f"{x:.1f}" for x in os.getloadavg())
    return f"{cpu}, {os.cpu_count()} cores, Linux {platform.release()}, load average {load}"


def shown_path(arg: str) -> str:
    """An argument as the docs show it: a path inside the checkout relative to it, one outside
    it (a scratch build, another machine's folder) as ``<…/name>``, which says what was run
    without naming this machine's folders."""
    if not os.path.isabs(arg):
        return arg
    root = DOC.parent.parent.resolve()
    path = os.path.realpath(arg)
    if os.path.commonpath([root, path]) == str(root):
        return os.path.relpath(path, root)
    return f"<…/{os.path.basename(path)}>"


def write_section(name: str, code_block: bool = False) -> None:
    """Replaces bench `name`'s section of docs/benchmarks.md with the kept lines (or appends
    it), headed by the command that ran, the machine and the date; `code_block` puts the
    lines in a ```text block (plain lines rather than a Markdown table). Only with
    ``--write-docs`` among the command's arguments."""
    if WRITE_DOCS not in sys.argv[1:]:
        print(f"(docs/benchmarks.md not written: add {WRITE_DOCS} to write this run's section)",
              file=sys.stderr)
        return
    command = " ".join(["python", os.path.relpath(sys.argv[0], DOC.parent.parent)]
                       + [shown_path(a) for a in sys.argv[1:]])
    open_, close = f"<!-- bench:{name} -->", f"<!-- /bench:{name} -->"
    body = "\n".join(LINES)
    if code_block:
        body = f"```text\n{body}\n```"
    section = (f"{open_}\nMeasured {datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d} on "
               f"{machine()} with\n`{command}`:\n\n{body}\n{close}")
    doc = DOC.read_text() if DOC.exists() else "# Benchmarks\n"
    a, b = doc.find(open_), doc.find(close)
    if a >= 0 and b > a:
        new = doc[:a] + section + doc[b + len(close):]
    else:
        new = doc.rstrip() + "\n\n" + section + "\n"
    tmp = DOC.with_suffix(".md.tmp")
    tmp.write_text(new)
    os.replace(tmp, DOC)
    print(f"wrote section {name} of {DOC}", file=sys.stderr)
