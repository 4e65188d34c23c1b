//! Definition parser and built-in registry tests.

use odocal::msg::{
    builtin, Card, Decoder, DefSource, Dialect, MsgDefs, MsgError, Prim, TypeRef, Value, Wire,
    BUILTIN_TYPES,
};

const ROS1_CONCAT: &str = "\
# A comment line
Header header   # trailing comment
int32 FOO=3
string S=abc # not a comment
float64 x 0
float64[3] fixed
float64[<=4] bounded
uint8[] bytes
string<=8 short
string<=8[2] shorts
char c
byte b
time t
duration d
Point[] points

================================================================================
MSG: std_msgs/Header
uint32 seq
time stamp
string frame_id
================================================================================
MSG: my_pkg/Point
float64 x
float64 y
";

#[test]
fn parses_concatenated_ros1_definition() {
    let defs = MsgDefs::parse("my_pkg/Thing", ROS1_CONCAT, Dialect::Ros1).unwrap();
    assert_eq!(defs.root(), "my_pkg/msg/Thing");
    let root = defs.root_def();
    let names: Vec<&str> = root.fields.iter().map(|f| f.name.as_str()).collect();
    assert_eq!(
        names,
        [
            "header", "x", "fixed", "bounded", "bytes", "short", "shorts", "c", "b", "t", "d",
            "points"
        ]
    );
    assert_eq!(
        root.fields[0].ty,
        TypeRef::Msg("std_msgs/msg/Header".into())
    );
    assert_eq!(root.fields[1].default.as_deref(), Some("0"));
    assert_eq!(root.fields[2].card, Card::Fixed(3));
    assert_eq!(root.fields[3].card, Card::Seq(Some(4)));
    assert_eq!(root.fields[4].card, Card::Seq(None));
    assert_eq!(root.fields[5].ty, TypeRef::String(Some(8)));
    assert_eq!(root.fields[6].card, Card::Fixed(2));
    assert_eq!(root.fields[7].ty, TypeRef::Prim(Prim::U8));
    assert_eq!(root.fields[8].ty, TypeRef::Prim(Prim::I8));
    assert_eq!(
        root.fields[9].ty,
        TypeRef::Msg("builtin_interfaces/msg/Time".into())
    );
    assert_eq!(
        root.fields[10].ty,
        TypeRef::Msg("builtin_interfaces/msg/Duration".into())
    );
    assert_eq!(root.fields[11].ty, TypeRef::Msg("my_pkg/msg/Point".into()));
    assert_eq!(root.constants.len(), 2);
    assert_eq!(root.constants[0].value, "3");
    assert_eq!(root.constants[1].value, "abc # not a comment");
    // ROS1 Header has seq; time comes from the built-ins.
    assert_eq!(
        defs.get("std_msgs/msg/Header").unwrap().fields[0].name,
        "seq"
    );
    assert_eq!(
        defs.source("builtin_interfaces/msg/Time"),
        Some(DefSource::Builtin)
    );
    assert_eq!(defs.source("my_pkg/msg/Point"), Some(DefSource::Embedded));
    assert!(defs.has_header());
}

#[test]
fn ros2_sections_and_dialect_fallbacks() {
    let text = "std_msgs/Header header\nPoint p\n\
                ================================================================================\n\
                MSG: geometry_msgs/msg/Point\nfloat64 x\nfloat64 y\nfloat64 z\n";
    let defs = MsgDefs::parse("geometry_msgs/msg/Thing", text, Dialect::Ros2).unwrap();
    // Header not in the text: the ROS2 built-in (no seq).
    let h = defs.get("std_msgs/msg/Header").unwrap();
    assert_eq!(h.fields[0].name, "stamp");
    assert_eq!(defs.get("geometry_msgs/msg/Point").unwrap().fields.len(), 3);
    let h1 = MsgDefs::parse("a/B", "Header header", Dialect::Ros1).unwrap();
    assert_eq!(h1.get("std_msgs/msg/Header").unwrap().fields[0].name, "seq");
}

#[test]
fn relative_name_found_under_other_package() {
    // ROS1 bags sometimes reference a type by short name defined in another package section.
    let text = "Marker m\n=====\nMSG: other_pkg/Marker\nint32 id\n";
    let defs = MsgDefs::parse("a/B", text, Dialect::Ros1).unwrap();
    assert_eq!(
        defs.root_def().fields[0].ty,
        TypeRef::Msg("other_pkg/msg/Marker".into())
    );
}

#[test]
fn errors_name_type_line_and_problem() {
    let e = MsgDefs::parse("a/B", "int32 x\nfloat64[abc] y\n", Dialect::Ros2).unwrap_err();
    let s = e.to_string();
    assert!(matches!(e, MsgError::Parse { line: 2, .. }), "{s}");
    assert!(s.contains("a/msg/B") && s.contains("abc"), "{s}");
    let e = MsgDefs::parse("a/B", "int32\n", Dialect::Ros2).unwrap_err();
    assert!(e.to_string().contains("no name"), "{e}");
    let e = MsgDefs::parse("a/B", "Missing m\n", Dialect::Ros2).unwrap_err();
    assert!(matches!(e, MsgError::Unknown { .. }), "{e}");
    assert!(e.to_string().contains("a/msg/Missing"), "{e}");
    assert!(e.to_string().contains("a/msg/B.m"), "{e}");
    let e = MsgDefs::parse("a/B", "int32 x\n====\nnot a header\n", Dialect::Ros2).unwrap_err();
    assert!(e.to_string().contains("MSG:"), "{e}");
    let e = MsgDefs::parse("a/B", "wstring w\n", Dialect::Ros2).unwrap_err();
    assert!(e.to_string().contains("wstring"), "{e}");
    let e = MsgDefs::parse("a/B", "B inner\n", Dialect::Ros2).unwrap_err();
    assert!(e.to_string().contains("recursive"), "{e}");
}

#[test]
fn schema_encodings() {
    assert_eq!(
        Dialect::from_schema_encoding("ros1msg").unwrap(),
        Dialect::Ros1
    );
    assert_eq!(
        Dialect::from_schema_encoding("ros2msg").unwrap(),
        Dialect::Ros2
    );
    let e = Dialect::from_schema_encoding("ros2idl")
        .unwrap_err()
        .to_string();
    assert!(e.contains("not supported"), "{e}");
    assert!(Dialect::from_schema_encoding("jsonschema").is_err());
    assert_eq!(Wire::from_message_encoding("cdr").unwrap(), Wire::Cdr);
    assert_eq!(Wire::from_message_encoding("ros1").unwrap(), Wire::Ros1);
    assert!(Wire::from_message_encoding("protobuf").is_err());
}

#[test]
fn all_builtins_parse_in_both_dialects() {
    for d in [Dialect::Ros1, Dialect::Ros2] {
        for t in BUILTIN_TYPES {
            assert!(builtin(t, d).is_some(), "{t}");
            let defs = MsgDefs::builtin(t, d).unwrap_or_else(|e| panic!("{t}: {e}"));
            for w in [Wire::Cdr, Wire::Ros1] {
                Decoder::new(&defs, w).unwrap();
            }
        }
    }
    assert!(builtin("sensor_msgs/Imu", Dialect::Ros1).is_some());
    assert!(builtin("foo/Bar", Dialect::Ros1).is_none());
    assert!(MsgDefs::builtin("foo/Bar", Dialect::Ros1).is_err());
}

#[test]
fn value_json_is_exact_and_ordered() {
    let v = Value::Struct(vec![
        ("z".into(), Value::F64(0.1)),
        ("a".into(), Value::U64(u64::MAX)),
        ("n".into(), Value::F32(f32::NAN)),
        ("b".into(), Value::Bytes(vec![1, 2])),
    ]);
    assert_eq!(
        serde_json::to_string(&v).unwrap(),
        r#"{"z":0.1,"a":18446744073709551615,"n":null,"b":[1,2]}"#
    );
}

#[test]
fn empty_message_has_dummy_byte_in_cdr_only() {
    let defs = MsgDefs::parse("std_msgs/Empty", "# nothing\n", Dialect::Ros2).unwrap();
    let cdr = Decoder::new(&defs, Wire::Cdr).unwrap();
    assert_eq!(
        cdr.decode(&[0, 1, 0, 0, 0]).unwrap(),
        Value::Struct(vec![(
            "structure_needs_at_least_one_member".into(),
            Value::U8(0)
        )])
    );
    let ros1 = Decoder::new(&defs, Wire::Ros1).unwrap();
    assert_eq!(ros1.decode(&[]).unwrap(), Value::Struct(vec![]));
}

#[test]
fn absurdly_deep_definitions_are_refused() {
    let mut text = String::from("T0 a\n");
    for i in 0..200 {
        text.push_str(&format!("=====\nMSG: p/T{i}\nT{} a\n", i + 1));
    }
    text.push_str("=====\nMSG: p/T200\nint32 x\n");
    let e = MsgDefs::parse("p/Root", &text, Dialect::Ros1).unwrap_err();
    assert!(e.to_string().contains("nested"), "{e}");
}
