//! The CRC-32 of every checked container: link packets, tables, the joint decoder blob
//! and recordings. One algorithm, CRC-32/ISO-HDLC (zlib's, zip's and Ethernet's `crc32`);
//! two table sizes of it. A leaf: it uses no other module of the crate. `no_std`.

use crc::{Crc, Table, CRC_32_ISO_HDLC};

/// CRC-32/ISO-HDLC with the 256-entry table (1 KiB): link packets, tables, the blob.
pub const CRC32: Crc<u32> = Crc::<u32>::new(&CRC_32_ISO_HDLC);

/// The same CRC with a slice-by-16 table (16 KiB) for throughput: recordings, whose
/// frames are checked whole on every read.
pub const CRC32_SLICE16: Crc<u32, Table<16>> = Crc::<u32, Table<16>>::new(&CRC_32_ISO_HDLC);

/// The CRC-32/ISO-HDLC of `bytes` (for crates that do not depend on `crc`, e.g. a zip
/// writer).
pub fn crc32(bytes: &[u8]) -> u32 {
    CRC32_SLICE16.checksum(bytes)
}

#[cfg(test)]
mod tests {
    #[test]
    fn check_value_of_both_tables() {
        assert_eq!(super::CRC32.checksum(b"123456789"), 0xcbf4_3926);
        assert_eq!(super::CRC32_SLICE16.checksum(b"123456789"), 0xcbf4_3926);
        assert_eq!(super::crc32(b"123456789"), 0xcbf4_3926);
    }
}
