"""The rosbags baseline of `benches/containers.rs`: the same extraction as
`odocal export REC --topic TOPIC --format csv --out OUT` (every message of the topic,
deserialized, all leaf fields flattened into one CSV row with the log time).

Usage: python rosbags_export.py REC TOPIC OUT.csv
Prints the number of rows written.
"""

import csv
import sys
from pathlib import Path

import numpy as np
from rosbags.highlevel import AnyReader


def flatten(v, out):
    """Appends the leaves of a message in definition order (no names: the header row is
    not part of the timed work, as for odocal)."""
    if hasattr(v, "__dataclass_fields__"):
        for name in v.__dataclass_fields__:
            if name != "__msgtype__":
                flatten(getattr(v, name), out)
    elif isinstance(v, np.ndarray):
        out.extend(v.tolist())
    elif isinstance(v, (list, tuple)):
        for x in v:
            flatten(x, out)
    else:
        out.append(v)


def main():
    rec, topic, out_path = Path(sys.argv[1]), sys.argv[2], sys.argv[3]
    n = 0
    with AnyReader([rec]) as reader, open(out_path, "w", newline="") as f:
        w = csv.writer(f)
        conns = [c for c in reader.connections if c.topic == topic]
        for conn, t, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            row = [t]
            flatten(msg, row)
            w.writerow(row)
            n += 1
    print(n)


if __name__ == "__main__":
    main()
