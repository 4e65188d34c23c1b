//! Bounded chunk decompression shared by the MCAP and ROS1 readers. A declared uncompressed
//! size is only trusted up to [`size_cap`], and never used to allocate ahead of the data;
//! the output buffer is reused between chunks.

use std::io::Read;

/// Largest decompressed chunk accepted at all (4 GiB).
const ABSOLUTE_CAP: u64 = 4 << 30;
/// Largest compression ratio believed when sizing a buffer from a header.
const MAX_RATIO: u64 = 10_000;

/// The most bytes a chunk of `compressed_len` bytes may decompress to.
pub fn size_cap(compressed_len: usize) -> u64 {
    (compressed_len as u64)
        .saturating_mul(MAX_RATIO)
        .saturating_add(1 << 20)
        .min(ABSOLUTE_CAP)
}

/// Compression of a chunk.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Codec {
    None,
    Zstd,
    /// LZ4 frame format (MCAP `lz4` and ROS1 `lz4` chunks).
    Lz4Frame,
    Bz2,
}

/// Decompresses `input` into `out` (cleared first), expecting exactly `declared` bytes.
/// Returns a description of the problem on failure (the caller adds file and offset); `out`
/// then holds what could be decompressed before the problem.
pub fn decompress(
    codec: Codec,
    input: &[u8],
    declared: u64,
    out: &mut Vec<u8>,
) -> Result<(), String> {
    let cap = size_cap(input.len());
    if declared > cap {
        return Err(format!(
            "chunk declares {declared} uncompressed bytes from {} compressed bytes, beyond the sane limit of {cap}",
            input.len()
        ));
    }
    out.clear();
    // Reserve from the declaration only as far as the input could plausibly expand at once;
    // beyond that the buffer grows with the bytes really produced, so a header that lies
    // about its size cannot make us allocate it (fuzz regression, tests/ingest_fuzz_regressions.rs).
    let initial = (declared as usize).min(input.len().saturating_mul(8).saturating_add(1 << 16));
    match codec {
        Codec::None => {
            if input.len() as u64 != declared {
                // Keep what is there (up to the declared size) for the caller to salvage.
                out.extend_from_slice(&input[..input.len().min(declared as usize)]);
                return Err(format!(
                    "uncompressed chunk holds {} bytes but declares {declared}",
                    input.len()
                ));
            }
            out.extend_from_slice(input);
            return Ok(());
        }
        Codec::Zstd => {
            out.reserve(initial);
            let mut d = zstd::stream::read::Decoder::with_buffer(input)
                .map_err(|e| format!("zstd: {e}"))?;
            read_bounded(&mut d, declared, out).map_err(|e| format!("zstd: {e}"))?;
        }
        Codec::Lz4Frame => {
            out.reserve(initial);
            let mut d = lz4_flex::frame::FrameDecoder::new(input);
            read_bounded(&mut d, declared, out).map_err(|e| format!("lz4: {e}"))?;
        }
        Codec::Bz2 => {
            out.reserve(initial);
            let mut d = bzip2::read::BzDecoder::new(input);
            read_bounded(&mut d, declared, out).map_err(|e| format!("bz2: {e}"))?;
        }
    }
    if out.len() as u64 != declared {
        return Err(format!(
            "chunk decompressed to {} bytes but declares {declared}",
            out.len()
        ));
    }
    Ok(())
}

/// Reads at most `declared + 1` bytes (to notice overlong output) into `out`.
fn read_bounded(r: &mut impl Read, declared: u64, out: &mut Vec<u8>) -> std::io::Result<()> {
    r.take(declared + 1).read_to_end(out)?;
    Ok(())
}
