//! The published tuple format of the trajectory method (Censi et al.'s `synchronizer`
//! output): a stream of JSON objects `{"T": s, "phi_l": rad/s, "phi_r": rad/s, "sm": [dx, dy,
//! dθ]}`, usually one per line, sometimes several per line or one over several lines.
//! Other keys are ignored. Errors name the file and the byte offset of the object.

use crate::estimate::trajectory::Interval;
use anyhow::{bail, Context, Result};
use serde::Deserialize;
use std::io::Write;
use std::path::Path;

/// Largest tuple file read (a tuple is ≥ 30 bytes, so this is ~30 million intervals).
pub const MAX_FILE_BYTES: u64 = 1 << 30;

#[derive(Deserialize)]
struct Raw {
    #[serde(rename = "T")]
    t: f64,
    phi_l: f64,
    phi_r: f64,
    sm: [f64; 3],
}

/// Parses tuples from bytes; `name` is used in errors.
pub fn parse(bytes: &[u8], name: &str) -> Result<Vec<Interval>> {
    let mut out = Vec::new();
    let mut stream = serde_json::Deserializer::from_slice(bytes).into_iter::<Raw>();
    loop {
        let start = stream.byte_offset();
        let at = start
            + bytes[start..]
                .iter()
                .take_while(|b| b.is_ascii_whitespace())
                .count();
        match stream.next() {
            None => break,
            Some(Ok(r)) => {
                let i = Interval {
                    t: r.t,
                    phi_l: r.phi_l,
                    phi_r: r.phi_r,
                    sm: r.sm,
                };
                if let Err(e) = i.validate() {
                    bail!("{name}: tuple {} at byte {at}: {e}", out.len());
                }
                out.push(i);
            }
            Some(Err(e)) => bail!(
                "{name}: tuple {} at byte {at} (line {}, column {}): {}",
                out.len(),
                e.line(),
                e.column(),
                e
            ),
        }
    }
    Ok(out)
}

/// Reads a tuple file.
pub fn read(path: &Path) -> Result<Vec<Interval>> {
    let meta =
        std::fs::metadata(path).with_context(|| format!("cannot open {}", path.display()))?;
    if meta.len() > MAX_FILE_BYTES {
        bail!(
            "{}: {} bytes is more than the {} a tuple file may have",
            path.display(),
            meta.len(),
            MAX_FILE_BYTES
        );
    }
    let bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    let v = parse(&bytes, &path.display().to_string())?;
    if v.is_empty() {
        bail!("{}: no tuples in the file", path.display());
    }
    Ok(v)
}

/// Writes tuples one per line (full precision: values read back bit-identical).
pub fn write<W: Write>(w: &mut W, iv: &[Interval]) -> Result<()> {
    for i in iv {
        writeln!(
            w,
            "{{\"T\": {:?}, \"phi_l\": {:?}, \"phi_r\": {:?}, \"sm\": [{:?}, {:?}, {:?}]}}",
            i.t, i.phi_l, i.phi_r, i.sm[0], i.sm[1], i.sm[2]
        )?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_per_line_two_per_line_and_spanning_lines() {
        let text = br#"{ "T": 7.943960e-01, "phi_l": 1.401765e-01, "phi_r": -1.373157e-01, "sm": [ 1.092608e-03, -5.089714e-04, -2.748851e-02 ] }
{"T": 1, "phi_l": 2, "phi_r": 3, "sm": [4, 5, 6]} {"T": 2, "phi_l": 0, "phi_r": 0, "sm": [0,0,0], "extra": "ignored"}
{"T": 3,
 "phi_l": 1,
 "phi_r": -1,
 "sm": [0.5, 0.25, -0.125]}
"#;
        let v = parse(text, "t").unwrap();
        assert_eq!(v.len(), 4);
        assert_eq!(v[0].t, 7.943960e-01);
        assert_eq!(v[0].sm[2], -2.748851e-02);
        assert_eq!(v[1].sm, [4.0, 5.0, 6.0]);
        assert_eq!(v[2].t, 2.0);
        assert_eq!(v[3].phi_r, -1.0);
        assert_eq!(v[3].sm, [0.5, 0.25, -0.125]);
    }

    #[test]
    fn errors_name_file_and_offset() {
        let text = b"{\"T\": 1, \"phi_l\": 2, \"phi_r\": 3, \"sm\": [4, 5, 6]}\n  {\"T\": 1, \"phi_l\": 2, \"sm\": [4, 5, 6]}\n";
        let e = parse(text, "run.tuple").unwrap_err().to_string();
        assert!(
            e.contains("run.tuple") && e.contains("at byte 52") && e.contains("phi_r"),
            "{e}"
        );
        let e = parse(
            b"{\"T\": 1, \"phi_l\": 2, \"phi_r\": 3, \"sm\": [4, 5]}",
            "f",
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("at byte 0"), "{e}");
        let e = parse(
            b"{\"T\": -1, \"phi_l\": 2, \"phi_r\": 3, \"sm\": [4, 5, 6]}",
            "f",
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("T must be > 0"), "{e}");
        assert!(parse(b"[1, 2]", "f").is_err());
        assert!(parse(b"{\"T\": 1", "f").is_err());
    }

    #[test]
    fn write_then_parse_is_exact() {
        let iv = vec![
            Interval {
                t: 0.1 + 0.2,
                phi_l: -1.0 / 3.0,
                phi_r: 1e-300,
                sm: [std::f64::consts::PI, -0.0, 12345.678901234567],
            };
            3
        ];
        let mut buf = Vec::new();
        write(&mut buf, &iv).unwrap();
        assert_eq!(parse(&buf, "x").unwrap(), iv);
    }
}
