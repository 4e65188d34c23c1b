//! `export` of messages as CSV, Parquet and JSON lines, checked cell by cell against rosbags'
//! deserialization of the same messages (flattened in Python with the naming `export`
//! documents), for a real ROS1 bag (IMU, odometry: fixed-size arrays, strings) and the demo
//! MCAP (JointState: sequences of strings and floats; more rows than one batch).
//!
//! Parquet needs the `tables` feature; without it Parquet is checked to be refused.

mod common;

/// Python: every message of `topic` deserialized by rosbags and flattened; then the exported
/// file (csv, parquet or jsonl) read back and compared with it exactly (floats bit for bit,
/// through their text for CSV).
const ORACLE: &str = r#"
import sys, json, math
from pathlib import Path
import numpy as np
from rosbags.highlevel import AnyReader

rec, topic, out = Path(sys.argv[1]), sys.argv[2], sys.argv[3]

def flat(prefix, v, row):
    if hasattr(v, '__dataclass_fields__'):
        for f in v.__dataclass_fields__:
            if f == '__msgtype__':
                continue
            flat(f'{prefix}.{f}' if prefix else f, getattr(v, f), row)
    elif isinstance(v, np.ndarray):
        for i, x in enumerate(v.tolist()):
            row[f'{prefix}[{i}]'] = x
    elif isinstance(v, (list, tuple)):
        for i, x in enumerate(v):
            flat(f'{prefix}[{i}]', x, row)
    else:
        row[prefix] = v

want = []
with AnyReader([rec]) as r:
    conns = [c for c in r.connections if c.topic == topic]
    for c, t, raw in r.messages(connections=conns):
        m = r.deserialize(raw, c.msgtype)
        row = {'log_time_ns': t}
        h = getattr(m, 'header', None)
        if h is not None:
            row['stamp_ns'] = h.stamp.sec * 1_000_000_000 + h.stamp.nanosec
        flat('', m, row)
        want.append(row)
assert want, 'no messages'

if out.endswith('.jsonl'):
    got = [json.loads(l) for l in open(out)]
else:
    import polars as pl
    if out.endswith('.csv'):
        # Every column as text, so floats are compared through the digits written.
        df = pl.read_csv(out, infer_schema=False)
    else:
        df = pl.read_parquet(out)
    got = df.to_dicts()

assert len(got) == len(want), (len(got), len(want))
# Table columns: every field of any message, in first-seen order.
cols = list(dict.fromkeys(k for w in want for k in w))
if not out.endswith('.jsonl'):
    import polars as pl
    names = pl.read_parquet(out).columns if out.endswith('.parquet') else pl.read_csv(out, n_rows=1).columns
    assert names == cols, (names[:8], cols[:8])

def same(g, w):
    if isinstance(g, str) and not isinstance(w, str):
        # CSV text
        if isinstance(w, bool):
            return g == ('true' if w else 'false')
        if isinstance(w, int):
            return int(g) == w
        return float(g) == w or (math.isnan(w) and g.lower() == 'nan')
    if isinstance(w, float) and math.isnan(w):
        return g is None or (isinstance(g, float) and math.isnan(g))
    if isinstance(w, float) and math.isinf(w) and out.endswith('.jsonl'):
        return g is None
    return g == w and type(g) == type(w) or (isinstance(w, float) and g == w)

bad = 0
for i, (g, w) in enumerate(zip(got, want)):
    # A table row has every column, empty (null) where the message has no such field; a
    # JSON line has the message's fields only.
    absent = set(g) - set(w) if not out.endswith('.jsonl') else set()
    if set(g) - absent != set(w) or any(g[k] is not None for k in absent):
        raise SystemExit(f'row {i}: columns differ: {sorted(set(g) ^ set(w))[:5]}')
    for k, wv in w.items():
        if not same(g[k], wv):
            bad += 1
            if bad < 5:
                print(f'row {i} {k}: got {g[k]!r}, want {wv!r}')
assert bad == 0, f'{bad} cells differ'
print(f'ok {len(got)} rows {len(cols)} columns')
"#;

fn export(rec: &std::path::Path, topic: &str, out: &std::path::Path, fmt: &str) -> (i32, String) {
    let o = common::odocal()
        // `-o`, the short form of `--out` (the other tests spell it out).
        .args(["export", "--quiet", "--topic", topic, "--format", fmt, "-o"])
        .arg(out)
        .arg(rec)
        .output()
        .unwrap();
    (
        o.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

#[test]
fn every_cell_agrees_with_rosbags_in_every_format() {
    let dir = common::tempdir();
    let cases = [
        (
            common::third_party("jackal_odom_imu.bag"),
            "/imu/data",
            3061,
        ),
        (
            common::third_party("jackal_odom_imu.bag"),
            "/jackal_velocity_controller/odom",
            0,
        ),
        (common::fixture("demo/session.mcap"), "/joint_states", 8193),
    ];
    for (rec, topic, at_least) in &cases {
        for fmt in ["jsonl", "csv", "parquet"] {
            let out = dir
                .path()
                .join(format!("{}.{fmt}", topic.replace('/', "_")));
            let (code, err) = export(rec, topic, &out, fmt);
            if fmt == "parquet" && !cfg!(feature = "tables") {
                assert_eq!(code, 1, "{err}");
                assert!(err.contains("--features full"), "{err}");
                continue;
            }
            assert_eq!(code, 0, "{topic} {fmt}: {err}");
            let res = common::run_python(ORACLE, &[rec, topic, &out]);
            let rows: usize = res
                .split_whitespace()
                .nth(1)
                .and_then(|n| n.parse().ok())
                .unwrap_or_else(|| panic!("{topic} {fmt}: {res}"));
            assert!(rows >= *at_least, "{topic} {fmt}: {rows} rows");
        }
    }
}

/// A payload that does not match its definition stops the export with the topic and the
/// message's log time, for every format, and leaves no output file behind.
#[test]
fn a_damaged_payload_stops_the_export_with_topic_and_log_time() {
    let dir = common::tempdir();
    let rec = dir.path().join("bad.mcap");
    let script = r#"
import sys, struct
from mcap.writer import Writer
with open(sys.argv[1], 'wb') as f:
    w = Writer(f)
    w.start()
    sid = w.register_schema(name='test_msgs/msg/Pair', encoding='ros2msg',
                            data=b'float64 a\nstring s\n')
    cid = w.register_channel(topic='/pair', message_encoding='cdr', schema_id=sid)
    def good(a, s):
        b = s.encode() + b'\0'
        return b'\x00\x01\x00\x00' + struct.pack('<d', a) + struct.pack('<I', len(b)) + b
    for i in range(20000):
        data = good(i * 0.5, 'frame' + str(i % 3))
        if i == 12345:
            data = data[:9]
        w.add_message(channel_id=cid, log_time=1_000_000_000 + i, publish_time=0, data=data)
    w.finish()
print('ok')
"#;
    assert_eq!(common::run_python(script, &[&rec]).trim(), "ok");
    for fmt in ["jsonl", "csv", "parquet"] {
        if fmt == "parquet" && !cfg!(feature = "tables") {
            continue;
        }
        let out = dir.path().join(format!("pair.{fmt}"));
        let (code, err) = export(&rec, "/pair", &out, fmt);
        assert_eq!(code, 1, "{fmt}: {err}");
        assert!(
            err.contains("topic /pair, message at log time 1000012345 ns"),
            "{fmt}: {err}"
        );
        assert!(
            err.contains("cannot decode test_msgs/msg/Pair"),
            "{fmt}: {err}"
        );
        assert!(!out.exists(), "{fmt}: a partial output was left");
        let leftovers: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .filter_map(|e| e.ok())
            .filter(|e| e.file_name().to_string_lossy().contains("odocal"))
            .collect();
        assert!(
            leftovers.is_empty(),
            "{fmt}: temporary files left: {leftovers:?}"
        );
    }
}

/// CSV columns are fixed by the first batch: a later message with a new leaf (a sequence that
/// grew) stops a CSV export with its number and the field, while JSON lines take it.
#[test]
fn a_column_the_first_batch_did_not_have_is_named() {
    let dir = common::tempdir();
    let rec = dir.path().join("grow.mcap");
    let script = r#"
import sys, struct
from mcap.writer import Writer
with open(sys.argv[1], 'wb') as f:
    w = Writer(f)
    w.start()
    sid = w.register_schema(name='test_msgs/msg/Seq', encoding='ros2msg', data=b'float64[] v\n')
    cid = w.register_channel(topic='/seq', message_encoding='cdr', schema_id=sid)
    for i in range(9000):
        n = 2 if i == 8999 else 1
        data = b'\x00\x01\x00\x00' + struct.pack('<I', n) + b'\0' * 4 + struct.pack('<' + 'd' * n, *([0.5] * n))
        w.add_message(channel_id=cid, log_time=1_000_000_000 + i, publish_time=0, data=data)
    w.finish()
print('ok')
"#;
    assert_eq!(common::run_python(script, &[&rec]).trim(), "ok");
    let out = dir.path().join("seq.csv");
    let (code, err) = export(&rec, "/seq", &out, "csv");
    assert_eq!(code, 1, "{err}");
    assert!(
        err.contains("message 9000 has a field `v[1]` that none of the first 8192 messages had"),
        "{err}"
    );
    assert!(!out.exists());
    let out = dir.path().join("seq.jsonl");
    let (code, err) = export(&rec, "/seq", &out, "jsonl");
    assert_eq!(code, 0, "{err}");
    let text = std::fs::read_to_string(&out).unwrap();
    assert_eq!(text.lines().count(), 9000);
    assert!(
        text.lines().last().unwrap().contains("\"v[1]\":0.5"),
        "{text:.200}"
    );
}

/// Messages whose sequences vary in length leave cells empty: null in Parquet, an empty field
/// in CSV, no key in JSON lines. 70 000 messages: more than one Parquet row group, every
/// pattern of present and absent cells over the validity words.
#[test]
fn absent_cells_are_empty_in_every_format() {
    let dir = common::tempdir();
    let rec = dir.path().join("ragged.mcap");
    let script = r#"
import sys
import numpy as np
from mcap.writer import Writer
from rosbags.typesys import Stores, get_typestore, get_types_from_msg
text = 'float64[] v\nint32[] a\nbool[] b\nstring[] s\nuint8 n\n'
ts = get_typestore(Stores.ROS2_HUMBLE)
ts.register(get_types_from_msg(text, 'test_msgs/msg/Ragged'))
Msg = ts.types['test_msgs/msg/Ragged']
with open(sys.argv[1], 'wb') as f:
    w = Writer(f)
    w.start(profile='ros2')
    sid = w.register_schema(name='test_msgs/msg/Ragged', encoding='ros2msg', data=text.encode())
    cid = w.register_channel(topic='/ragged', message_encoding='cdr', schema_id=sid)
    for i in range(70000):
        n, k = i % 4, (i // 4) % 3
        m = Msg(v=np.arange(n, dtype=np.float64) + i / 7, a=np.arange(k, dtype=np.int32) - i,
                b=np.array([i % 2 == 0] * (n % 2), dtype=bool), s=['x,"y"'] * (k % 2), n=i % 256)
        w.add_message(channel_id=cid, log_time=1_000_000_000 + i, publish_time=0,
                      data=ts.serialize_cdr(m, 'test_msgs/msg/Ragged'))
    w.finish()
print('ok')
"#;
    assert_eq!(common::run_python(script, &[&rec]).trim(), "ok");
    for fmt in ["jsonl", "csv", "parquet"] {
        let out = dir.path().join(format!("ragged.{fmt}"));
        let (code, err) = export(&rec, "/ragged", &out, fmt);
        if fmt == "parquet" && !cfg!(feature = "tables") {
            assert_eq!(code, 1, "{err}");
            continue;
        }
        assert_eq!(code, 0, "{fmt}: {err}");
        let res = common::run_python(ORACLE, &[&rec, &"/ragged", &out]);
        assert!(res.starts_with("ok 70000 rows 9 columns"), "{fmt}: {res}");
    }
}
