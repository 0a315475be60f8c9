//! COCO run-length encoding of binary masks, bit for bit as cocoapi's `maskApi.c` writes it.
//!
//! A mask of `height` rows and `width` columns is scanned **column-major** (down the first
//! column, then the next); `counts` alternate runs of 0s and 1s and always start with a run of
//! 0s (possibly empty). The compressed string is `rleToString`: each count, from the fourth on,
//! is written as its difference to the count two places before it; every value is cut into
//! 5-bit chunks, least significant first, with 0x20 marking "more chunks follow" and 0x10 the
//! sign of the last chunk; each chunk is written as the character `chunk + 48`.

/// Offset added to every 6-bit chunk of the compressed string (`'0'`).
const CHUNK_OFFSET: u8 = 48;
/// Bits of payload per chunk.
const CHUNK_BITS: u32 = 5;
/// Mask of the payload bits of a chunk.
const CHUNK_PAYLOAD: i64 = 0x1f;
/// Flag: another chunk of the same value follows.
const CHUNK_MORE: i64 = 0x20;
/// Flag on the last chunk: the value is negative.
const CHUNK_SIGN: i64 = 0x10;
/// The most chunks one value may take (64-bit values, 5 bits per chunk).
const MAX_CHUNKS: u32 = 13;

/// Why a compressed RLE string or a count list is not a valid mask encoding.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum RleError {
    /// A character outside `'0'..='o'` (48..=111).
    #[error("RLE counts: byte {byte:#04x} at position {position} is not a valid chunk")]
    BadChunk {
        /// Byte offset in the string.
        position: usize,
        /// The byte.
        byte: u8,
    },
    /// The string ends in the middle of a value.
    #[error("RLE counts: the string ends inside a value")]
    Truncated,
    /// A value takes more chunks than a 64-bit count can.
    #[error("RLE counts: value {index} is longer than {MAX_CHUNKS} chunks")]
    Overlong {
        /// Index of the value.
        index: usize,
    },
    /// A decoded run length is negative.
    #[error("RLE counts: run {index} has negative length {value}")]
    NegativeRun {
        /// Index of the run.
        index: usize,
        /// The decoded length.
        value: i64,
    },
    /// The runs do not add up to `height * width`.
    #[error("RLE counts add up to {total} pixels, but the mask is {height} x {width}")]
    WrongTotal {
        /// Sum of the runs.
        total: u64,
        /// Mask height.
        height: u32,
        /// Mask width.
        width: u32,
    },
}

/// A binary mask as COCO run lengths: `size` is `[height, width]`, `counts` column-major.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Rle {
    /// Rows of the mask.
    pub height: u32,
    /// Columns of the mask.
    pub width: u32,
    /// Alternating run lengths of 0s and 1s, starting with 0s, in column-major order.
    pub counts: Vec<u32>,
}

impl Rle {
    /// Encodes the mask whose pixel at column `x`, row `y` is set when `is_set(x, y)`.
    pub fn from_fn(width: u32, height: u32, mut is_set: impl FnMut(u32, u32) -> bool) -> Self {
        let mut counts = Vec::new();
        let mut current = false;
        let mut run = 0u32;
        for x in 0..width {
            for y in 0..height {
                if is_set(x, y) != current {
                    counts.push(run);
                    run = 0;
                    current = !current;
                }
                run += 1;
            }
        }
        counts.push(run);
        Self {
            height,
            width,
            counts,
        }
    }

    /// Encodes a row-major mask (`mask[y * width + x]`).
    ///
    /// # Panics
    /// Never for `mask.len() == width * height`; shorter slices read as unset beyond their end.
    pub fn from_row_major(width: u32, height: u32, mask: &[bool]) -> Self {
        Self::from_fn(width, height, |x, y| {
            mask.get(y as usize * width as usize + x as usize)
                .copied()
                .unwrap_or(false)
        })
    }

    /// The number of set pixels.
    pub fn area(&self) -> u64 {
        self.counts
            .iter()
            .skip(1)
            .step_by(2)
            .map(|&c| u64::from(c))
            .sum()
    }

    /// The mask, row-major (`mask[y * width + x]`).
    pub fn to_row_major(&self) -> Vec<bool> {
        let (w, h) = (self.width as usize, self.height as usize);
        let mut mask = vec![false; w * h];
        let mut index = 0usize;
        let mut value = false;
        for &count in &self.counts {
            for _ in 0..count {
                if value && index < w * h {
                    let (x, y) = (index / h, index % h);
                    mask[y * w + x] = true;
                }
                index += 1;
            }
            value = !value;
        }
        mask
    }

    /// The compressed counts string, exactly as `maskApi.c` `rleToString` writes it.
    pub fn to_compressed_string(&self) -> String {
        let mut out = String::with_capacity(self.counts.len() * 2);
        for (i, &count) in self.counts.iter().enumerate() {
            let mut x = i64::from(count);
            if i > 2 {
                x -= i64::from(self.counts[i - 2]);
            }
            loop {
                let mut chunk = x & CHUNK_PAYLOAD;
                x >>= CHUNK_BITS;
                let more = if chunk & CHUNK_SIGN != 0 {
                    x != -1
                } else {
                    x != 0
                };
                if more {
                    chunk |= CHUNK_MORE;
                }
                // chunk is in 0..64, so the character is ASCII.
                out.push(char::from(chunk as u8 + CHUNK_OFFSET));
                if !more {
                    break;
                }
            }
        }
        out
    }

    /// Decodes a compressed counts string (`maskApi.c` `rleFrString`) for a mask of the given
    /// size, checking that the runs cover it exactly.
    pub fn from_compressed_string(height: u32, width: u32, s: &str) -> Result<Self, RleError> {
        let bytes = s.as_bytes();
        let mut counts: Vec<u32> = Vec::new();
        let mut p = 0usize;
        while p < bytes.len() {
            let mut x: i64 = 0;
            let mut k: u32 = 0;
            loop {
                let byte = *bytes.get(p).ok_or(RleError::Truncated)?;
                let chunk = i64::from(byte) - i64::from(CHUNK_OFFSET);
                if !(0..64).contains(&chunk) {
                    return Err(RleError::BadChunk { position: p, byte });
                }
                if k >= MAX_CHUNKS {
                    return Err(RleError::Overlong {
                        index: counts.len(),
                    });
                }
                x |= (chunk & CHUNK_PAYLOAD) << (CHUNK_BITS * k);
                p += 1;
                k += 1;
                if chunk & CHUNK_MORE == 0 {
                    if chunk & CHUNK_SIGN != 0 && CHUNK_BITS * k < 64 {
                        x |= -1i64 << (CHUNK_BITS * k);
                    }
                    break;
                }
            }
            let index = counts.len();
            if index > 2 {
                x += i64::from(counts[index - 2]);
            }
            let count = u32::try_from(x).map_err(|_| RleError::NegativeRun { index, value: x })?;
            counts.push(count);
        }
        let total: u64 = counts.iter().map(|&c| u64::from(c)).sum();
        if total != u64::from(height) * u64::from(width) {
            return Err(RleError::WrongTotal {
                total,
                height,
                width,
            });
        }
        Ok(Self {
            height,
            width,
            counts,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A column-major mask from run lengths, for building masks from hand-written counts.
    fn mask_from_counts(width: u32, height: u32, counts: &[u32]) -> Vec<bool> {
        let mut column_major = Vec::new();
        let mut value = false;
        for &c in counts {
            column_major.extend(std::iter::repeat_n(value, c as usize));
            value = !value;
        }
        let (w, h) = (width as usize, height as usize);
        let mut row_major = vec![false; w * h];
        for (i, &v) in column_major.iter().enumerate() {
            row_major[(i % h) * w + i / h] = v;
        }
        row_major
    }

    /// Strings computed by hand from the `rleToString` rules (and matching pycocotools 2.0).
    const CASES: [(u32, u32, &[u32], &str); 6] = [
        // 2x2 empty: one run of 4 zeros.
        (2, 2, &[4], "4"),
        // 2x2 full: an empty run of zeros, then 4 ones.
        (2, 2, &[0, 4], "04"),
        // Column-major 0,1,1,0; the third count is not yet a difference (i > 2 only).
        (2, 2, &[1, 2, 1], "121"),
        // Fourth count written as 2 - 1 = 1.
        (11, 1, &[3, 1, 5, 2], "3151"),
        // 40 = 8 + 1*32: chunks 8|0x20 ('X'), 1 ('1'); the fourth, 3 - 40 = -37, is chunks
        // 27|0x20 ('k') and 30 with the sign bit ('N').
        (9, 5, &[1, 40, 1, 3], "1X11kN"),
        // 100 = 4 + 3*32: chunks 4|0x20 ('T'), 3 ('3').
        (10, 10, &[100], "T3"),
    ];

    #[test]
    fn encodes_hand_computed_strings() {
        for (width, height, counts, expected) in CASES {
            let mask = mask_from_counts(width, height, counts);
            let rle = Rle::from_row_major(width, height, &mask);
            assert_eq!(rle.counts, counts, "{width}x{height} {counts:?}");
            assert_eq!(rle.to_compressed_string(), expected, "{counts:?}");
        }
    }

    #[test]
    fn decodes_hand_computed_strings_back_to_the_mask() {
        for (width, height, counts, s) in CASES {
            let rle = Rle::from_compressed_string(height, width, s).expect("valid");
            assert_eq!(rle.counts, counts, "{s}");
            assert_eq!(rle.to_row_major(), mask_from_counts(width, height, counts));
        }
    }

    #[test]
    fn round_trips_pseudo_random_masks() {
        // A fixed LCG: masks with long and short runs, large counts and negative differences.
        let mut state: u64 = 0x2545_f491_4f6c_dd1d;
        for &(width, height) in &[(1u32, 1u32), (7, 3), (64, 48), (333, 250)] {
            let mask: Vec<bool> = (0..width * height)
                .map(|_| {
                    state = state
                        .wrapping_mul(6_364_136_223_846_793_005)
                        .wrapping_add(1_442_695_040_888_963_407);
                    (state >> 60) < 3
                })
                .collect();
            let rle = Rle::from_row_major(width, height, &mask);
            let area = mask.iter().filter(|&&m| m).count() as u64;
            assert_eq!(rle.area(), area);
            let s = rle.to_compressed_string();
            let back = Rle::from_compressed_string(height, width, &s).expect("own output");
            assert_eq!(back, rle);
            assert_eq!(back.to_row_major(), mask);
        }
    }

    #[test]
    fn rejects_malformed_strings() {
        assert_eq!(
            Rle::from_compressed_string(2, 2, "3"),
            Err(RleError::WrongTotal {
                total: 3,
                height: 2,
                width: 2
            })
        );
        assert!(matches!(
            Rle::from_compressed_string(2, 2, "4 "),
            Err(RleError::BadChunk { position: 1, .. })
        ));
        // 'X' says another chunk follows, but the string ends.
        assert_eq!(
            Rle::from_compressed_string(2, 2, "X"),
            Err(RleError::Truncated)
        );
        // Fourth count 1 + (-2) < 0.
        assert!(matches!(
            Rle::from_compressed_string(1, 4, "111N"),
            Err(RleError::NegativeRun { index: 3, .. })
        ));
    }
}
