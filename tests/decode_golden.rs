//! Golden decode tests: every message of fixtures/ingest/golden (written by rosbags, see
//! fixtures/make_fixtures.py) decodes to exactly the value rosbags gives (floats bit-for-bit);
//! extraction of every leaf path agrees with the full decode; corrupted payloads give errors,
//! never panics.

mod common;

use odocal::msg::{
    flatten, header_stamp_path, Decoder, Dialect, Extractor, FieldPath, Leaves, MsgDefs, Scalar,
    Value, Wire,
};
use serde_json::Value as J;

struct Golden {
    file: String,
    msgtype: String,
    dialect: Dialect,
    wire: Wire,
    definition: String,
    constants: Vec<(String, String, J)>,
    messages: Vec<(Vec<u8>, J)>,
}

fn unhex(s: &str) -> Vec<u8> {
    (0..s.len() / 2)
        .map(|i| u8::from_str_radix(&s[2 * i..2 * i + 2], 16).unwrap())
        .collect()
}

fn goldens() -> Vec<Golden> {
    let dir = common::fixture("ingest/golden");
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "json"))
        .collect();
    files.sort();
    assert!(
        files.len() >= 30,
        "expected the golden fixtures, found {}",
        files.len()
    );
    files
        .iter()
        .map(|p| {
            let j: J = serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap();
            Golden {
                file: p.file_name().unwrap().to_string_lossy().into_owned(),
                msgtype: j["msgtype"].as_str().unwrap().into(),
                dialect: match j["dialect"].as_str().unwrap() {
                    "ros1" => Dialect::Ros1,
                    _ => Dialect::Ros2,
                },
                wire: match j["wire"].as_str().unwrap() {
                    "ros1" => Wire::Ros1,
                    _ => Wire::Cdr,
                },
                definition: j["definition"].as_str().unwrap().into(),
                constants: j["constants"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|c| {
                        (
                            c[0].as_str().unwrap().to_string(),
                            c[1].as_str().unwrap().to_string(),
                            c[2].clone(),
                        )
                    })
                    .collect(),
                messages: j["messages"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|m| (unhex(m["hex"].as_str().unwrap()), m["value"].clone()))
                    .collect(),
            }
        })
        .collect()
}

fn hexbits(s: &str) -> u64 {
    u64::from_str_radix(s, 16).unwrap()
}

/// Compares a decoded value with rosbags' typed golden JSON; returns a description of the
/// first difference.
fn compare(v: &Value, g: &J, path: &str) -> Result<(), String> {
    let obj = g
        .as_object()
        .ok_or_else(|| format!("{path}: golden not an object"))?;
    let (tag, gv) = obj
        .iter()
        .next()
        .ok_or_else(|| format!("{path}: empty golden"))?;
    let bad = || Err(format!("{path}: decoded {v:?}, golden {tag} {gv}"));
    match (tag.as_str(), v) {
        ("struct", Value::Struct(fields)) => {
            let gf = gv.as_array().unwrap();
            if gf.len() != fields.len() {
                return Err(format!(
                    "{path}: {} fields decoded, golden has {}",
                    fields.len(),
                    gf.len()
                ));
            }
            for ((name, val), gpair) in fields.iter().zip(gf) {
                let gname = gpair[0].as_str().unwrap();
                if &**name != gname {
                    return Err(format!("{path}: field {name} vs golden {gname}"));
                }
                compare(val, &gpair[1], &format!("{path}.{name}"))?;
            }
            Ok(())
        }
        ("array", Value::Array(items)) => {
            let ga = gv.as_array().unwrap();
            if ga.len() != items.len() {
                return Err(format!(
                    "{path}: {} items vs golden {}",
                    items.len(),
                    ga.len()
                ));
            }
            for (i, (x, gx)) in items.iter().zip(ga).enumerate() {
                compare(x, gx, &format!("{path}[{i}]"))?;
            }
            Ok(())
        }
        ("bytes", Value::Bytes(b)) if *b == unhex(gv.as_str().unwrap()) => Ok(()),
        ("string", Value::String(s)) if s == gv.as_str().unwrap() => Ok(()),
        ("bool", Value::Bool(b)) if *b == gv.as_bool().unwrap() => Ok(()),
        ("f64", Value::F64(x)) if x.to_bits() == hexbits(gv.as_str().unwrap()) => Ok(()),
        ("f32", Value::F32(x)) if x.to_bits() as u64 == hexbits(gv.as_str().unwrap()) => Ok(()),
        ("int8", Value::I8(x)) if Some(*x as i64) == gv.as_i64() => Ok(()),
        ("uint8", Value::U8(x)) if Some(*x as u64) == gv.as_u64() => Ok(()),
        ("int16", Value::I16(x)) if Some(*x as i64) == gv.as_i64() => Ok(()),
        ("uint16", Value::U16(x)) if Some(*x as u64) == gv.as_u64() => Ok(()),
        ("int32", Value::I32(x)) if Some(*x as i64) == gv.as_i64() => Ok(()),
        ("uint32", Value::U32(x)) if Some(*x as u64) == gv.as_u64() => Ok(()),
        ("int64", Value::I64(x)) if Some(*x) == gv.as_i64() => Ok(()),
        ("uint64", Value::U64(x)) if Some(*x) == gv.as_u64() => Ok(()),
        _ => bad(),
    }
}

fn defs_of(g: &Golden) -> MsgDefs {
    MsgDefs::parse(&g.msgtype, &g.definition, g.dialect)
        .unwrap_or_else(|e| panic!("{}: parse: {e}", g.file))
}

#[test]
fn every_golden_message_decodes_exactly() {
    let mut n = 0;
    for g in goldens() {
        let defs = defs_of(&g);
        let dec = Decoder::new(&defs, g.wire).unwrap();
        for (i, (raw, want)) in g.messages.iter().enumerate() {
            let v = dec
                .decode(raw)
                .unwrap_or_else(|e| panic!("{} message {i}: {e}", g.file));
            compare(&v, want, "").unwrap_or_else(|e| panic!("{} message {i}: {e}", g.file));
            n += 1;
        }
    }
    assert!(n > 100, "only {n} golden messages");
}

#[test]
fn constants_match_rosbags() {
    for g in goldens() {
        let defs = defs_of(&g);
        let consts = &defs.root_def().constants;
        assert_eq!(consts.len(), g.constants.len(), "{}", g.file);
        for (c, (name, ty, val)) in consts.iter().zip(&g.constants) {
            assert_eq!(&c.name, name, "{}", g.file);
            assert_eq!(&c.ty, ty, "{}", g.file);
            let want = match val {
                J::String(s) => s.clone(),
                other => other.to_string(),
            };
            // rosbags parses numbers; compare numerically where it did.
            match val {
                J::Number(x) if x.is_f64() => {
                    assert_eq!(c.value.parse::<f64>().unwrap(), x.as_f64().unwrap())
                }
                _ => assert_eq!(c.value, want, "{} constant {name}", g.file),
            }
        }
    }
}

/// Standard types decode the same from the built-in definitions as from the file's.
#[test]
fn builtin_definitions_agree_with_rosbags() {
    let mut checked = 0;
    for g in goldens() {
        let Ok(defs) = MsgDefs::builtin(&g.msgtype, g.dialect) else {
            continue;
        };
        let dec = Decoder::new(&defs, g.wire).unwrap();
        for (i, (raw, want)) in g.messages.iter().enumerate() {
            let v = dec
                .decode(raw)
                .unwrap_or_else(|e| panic!("{} (builtin) message {i}: {e}", g.file));
            compare(&v, want, "")
                .unwrap_or_else(|e| panic!("{} (builtin) message {i}: {e}", g.file));
        }
        checked += 1;
    }
    assert!(
        checked >= 20,
        "only {checked} goldens had built-in definitions"
    );
}

fn scalar_of(v: &Value) -> Scalar<'_> {
    match v {
        Value::Bool(b) => Scalar::Bool(*b),
        Value::I8(x) => Scalar::I64(*x as i64),
        Value::I16(x) => Scalar::I64(*x as i64),
        Value::I32(x) => Scalar::I64(*x as i64),
        Value::I64(x) => Scalar::I64(*x),
        Value::U8(x) => Scalar::U64(*x as u64),
        Value::U16(x) => Scalar::U64(*x as u64),
        Value::U32(x) => Scalar::U64(*x as u64),
        Value::U64(x) => Scalar::U64(*x),
        Value::F32(x) => Scalar::F64(*x as f64),
        Value::F64(x) => Scalar::F64(*x),
        Value::String(s) => Scalar::Str(s),
        other => panic!("not a leaf: {other:?}"),
    }
}

fn same(a: &Scalar<'_>, b: &Scalar<'_>) -> bool {
    match (a, b) {
        (Scalar::F64(x), Scalar::F64(y)) => x.to_bits() == y.to_bits(),
        _ => a == b,
    }
}

#[test]
fn extraction_of_every_leaf_agrees_with_full_decode() {
    for g in goldens() {
        let defs = defs_of(&g);
        let dec = Decoder::new(&defs, g.wire).unwrap();
        for (i, (raw, _)) in g.messages.iter().enumerate() {
            let v = dec.decode(raw).unwrap();
            let flat = flatten(&v);
            let mut paths: Vec<FieldPath> = flat
                .iter()
                .map(|(p, _)| FieldPath::parse(p).unwrap())
                .collect();
            // Out-of-range index on the first array field, if any, must be Missing.
            let extra_missing = defs
                .root_def()
                .fields
                .iter()
                .find(|f| matches!(f.card, odocal::msg::Card::Seq(_)))
                .filter(|f| {
                    matches!(
                        f.ty,
                        odocal::msg::TypeRef::Prim(_) | odocal::msg::TypeRef::String(_)
                    )
                })
                .map(|f| FieldPath::parse(&format!("{}[100000]", f.name)).unwrap());
            if let Some(p) = &extra_missing {
                paths.push(p.clone());
            }
            let ex = Extractor::compile(&defs, g.wire, &paths)
                .unwrap_or_else(|e| panic!("{}: compile: {e}", g.file));
            let mut out = vec![Scalar::Missing; paths.len()];
            ex.extract(raw, &mut out)
                .unwrap_or_else(|e| panic!("{} message {i}: extract: {e}", g.file));
            for (k, (name, leaf)) in flat.iter().enumerate() {
                let want = scalar_of(leaf);
                assert!(
                    same(&out[k], &want),
                    "{} message {i} path {name}: extracted {:?}, decoded {want:?}",
                    g.file,
                    out[k]
                );
            }
            if extra_missing.is_some() {
                assert_eq!(out[flat.len()], Scalar::Missing, "{}", g.file);
            }
            // One path at a time (different skip plans) gives the same values.
            for (k, p) in paths.iter().enumerate().take(flat.len()).step_by(3) {
                let ex1 = Extractor::compile(&defs, g.wire, std::slice::from_ref(p)).unwrap();
                let mut o = [Scalar::Missing];
                ex1.extract(raw, &mut o).unwrap();
                assert!(same(&o[0], &out[k]), "{} {p}", g.file);
            }
            // header.stamp in ns.
            if let Some(sp) = header_stamp_path(&defs) {
                let ex = Extractor::compile(&defs, g.wire, &[sp]).unwrap();
                let mut o = [Scalar::Missing];
                ex.extract(raw, &mut o).unwrap();
                let st = v.get("header").unwrap().get("stamp").unwrap();
                let sec = st.get("sec").unwrap().as_f64().unwrap() as i64;
                let ns = st.get("nanosec").unwrap().as_f64().unwrap() as i64;
                assert_eq!(o[0], Scalar::I64(sec * 1_000_000_000 + ns), "{}", g.file);
            }
        }
    }
}

/// `Decoder::leaves` must be `flatten(decode)` without the tree: the same values bit for bit,
/// names from the shape, and the same verdict (and error) on damaged payloads.
fn leaves_agree(dec: &Decoder, raw: &[u8], what: &str) {
    let mut lv = Leaves::default();
    match (dec.decode(raw), dec.leaves(raw, &mut lv)) {
        (Ok(v), Ok(())) => {
            let flat = flatten(&v);
            assert_eq!(lv.values.len(), flat.len(), "{what}: leaf count");
            for ((name, leaf), got) in flat.iter().zip(&lv.values) {
                let want = scalar_of(leaf);
                assert!(same(got, &want), "{what} {name}: {got:?}, decoded {want:?}");
            }
            let names = dec.leaf_names(&lv.shape).expect("the shape fits its type");
            let want: Vec<&str> = flat.iter().map(|(n, _)| n.as_str()).collect();
            assert_eq!(names, want, "{what}: names");
        }
        (Err(a), Err(b)) => assert_eq!(a, b, "{what}: the same error"),
        (a, b) => panic!("{what}: decode {a:?} but leaves {b:?}"),
    }
}

#[test]
fn leaves_are_the_flattened_full_decode() {
    let mut rng = Rng(0x2545_f491_4f6c_dd1d);
    let mut n = 0;
    for g in goldens() {
        let defs = defs_of(&g);
        let dec = Decoder::new(&defs, g.wire).unwrap();
        for (i, (raw, _)) in g.messages.iter().enumerate() {
            leaves_agree(&dec, raw, &format!("{} message {i}", g.file));
            n += 1;
            for len in (0..raw.len()).step_by(3) {
                leaves_agree(&dec, &raw[..len], &format!("{} cut to {len}", g.file));
            }
            for _ in 0..50 {
                let mut bad = raw.clone();
                let k = (rng.next() as usize) % bad.len();
                bad[k] ^= 1 << (rng.next() % 8);
                leaves_agree(&dec, &bad, &format!("{} flipped at {k}", g.file));
            }
        }
        // A shape that does not fit the type has no names.
        let mut lv = Leaves::default();
        dec.leaves(&g.messages[0].0, &mut lv).unwrap();
        let mut longer = lv.shape.clone();
        longer.push(1);
        assert_eq!(dec.leaf_names(&longer), None, "{}", g.file);
        if let Some((_, rest)) = lv.shape.split_last() {
            assert_eq!(dec.leaf_names(rest), None, "{}", g.file);
        }
    }
    assert!(n >= 20, "only {n} golden messages");
}

#[test]
fn joint_positions_by_name() {
    for g in goldens()
        .iter()
        .filter(|g| g.msgtype == "sensor_msgs/msg/JointState")
    {
        let defs = defs_of(g);
        let dec = Decoder::new(&defs, g.wire).unwrap();
        let paths: Vec<FieldPath> = [
            "position[name=wheel_left_joint]",
            "position[name=wheel_right_joint]",
            "velocity[name=wheel_left_joint]",
            "effort[name=wheel_left_joint]",
            "position[name=no_such_joint]",
            "header.stamp",
            "name[1]",
        ]
        .iter()
        .map(|p| p.parse().unwrap())
        .collect();
        let ex = Extractor::compile(&defs, g.wire, &paths).unwrap();
        let mut found = 0;
        for (raw, _) in &g.messages {
            let v = dec.decode(raw).unwrap();
            let Value::Array(names) = v.get("name").unwrap() else {
                panic!()
            };
            let idx = |n: &str| names.iter().position(|x| *x == Value::String(n.into()));
            let at = |field: &str, i: Option<usize>| -> Scalar<'static> {
                match (v.get(field).unwrap(), i) {
                    (Value::Array(a), Some(i)) if i < a.len() => match a[i] {
                        Value::F64(x) => Scalar::F64(x),
                        _ => panic!(),
                    },
                    _ => Scalar::Missing,
                }
            };
            let mut out = [Scalar::Missing; 7];
            ex.extract(raw, &mut out).unwrap();
            let l = idx("wheel_left_joint");
            let r = idx("wheel_right_joint");
            if l.is_some() && r.is_some() {
                found += 1;
            }
            assert!(same(&out[0], &at("position", l)), "{}", g.file);
            assert!(same(&out[1], &at("position", r)), "{}", g.file);
            assert!(same(&out[2], &at("velocity", l)), "{}", g.file);
            assert!(same(&out[3], &at("effort", l)), "{}", g.file);
            assert_eq!(out[4], Scalar::Missing);
            assert!(matches!(out[5], Scalar::I64(_)));
        }
        assert!(found >= 2, "{}: no message with both wheel joints", g.file);
    }
}

#[test]
fn bad_paths_are_refused_with_reason() {
    let defs = MsgDefs::builtin("sensor_msgs/Imu", Dialect::Ros2).unwrap();
    for (p, needle) in [
        ("angular_velocity", "not a value"),
        ("angular_velocity.w", "no field"),
        ("orientation_covariance", "is an array"),
        ("angular_velocity[0]", "not an array"),
        ("angular_velocity.z.x", "has no fields"),
        ("orientation_covariance[name=x]", "no key field"),
    ] {
        let e = Extractor::compile(&defs, Wire::Cdr, &[p.parse().unwrap()])
            .expect_err(p)
            .to_string();
        assert!(e.contains(needle), "{p}: {e}");
    }
    assert!(FieldPath::parse("a..b").is_err());
    assert!(FieldPath::parse("a[").is_err());
    assert!(FieldPath::parse("a[x]").is_err());
}

// ------------------------------------------------------------------- corrupt input

struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
}

#[test]
fn truncations_and_byte_flips_never_panic() {
    let mut rng = Rng(0x9e3779b97f4a7c15);
    for g in goldens() {
        let defs = defs_of(&g);
        let dec = Decoder::new(&defs, g.wire).unwrap();
        let paths: Vec<FieldPath> = flatten(&dec.decode(&g.messages[0].0).unwrap())
            .iter()
            .take(40)
            .map(|(p, _)| p.parse().unwrap())
            .collect();
        let ex = Extractor::compile(&defs, g.wire, &paths).unwrap();
        let mut out = vec![Scalar::Missing; paths.len()];
        for (raw, _) in &g.messages {
            // Every truncation fails cleanly (rosbags writes no trailing padding).
            for len in 0..raw.len() {
                let e = dec.decode(&raw[..len]);
                assert!(
                    e.is_err(),
                    "{}: truncated to {len} of {} decoded",
                    g.file,
                    raw.len()
                );
                let msg = e.unwrap_err().to_string();
                assert!(msg.contains("at byte"), "{msg}");
                let _ = ex.extract(&raw[..len], &mut out);
            }
            // Random byte flips and random 4-byte lengths.
            for _ in 0..200 {
                let mut bad = raw.clone();
                let k = 1 + (rng.next() % 3) as usize;
                for _ in 0..k {
                    let i = (rng.next() as usize) % bad.len();
                    bad[i] ^= 1 << (rng.next() % 8);
                }
                if rng.next().is_multiple_of(4) && bad.len() >= 8 {
                    let i = (rng.next() as usize) % (bad.len() - 4);
                    let v: u32 =
                        [0xffff_ffff, 0x7fff_ffff, 0x8000_0000, 1 << 20][rng.next() as usize % 4];
                    bad[i..i + 4].copy_from_slice(&v.to_le_bytes());
                }
                let _ = dec.decode(&bad);
                let mut o = vec![Scalar::Missing; paths.len()];
                let _ = ex.extract(&bad, &mut o);
            }
        }
    }
}

#[test]
fn absurd_lengths_fail_without_allocating() {
    // std_msgs/String with a 4-billion-byte length, CDR LE and BE, ROS1.
    let s2 = MsgDefs::builtin("std_msgs/String", Dialect::Ros2).unwrap();
    let s1 = MsgDefs::builtin("std_msgs/String", Dialect::Ros1).unwrap();
    let d2 = Decoder::new(&s2, Wire::Cdr).unwrap();
    let d1 = Decoder::new(&s1, Wire::Ros1).unwrap();
    for raw in [
        vec![0, 1, 0, 0, 0xff, 0xff, 0xff, 0xff, b'a', 0],
        vec![0, 0, 0, 0, 0xff, 0xff, 0xff, 0xff, b'a', 0],
    ] {
        let e = d2.decode(&raw).unwrap_err();
        assert_eq!(e.path, "data");
        assert_eq!(e.offset, 4);
        assert!(e.to_string().contains("4294967295"), "{e}");
    }
    let e = d1.decode(&[0xff, 0xff, 0xff, 0xff, b'a']).unwrap_err();
    assert!(e.to_string().contains("data"), "{e}");
    // JointState whose name array declares 0xFFFFFFFF elements.
    for (dialect, wire, mut raw) in [
        (
            Dialect::Ros2,
            Wire::Cdr,
            vec![0u8, 1, 0, 0, 1, 0, 0, 0, 2, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0],
        ),
        (Dialect::Ros1, Wire::Ros1, vec![0u8; 16]),
    ] {
        raw.extend_from_slice(&[0xff; 4]);
        raw.extend_from_slice(&[0; 16]);
        let defs = MsgDefs::builtin("sensor_msgs/JointState", dialect).unwrap();
        let e = Decoder::new(&defs, wire).unwrap().decode(&raw).unwrap_err();
        assert_eq!(e.path, "name", "{e}");
        let ex = Extractor::compile(&defs, wire, &["position[name=a]".parse().unwrap()]).unwrap();
        let mut o = [Scalar::Missing];
        assert!(ex.extract(&raw, &mut o).is_err());
        let ex = Extractor::compile(&defs, wire, &["velocity[0]".parse().unwrap()]).unwrap();
        assert!(ex.extract(&raw, &mut o).is_err());
    }
}

#[test]
fn bad_encapsulation_is_refused() {
    let defs = MsgDefs::builtin("std_msgs/Float64", Dialect::Ros2).unwrap();
    let d = Decoder::new(&defs, Wire::Cdr).unwrap();
    let body = [0u8; 8];
    for (hdr, needle) in [
        ([0u8, 6, 0, 0], "XCDR2"),
        ([0, 7, 0, 0], "XCDR2"),
        ([0, 3, 0, 0], "PL_CDR"),
        ([1, 0, 0, 0], "encapsulation"),
    ] {
        let mut raw = hdr.to_vec();
        raw.extend_from_slice(&body);
        let e = d.decode(&raw).unwrap_err().to_string();
        assert!(e.contains(needle), "{e}");
    }
    assert!(d
        .decode(&[0, 1])
        .unwrap_err()
        .to_string()
        .contains("header"));
    // Trailing bytes: up to 3 (padding) are accepted like rosbags, more are not.
    let mut raw = vec![0, 1, 0, 0];
    raw.extend_from_slice(&1.5f64.to_le_bytes());
    raw.extend_from_slice(&[0, 0, 0]);
    assert_eq!(
        d.decode(&raw).unwrap(),
        Value::Struct(vec![("data".into(), Value::F64(1.5))])
    );
    raw.push(0);
    assert!(d.decode(&raw).is_err());
}

/// The golden bytes agree with a fresh rosbags run (guards against stale fixtures).
#[test]
fn goldens_are_reproducible_with_rosbags() {
    let g = goldens();
    let imu = g
        .iter()
        .find(|g| g.file == "sensor_msgs.imu.cdr_le.json")
        .unwrap();
    let script = r#"
import sys, json
from rosbags.typesys import Stores, get_typestore
ts = get_typestore(Stores.ROS2_HUMBLE)
m = ts.deserialize_cdr(bytes.fromhex(sys.argv[1]), 'sensor_msgs/msg/Imu')
print(json.dumps(ts.serialize_cdr(m, 'sensor_msgs/msg/Imu', little_endian=False).hex()))
"#;
    let hex: String = imu.messages[0]
        .0
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect();
    let out = common::run_python(script, &[&hex]);
    let be: String = serde_json::from_str(out.trim()).unwrap();
    let defs = defs_of(imu);
    let d = Decoder::new(&defs, Wire::Cdr).unwrap();
    assert_eq!(
        d.decode(&unhex(&be)).unwrap(),
        d.decode(&imu.messages[0].0).unwrap()
    );
}
