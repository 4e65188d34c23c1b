#![no_main]
//! Decoder fuzz target: full decode and field extraction of a few standard types.
use odocal::msg::{Decoder, Dialect, Extractor, FieldPath, MsgDefs, Scalar, Wire};

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    for ty in ["sensor_msgs/msg/Imu", "sensor_msgs/msg/JointState", "nav_msgs/msg/Odometry"] {
        let Ok(defs) = MsgDefs::builtin(ty, Dialect::Ros2) else { continue };
        if let Ok(dec) = Decoder::new(&defs, Wire::Cdr) {
            let _ = dec.decode(data);
        }
        let paths = [FieldPath::parse("header.stamp").unwrap()];
        if let Ok(ex) = Extractor::compile(&defs, Wire::Cdr, &paths) {
            let mut out = [Scalar::Missing; 1];
            let _ = ex.extract(data, &mut out);
        }
    }
});
