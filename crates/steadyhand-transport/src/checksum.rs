//! The CRC-32C (Castagnoli) that ends every packet ([`crate::packet`]): on x86-64 with SSE4.2
//! the `crc32` instruction over 8-byte words, elsewhere the `crc32c` crate. Every round trip
//! computes four (two encodes, two decodes), and for frames of our size (56–100 bytes) the
//! crate's path, built for long buffers, spends more on its setup than on the bytes (the two
//! side by side: docs/BENCHMARKS.md).

/// The CRC-32C of `bytes`, as `crc32c::crc32c` computes it.
pub(crate) fn crc32c(bytes: &[u8]) -> u32 {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("sse4.2") {
        // SAFETY: the CPU has SSE4.2, checked just now (std caches the answer).
        return unsafe { crc32c_sse42(bytes) };
    }
    crc32c::crc32c(bytes)
}

/// CRC-32C with the SSE4.2 `crc32` instruction: eight bytes at a time, then the rest one by
/// one (initial value and final inversion as the standard's).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "sse4.2")]
fn crc32c_sse42(bytes: &[u8]) -> u32 {
    use std::arch::x86_64::{_mm_crc32_u8, _mm_crc32_u64};
    let mut words = bytes.chunks_exact(8);
    let mut crc = u64::from(u32::MAX);
    for word in &mut words {
        let word: [u8; 8] = word.try_into().expect("chunks of 8");
        crc = _mm_crc32_u64(crc, u64::from_le_bytes(word));
    }
    // (The 64-bit instruction leaves the CRC in the low 32 bits.)
    let mut crc = crc as u32;
    for &byte in words.remainder() {
        crc = _mm_crc32_u8(crc, byte);
    }
    !crc
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_standard_check_value() {
        // CRC-32C of the ASCII digits 1 to 9 (RFC 3720, the iSCSI CRC).
        assert_eq!(crc32c(b"123456789"), 0xE306_9283);
        assert_eq!(crc32c(b""), 0);
    }

    #[test]
    fn equals_the_crc32c_crate_for_every_length_and_alignment() {
        let data: Vec<u8> =
            (0..400u32).map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8).collect();
        for start in 0..8 {
            for end in start..=data.len() {
                let bytes = &data[start..end];
                assert_eq!(crc32c(bytes), crc32c::crc32c(bytes), "bytes {start}..{end}");
            }
        }
    }
}
