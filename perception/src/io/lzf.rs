//! LZF (liblzf) block decompression, as PCD `binary_compressed` uses it, plus a compressor.
//!
//! Format: a sequence of chunks, each starting with a control byte `c`:
//! - `c < 32`: a literal run of `c + 1` bytes follows;
//! - otherwise a back-reference: length `c >> 5` (when 7, one more byte is added), `+ 2` bytes are
//!   copied from `distance = ((c & 0x1f) << 8 | next_byte) + 1` bytes back in the output (runs may
//!   overlap their own output).
//!
//! No crate was used: the format is small and a decoder that checks every bound is short. The
//! compressor exists so tests (and a future PCD writer) can produce real compressed blocks.

/// A malformed LZF block.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum LzfError {
    /// The input ended inside a chunk.
    #[error("LZF input truncated at byte {at}")]
    Truncated {
        /// Input offset of the incomplete chunk.
        at: usize,
    },
    /// A back-reference points before the start of the output.
    #[error(
        "LZF back-reference at byte {at} reaches {distance} bytes back with only {produced} produced"
    )]
    BadBackReference {
        /// Input offset of the chunk.
        at: usize,
        /// Distance back.
        distance: usize,
        /// Bytes of output so far.
        produced: usize,
    },
    /// The block decodes to more than the declared size.
    #[error("LZF output exceeds the declared {expected} bytes")]
    Overflow {
        /// Declared uncompressed size.
        expected: usize,
    },
    /// The block decodes to fewer bytes than declared.
    #[error("LZF output is {actual} bytes, declared {expected}")]
    Short {
        /// Declared uncompressed size.
        expected: usize,
        /// Bytes produced.
        actual: usize,
    },
}

/// The most output one input byte can produce: a 3-byte back-reference expands to 264 bytes,
/// literals never expand. A block of `n` bytes decodes to at most `n * MAX_EXPANSION` bytes.
pub const MAX_EXPANSION: usize = 88;

/// Decompresses one LZF block that must expand to exactly `expected_len` bytes.
pub fn decompress(input: &[u8], expected_len: usize) -> Result<Vec<u8>, LzfError> {
    // Bound the allocation by what the input can expand to, whatever the caller declared.
    let mut out: Vec<u8> =
        Vec::with_capacity(expected_len.min(input.len().saturating_mul(MAX_EXPANSION)));
    let mut i = 0;
    while i < input.len() {
        let at = i;
        let ctrl = usize::from(input[i]);
        i += 1;
        if ctrl < 32 {
            let len = ctrl + 1;
            let lit = input.get(i..i + len).ok_or(LzfError::Truncated { at })?;
            if out.len() + len > expected_len {
                return Err(LzfError::Overflow {
                    expected: expected_len,
                });
            }
            out.extend_from_slice(lit);
            i += len;
        } else {
            let mut len = ctrl >> 5;
            if len == 7 {
                len += usize::from(*input.get(i).ok_or(LzfError::Truncated { at })?);
                i += 1;
            }
            let low = usize::from(*input.get(i).ok_or(LzfError::Truncated { at })?);
            i += 1;
            let distance = ((ctrl & 0x1f) << 8 | low) + 1;
            let len = len + 2;
            if distance > out.len() {
                return Err(LzfError::BadBackReference {
                    at,
                    distance,
                    produced: out.len(),
                });
            }
            if out.len() + len > expected_len {
                return Err(LzfError::Overflow {
                    expected: expected_len,
                });
            }
            let start = out.len() - distance;
            if distance >= len {
                out.extend_from_within(start..start + len);
            } else {
                // Overlapping run: each byte may be one just written.
                for k in 0..len {
                    let b = out[start + k];
                    out.push(b);
                }
            }
        }
    }
    if out.len() != expected_len {
        return Err(LzfError::Short {
            expected: expected_len,
            actual: out.len(),
        });
    }
    Ok(out)
}

/// Longest back-reference the format encodes.
const MAX_MATCH: usize = 264;
/// Farthest back-reference the format encodes.
const MAX_DISTANCE: usize = 8192;
const HASH_BITS: u32 = 14;

/// Compresses `input` into one LZF block (greedy, hash of 3 bytes; output decodable by liblzf).
pub fn compress(input: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(input.len() + input.len() / 32 + 1);
    let mut table = vec![usize::MAX; 1 << HASH_BITS];
    let mut lit_start = 0;
    let mut i = 0;
    let flush = |out: &mut Vec<u8>, lits: &[u8]| {
        for chunk in lits.chunks(32) {
            out.push((chunk.len() - 1) as u8);
            out.extend_from_slice(chunk);
        }
    };
    while i + 2 < input.len() {
        let key =
            u32::from(input[i]) << 16 | u32::from(input[i + 1]) << 8 | u32::from(input[i + 2]);
        let h = (key.wrapping_mul(2_654_435_761) >> (32 - HASH_BITS)) as usize;
        let r = table[h];
        table[h] = i;
        if r != usize::MAX && i - r <= MAX_DISTANCE && input[r..r + 3] == input[i..i + 3] {
            let max_len = (input.len() - i).min(MAX_MATCH);
            let mut len = 3;
            while len < max_len && input[r + len] == input[i + len] {
                len += 1;
            }
            flush(&mut out, &input[lit_start..i]);
            let off = i - r - 1;
            let l = len - 2;
            if l < 7 {
                out.push(((l as u8) << 5) | (off >> 8) as u8);
            } else {
                out.push((7 << 5) | (off >> 8) as u8);
                out.push((l - 7) as u8);
            }
            out.push((off & 0xff) as u8);
            i += len;
            lit_start = i;
        } else {
            i += 1;
        }
    }
    flush(&mut out, &input[lit_start..]);
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn decodes_hand_built_literal_and_back_reference() {
        // "abc" literal, then copy 3 bytes from 3 back.
        let block = [0x02, b'a', b'b', b'c', 0x20, 0x02];
        assert_eq!(decompress(&block, 6).expect("valid"), b"abcabc");
    }

    #[test]
    fn decodes_overlapping_long_run() {
        // 'a', then a run of 7 + 5 + 2 = 14 bytes at distance 1.
        let block = [0x00, b'a', 0xE0, 0x05, 0x00];
        assert_eq!(decompress(&block, 15).expect("valid"), vec![b'a'; 15]);
    }

    #[test]
    fn rejects_back_reference_before_start() {
        let block = [0x00, b'a', 0x20, 0x05];
        assert_eq!(
            decompress(&block, 4),
            Err(LzfError::BadBackReference {
                at: 2,
                distance: 6,
                produced: 1
            })
        );
    }

    #[test]
    fn rejects_truncated_literal_and_reference() {
        assert_eq!(
            decompress(&[0x03, b'a'], 4),
            Err(LzfError::Truncated { at: 0 })
        );
        assert_eq!(
            decompress(&[0x00, b'a', 0xE0], 10),
            Err(LzfError::Truncated { at: 2 })
        );
    }

    #[test]
    fn rejects_output_longer_or_shorter_than_declared() {
        let block = [0x02, b'a', b'b', b'c'];
        assert_eq!(
            decompress(&block, 2),
            Err(LzfError::Overflow { expected: 2 })
        );
        assert_eq!(
            decompress(&block, 5),
            Err(LzfError::Short {
                expected: 5,
                actual: 3
            })
        );
    }

    #[test]
    fn compresses_repetitive_data() {
        let data: Vec<u8> = (0..10_000).map(|i| (i % 7) as u8).collect();
        let c = compress(&data);
        assert!(c.len() < data.len() / 10, "{} bytes", c.len());
        assert_eq!(decompress(&c, data.len()).expect("round trip"), data);
    }

    proptest! {
        #[test]
        fn compress_decompress_round_trips(data in prop::collection::vec(0_u8..4, 0..5000)) {
            let c = compress(&data);
            prop_assert_eq!(decompress(&c, data.len()).expect("round trip"), data);
        }

        #[test]
        fn random_blocks_never_panic(block in prop::collection::vec(any::<u8>(), 0..200), n in 0_usize..400) {
            if let Ok(out) = decompress(&block, n) {
                prop_assert_eq!(out.len(), n);
            }
        }
    }
}
