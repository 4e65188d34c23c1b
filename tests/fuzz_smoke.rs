//! Mutation smoke of every fuzz target, run by the CI on stable Rust. **Not coverage-guided
//! fuzzing**: a fixed-seed, bounded number of mutations (bit flips, byte overwrites,
//! truncations, splices between corpus files, deletions, duplications and corrupted length
//! fields) of a corpus seeded from the fixtures like `fuzz/seed.sh`, fed to exactly the
//! functions the cargo-fuzz targets call (`fuzz/fuzz_targets/common.rs`, included below).
//! A panic fails the test and saves the input under `target/fuzz-smoke-crashes/` with the
//! command that reproduces it; the peak memory of the whole run stays bounded (no
//! allocation sized from a corrupt length field). The long campaign is cargo-fuzz
//! (`fuzz/README.md`).
//!
//! `ODOCAL_FUZZ_SMOKE_ITERS=N` changes the number of mutations per target (default
//! [`DEFAULT_ITERS`]); `ODOCAL_FUZZ_SMOKE_SEED=S` the seed.

#[path = "../fuzz/fuzz_targets/common.rs"]
mod targets;

mod common;

use std::ops::ControlFlow;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};

/// Mutations per target in the CI.
const DEFAULT_ITERS: u64 = 300;

/// xorshift64*: a small deterministic generator.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }

    fn below(&mut self, n: usize) -> usize {
        if n == 0 {
            0
        } else {
            (self.next() % n as u64) as usize
        }
    }
}

fn env_u64(name: &str, default: u64) -> u64 {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// One mutation of `input` (other corpus files give splice material).
fn mutate(rng: &mut Rng, input: &[u8], corpus: &[Vec<u8>]) -> Vec<u8> {
    let mut b = input.to_vec();
    for _ in 0..1 + rng.below(3) {
        if b.is_empty() {
            b.push(rng.next() as u8);
        }
        let n = b.len();
        match rng.below(8) {
            // Bit flips.
            0 => {
                for _ in 0..1 + rng.below(8) {
                    let i = rng.below(n);
                    b[i] ^= 1 << rng.below(8);
                }
            }
            // Bytes overwritten with interesting values.
            1 => {
                for _ in 0..1 + rng.below(4) {
                    let i = rng.below(n);
                    b[i] = [0x00, 0xff, 0x7f, 0x80, rng.next() as u8][rng.below(5)];
                }
            }
            // Truncation.
            2 => b.truncate(rng.below(n)),
            // A length field corrupted: a little-endian u32 or u64 at a random offset set to
            // a boundary value or its old value shifted a little or a lot.
            3 => {
                let wide = rng.below(2) == 1;
                let w = if wide { 8 } else { 4 };
                if n >= w {
                    let i = rng.below(n - w + 1);
                    let old = if wide {
                        u64::from_le_bytes(b[i..i + 8].try_into().unwrap())
                    } else {
                        u64::from(u32::from_le_bytes(b[i..i + 4].try_into().unwrap()))
                    };
                    let v = match rng.below(6) {
                        0 => 0,
                        1 => u64::MAX,
                        2 => old.wrapping_add(1 + rng.below(16) as u64),
                        3 => old.wrapping_sub(1 + rng.below(16) as u64),
                        4 => old.wrapping_mul(1 << (1 + rng.below(20))),
                        _ => (n as u64).wrapping_add(rng.below(64) as u64),
                    };
                    if wide {
                        b[i..i + 8].copy_from_slice(&v.to_le_bytes());
                    } else {
                        b[i..i + 4].copy_from_slice(&(v as u32).to_le_bytes());
                    }
                }
            }
            // Splice: a range of another corpus file replaces a range of this one.
            4 => {
                let other = &corpus[rng.below(corpus.len())];
                if !other.is_empty() {
                    let a = rng.below(other.len());
                    let len = rng.below((other.len() - a).min(4096)) + 1;
                    let at = rng.below(n);
                    let end = (at + len).min(n);
                    b.splice(at..end, other[a..a + len].iter().copied());
                }
            }
            // Deletion of a range.
            5 => {
                let a = rng.below(n);
                let len = rng.below((n - a).min(4096)) + 1;
                b.drain(a..a + len);
            }
            // Duplication of a range (a record repeated).
            6 => {
                let a = rng.below(n);
                let len = rng.below((n - a).min(4096)) + 1;
                let piece: Vec<u8> = b[a..a + len].to_vec();
                let at = rng.below(n);
                b.splice(at..at, piece);
            }
            // Random bytes inserted.
            _ => {
                let at = rng.below(n);
                let piece: Vec<u8> = (0..1 + rng.below(64)).map(|_| rng.next() as u8).collect();
                b.splice(at..at, piece);
            }
        }
    }
    b
}

/// Files under `dir` (recursively) with one of the extensions, below 2 MB (as fuzz/seed.sh).
fn files(dir: &Path, exts: &[&str], out: &mut Vec<PathBuf>) {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return;
    };
    let mut entries: Vec<PathBuf> = rd.filter_map(|e| e.ok().map(|e| e.path())).collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            files(&p, exts, out);
        } else if exts.iter().any(|e| p.extension().is_some_and(|x| x == *e))
            && std::fs::metadata(&p).is_ok_and(|m| m.len() < 2 << 20)
        {
            out.push(p);
        }
    }
}

fn corpus_of(exts: &[&str], shared: &[&str]) -> Vec<Vec<u8>> {
    let mut paths = Vec::new();
    files(&common::fixture(""), exts, &mut paths);
    paths.extend(shared.iter().map(|n| common::third_party(n)));
    let corpus: Vec<Vec<u8>> = paths.iter().map(|p| std::fs::read(p).unwrap()).collect();
    assert!(!corpus.is_empty(), "no seed for {exts:?}");
    corpus
}

/// The fixture and third-party recordings whose messages seed the decoder targets.
fn message_recordings() -> Vec<PathBuf> {
    let mut paths = Vec::new();
    files(
        &common::fixture("ingest/recordings"),
        &["mcap", "bag"],
        &mut paths,
    );
    paths.push(common::third_party("jackal_odom_imu.bag"));
    paths
}

/// Message payloads of the fixture recordings in one encoding (seeds of the decoders).
fn payloads(encoding: &str) -> Vec<Vec<u8>> {
    let mut out = Vec::new();
    for p in message_recordings() {
        let rec = odocal::ingest::open(&[p]).unwrap();
        let mut per_conn = vec![0usize; rec.connections().len()];
        rec.read(&odocal::ingest::TopicFilter::All, |m| {
            let n = &mut per_conn[m.connection.id as usize];
            if m.connection.message_encoding == encoding && *n < 3 {
                *n += 1;
                out.push(m.data.to_vec());
            }
            ControlFlow::Continue(())
        })
        .unwrap();
    }
    assert!(out.len() >= 10, "{encoding}: {} payloads", out.len());
    out
}

/// Seeds of `msg_definition`: every connection's embedded definition in the fixture and
/// third-party recordings (`type\nencoding\ntext`, NUL, one payload).
fn definitions() -> Vec<Vec<u8>> {
    let mut out = Vec::new();
    for p in message_recordings() {
        let rec = odocal::ingest::open(&[p]).unwrap();
        let mut first: Vec<Option<Vec<u8>>> = vec![None; rec.connections().len()];
        rec.read(&odocal::ingest::TopicFilter::All, |m| {
            first[m.connection.id as usize].get_or_insert_with(|| m.data.to_vec());
            ControlFlow::Continue(())
        })
        .unwrap();
        for (c, payload) in rec.connections().iter().zip(first) {
            if c.definition.trim().is_empty() {
                continue;
            }
            let encoding = if c.schema_encoding.is_empty() {
                if c.message_encoding == "ros1" {
                    "ros1msg"
                } else {
                    "ros2msg"
                }
            } else {
                c.schema_encoding.as_str()
            };
            let mut seed = format!("{}\n{encoding}\n{}", c.msgtype, c.definition).into_bytes();
            seed.push(0);
            seed.extend(payload.unwrap_or_default());
            out.push(seed);
        }
    }
    assert!(out.len() >= 5, "{} definitions", out.len());
    out
}

/// Runs `target` on the unmutated corpus, then on `ODOCAL_FUZZ_SMOKE_ITERS` mutations.
fn smoke(name: &str, corpus: &[Vec<u8>], target: impl Fn(&[u8])) {
    let iters = env_u64("ODOCAL_FUZZ_SMOKE_ITERS", DEFAULT_ITERS);
    let seed = env_u64("ODOCAL_FUZZ_SMOKE_SEED", 0x0d0c_a1f0_22ed);
    let mut rng = Rng(seed
        ^ name.bytes().fold(0xcbf2_9ce4_8422_2325, |h, b| {
            (h ^ u64::from(b)).wrapping_mul(0x100_0000_01b3)
        }));
    for (i, input) in corpus.iter().enumerate() {
        run_one(name, &format!("seed{i}"), input, &target);
    }
    for i in 0..iters {
        let pick = rng.below(corpus.len());
        let input = mutate(&mut rng, &corpus[pick], corpus);
        run_one(name, &i.to_string(), &input, &target);
    }
}

fn run_one(name: &str, tag: &str, input: &[u8], target: &impl Fn(&[u8])) {
    if catch_unwind(AssertUnwindSafe(|| target(input))).is_ok() {
        return;
    }
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("target/fuzz-smoke-crashes");
    let _ = std::fs::create_dir_all(&dir);
    let file = dir.join(format!("{name}-{tag}.bin"));
    let _ = std::fs::write(&file, input);
    panic!(
        "fuzz target `{name}` panicked on mutation {tag}; input saved to {} \
         (reproduce: cd fuzz && RUSTC_BOOTSTRAP=1 cargo fuzz run {name} {})",
        file.display(),
        file.display()
    );
}

#[test]
#[cfg_attr(
    not(target_os = "linux"),
    ignore = "the memory bound reads VmPeak from /proc/self/status (Linux only)"
)]
fn every_fuzz_target_survives_the_mutation_smoke() {
    let before = common::vm_peak_mb();
    let containers = [
        (
            "mcap",
            corpus_of(&["mcap"], &[]),
            targets::mcap as fn(&[u8]),
        ),
        (
            "ros1_bag",
            corpus_of(&["bag"], &["jackal_odom_imu.bag", "fake_joint_state.bag"]),
            targets::ros1_bag,
        ),
        (
            "rosbag2_sqlite",
            corpus_of(&["db3"], &[]),
            targets::rosbag2_sqlite,
        ),
    ];
    // The targets run one after the other (not as parallel tests) so that the memory bound
    // below covers them all.
    for (name, corpus, target) in &containers {
        smoke(name, corpus, target);
    }
    let cdr = payloads("cdr");
    let ros1 = payloads("ros1");
    // The decoders really decode the valid seeds (a smoke of a target that refuses
    // everything would prove nothing).
    assert!(cdr.iter().any(|p| targets::cdr_decode(p) > 0));
    assert!(ros1.iter().any(|p| targets::ros1_decode(p) > 0));
    smoke("cdr_decode", &cdr, |d| {
        targets::cdr_decode(d);
    });
    smoke("ros1_decode", &ros1, |d| {
        targets::ros1_decode(d);
    });
    let defs = definitions();
    assert!(defs.iter().filter(|d| targets::msg_definition(d)).count() >= 5);
    smoke("msg_definition", &defs, |d| {
        targets::msg_definition(d);
    });
    let grown = common::vm_peak_mb() - before;
    assert!(
        grown < 1500.0,
        "peak virtual memory grew by {grown:.0} MB over inputs below 2 MB"
    );
}
