//! `calibrate --rerun-save` on the demo recording: the .rrd holds the map entities of every
//! method, the run markers and the time series on the `ros_time` timeline (read back with the
//! Python rerun-sdk 0.36.3).
#![cfg(feature = "viz")]

mod common;

use common::RunOk;

#[test]
fn calibrate_saves_an_rrd_with_every_method() {
    let dir = common::tempdir();
    let rrd = dir.path().join("demo.rrd");
    common::odocal()
        .args(["calibrate", "--quiet", "--rerun-save"])
        .arg(&rrd)
        .arg(common::fixture("demo/session.mcap"))
        .run_ok();
    let summary = common::run_python(
        r#"
import sys, json
from rerun.experimental import RrdReader
r = RrdReader(sys.argv[1])
ents, timelines = {}, set()
for c in r.stream().to_chunks():
    ents[c.entity_path] = ents.get(c.entity_path, 0) + c.num_rows
    timelines.update(c.timeline_names)
print(json.dumps({"entities": ents, "timelines": sorted(timelines), "blueprints": len(r.blueprints())}))
"#,
        &[&rrd],
    );
    let v: serde_json::Value = serde_json::from_str(summary.trim()).unwrap();
    let ents = v["entities"].as_object().unwrap();
    for m in ["ground_truth", "nominal", "umbmark", "heading"] {
        assert!(
            ents.keys().any(|k| k.starts_with(&format!("/map/{m}"))),
            "no /map/{m}: {:?}",
            ents.keys()
        );
    }
    assert!(ents.keys().any(|k| k.starts_with("/map/runs/")));
    assert!(ents.keys().any(|k| k.starts_with("/plots/")));
    assert!(v["timelines"]
        .as_array()
        .unwrap()
        .iter()
        .any(|t| t == "ros_time"));
    assert!(!v["timelines"]
        .as_array()
        .unwrap()
        .iter()
        .any(|t| t == "log_time"));
    assert_eq!(v["blueprints"].as_u64(), Some(1));
}
