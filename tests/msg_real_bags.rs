//! Real third-party ROS1 recordings (fixtures/third_party): the connection-header definitions parse
//! and the first messages of every connection decode to exactly what rosbags gives. The bag
//! container is read by rosbags here (container reading is not part of `msg`).

mod common;

use odocal::msg::{flatten, Decoder, Dialect, Extractor, FieldPath, MsgDefs, Scalar, Value, Wire};
use serde_json::Value as J;

const SCRIPT: &str = r#"
import json, sys
sys.path.insert(0, sys.argv[2])
from make_fixtures import enc
from rosbags.rosbag1 import Reader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
out = []
with Reader(sys.argv[1]) as r:
    for c in r.connections:
        ts = get_typestore(Stores.EMPTY)
        ts.register(get_types_from_msg(c.msgdef.data, c.msgtype))
        msgs = []
        for conn, t, raw in r.messages(connections=[c]):
            msgs.append({'hex': raw.hex(), 'value': enc(ts, c.msgtype, ts.deserialize_ros1(raw, c.msgtype))})
            if len(msgs) >= 25:
                break
        out.append({'topic': c.topic, 'msgtype': c.msgtype, 'definition': c.msgdef.data, 'messages': msgs})
print(json.dumps(out))
"#;

fn unhex(s: &str) -> Vec<u8> {
    (0..s.len() / 2)
        .map(|i| u8::from_str_radix(&s[2 * i..2 * i + 2], 16).unwrap())
        .collect()
}

fn check(v: &Value, g: &J) -> bool {
    let (tag, gv) = g.as_object().unwrap().iter().next().unwrap();
    match (tag.as_str(), v) {
        ("struct", Value::Struct(f)) => {
            let gf = gv.as_array().unwrap();
            gf.len() == f.len()
                && f.iter()
                    .zip(gf)
                    .all(|((n, x), p)| **n == *p[0].as_str().unwrap() && check(x, &p[1]))
        }
        ("array", Value::Array(a)) => {
            let ga = gv.as_array().unwrap();
            ga.len() == a.len() && a.iter().zip(ga).all(|(x, y)| check(x, y))
        }
        ("bytes", Value::Bytes(b)) => *b == unhex(gv.as_str().unwrap()),
        ("string", Value::String(s)) => s == gv.as_str().unwrap(),
        ("f64", Value::F64(x)) => {
            x.to_bits() == u64::from_str_radix(gv.as_str().unwrap(), 16).unwrap()
        }
        ("f32", Value::F32(x)) => {
            x.to_bits() as u64 == u64::from_str_radix(gv.as_str().unwrap(), 16).unwrap()
        }
        ("bool", Value::Bool(b)) => Some(*b) == gv.as_bool(),
        (_, v) => match v {
            Value::I8(_) | Value::I16(_) | Value::I32(_) | Value::I64(_) => {
                v.as_f64().map(|x| x as i64) == gv.as_i64()
            }
            Value::U8(_) | Value::U16(_) | Value::U32(_) => {
                v.as_f64().map(|x| x as u64) == gv.as_u64()
            }
            Value::U64(x) => Some(*x) == gv.as_u64(),
            _ => false,
        },
    }
}

#[test]
fn third_party_ros1_bags_decode_like_rosbags() {
    for bag in ["jackal_odom_imu.bag", "fake_joint_state.bag"] {
        let path = common::third_party(bag);
        assert!(
            path.exists(),
            "{} is missing: the third-party bags belong in fixtures/third_party (see fixtures/README.md)",
            path.display()
        );
        let fixtures = common::root().join("fixtures");
        let out = common::run_python(SCRIPT, &[&path, &fixtures]);
        let conns: Vec<J> = serde_json::from_str(out.trim()).unwrap();
        assert!(!conns.is_empty());
        for c in conns {
            let msgtype = c["msgtype"].as_str().unwrap();
            let defs = MsgDefs::parse(msgtype, c["definition"].as_str().unwrap(), Dialect::Ros1)
                .unwrap_or_else(|e| panic!("{bag} {msgtype}: {e}"));
            let dec = Decoder::new(&defs, Wire::Ros1).unwrap();
            let msgs = c["messages"].as_array().unwrap();
            assert!(!msgs.is_empty());
            for (i, m) in msgs.iter().enumerate() {
                let raw = unhex(m["hex"].as_str().unwrap());
                let v = dec
                    .decode(&raw)
                    .unwrap_or_else(|e| panic!("{bag} {msgtype} #{i}: {e}"));
                assert!(check(&v, &m["value"]), "{bag} {msgtype} #{i}: {v:?}");
                // Extraction of all leaves agrees with the decode.
                let flat = flatten(&v);
                let paths: Vec<FieldPath> = flat.iter().map(|(p, _)| p.parse().unwrap()).collect();
                let ex = Extractor::compile(&defs, Wire::Ros1, &paths).unwrap();
                let mut o = vec![Scalar::Missing; paths.len()];
                ex.extract(&raw, &mut o).unwrap();
                for ((p, leaf), got) in flat.iter().zip(&o) {
                    match (leaf, got) {
                        (Value::F64(x), Scalar::F64(y)) => {
                            assert_eq!(x.to_bits(), y.to_bits(), "{p}")
                        }
                        (Value::String(s), Scalar::Str(t)) => assert_eq!(s, t, "{p}"),
                        (l, g) => assert_eq!(l.as_f64(), g.as_f64(), "{p}"),
                    }
                }
            }
        }
    }
}
