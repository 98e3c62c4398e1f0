//! TFRecord framing, read one record at a time.
//!
//! Each record is: `u64` little-endian length, `u32` masked CRC-32C of those 8 bytes, the data,
//! `u32` masked CRC-32C of the data. Both checksums are verified. A CRC is masked as
//! `((crc >> 15) | (crc << 17)) + 0xa282ead8` (wrapping), TensorFlow's convention.

use std::io::{BufReader, ErrorKind, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

/// Records larger than this are taken as a damaged length field (a Waymo scenario is ~1–10 MB).
pub const MAX_RECORD_BYTES: u64 = 1 << 30;

/// The CRC-32C (Castagnoli, reflected polynomial 0x82F63B78) lookup table.
const CRC32C_TABLE: [u32; 256] = {
    let mut table = [0u32; 256];
    let mut i = 0;
    while i < 256 {
        let mut c = i as u32;
        let mut k = 0;
        while k < 8 {
            c = if c & 1 != 0 { (c >> 1) ^ 0x82F6_3B78 } else { c >> 1 };
            k += 1;
        }
        table[i] = c;
        i += 1;
    }
    table
};

/// CRC-32C of `bytes`.
pub fn crc32c(bytes: &[u8]) -> u32 {
    let mut c = !0u32;
    for b in bytes {
        c = CRC32C_TABLE[((c ^ *b as u32) & 0xff) as usize] ^ (c >> 8);
    }
    !c
}

/// The masked CRC-32C TFRecord stores.
pub fn masked_crc32c(bytes: &[u8]) -> u32 {
    let c = crc32c(bytes);
    c.rotate_right(15).wrapping_add(0xa282_ead8)
}

/// Frames `data` as one TFRecord (what [`Records`] reads back); used to write test files.
pub fn frame(data: &[u8]) -> Vec<u8> {
    let len = (data.len() as u64).to_le_bytes();
    let mut out = Vec::with_capacity(data.len() + 16);
    out.extend_from_slice(&len);
    out.extend_from_slice(&masked_crc32c(&len).to_le_bytes());
    out.extend_from_slice(data);
    out.extend_from_slice(&masked_crc32c(data).to_le_bytes());
    out
}

/// A damaged record: the file, the record's index and byte offset, and what is wrong.
pub type FramingError = (PathBuf, String);

/// Reads the records of a TFRecord file in order, holding one record at a time.
pub struct Records {
    path: PathBuf,
    reader: BufReader<std::fs::File>,
    index: usize,
    offset: u64,
}

impl Records {
    /// Opens `path`.
    pub fn open(path: &Path) -> std::io::Result<Self> {
        let file = std::fs::File::open(path)?;
        Ok(Records { path: path.to_path_buf(), reader: BufReader::new(file), index: 0, offset: 0 })
    }

    fn err(&self, what: String) -> FramingError {
        (self.path.clone(), format!("record {} at byte {}: {what}", self.index, self.offset))
    }

    /// Reads and checks the next record's header; `None` at a clean end of file.
    fn header(&mut self) -> Result<Option<u64>, FramingError> {
        let mut head = [0u8; 12];
        let mut got = 0;
        while got < head.len() {
            match self.reader.read(&mut head[got..]) {
                Ok(0) => break,
                Ok(n) => got += n,
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(e) => return Err(self.err(format!("read failed: {e}"))),
            }
        }
        if got == 0 {
            return Ok(None);
        }
        if got < head.len() {
            return Err(self.err(format!("truncated header: {got} of 12 bytes")));
        }
        let len = u64::from_le_bytes(head[..8].try_into().expect("8 bytes"));
        let crc = u32::from_le_bytes(head[8..].try_into().expect("4 bytes"));
        if masked_crc32c(&head[..8]) != crc {
            return Err(self.err(format!("length CRC mismatch (length field reads {len})")));
        }
        if len > MAX_RECORD_BYTES {
            return Err(self.err(format!("length {len} exceeds {MAX_RECORD_BYTES} bytes")));
        }
        Ok(Some(len))
    }

    fn advance(&mut self, len: u64) {
        self.index += 1;
        self.offset += len + 16;
    }

    /// The next record's data (CRCs verified), or `None` at the end of the file.
    pub fn next_record(&mut self) -> Result<Option<Vec<u8>>, FramingError> {
        let Some(len) = self.header()? else { return Ok(None) };
        let mut data = vec![0u8; len as usize];
        let mut crc = [0u8; 4];
        if let Err(e) = self.reader.read_exact(&mut data).and_then(|_| self.reader.read_exact(&mut crc)) {
            return Err(if e.kind() == ErrorKind::UnexpectedEof {
                self.err(format!("truncated: the header announces {len} data bytes and a CRC"))
            } else {
                self.err(format!("read failed: {e}"))
            });
        }
        if masked_crc32c(&data) != u32::from_le_bytes(crc) {
            return Err(self.err("data CRC mismatch".into()));
        }
        self.advance(len);
        Ok(Some(data))
    }

    /// Skips the next record without reading its data (its header CRC is still checked);
    /// `false` at the end of the file.
    pub fn skip_record(&mut self) -> Result<bool, FramingError> {
        let Some(len) = self.header()? else { return Ok(false) };
        let end = self.offset + 12 + len + 4;
        let size = self.reader.get_ref().metadata().map_err(|e| self.err(format!("stat failed: {e}")))?.len();
        if end > size {
            return Err(self.err(format!("truncated: the header announces {len} data bytes and a CRC")));
        }
        self.reader.seek(SeekFrom::Start(end)).map_err(|e| self.err(format!("seek failed: {e}")))?;
        self.advance(len);
        Ok(true)
    }

    /// Index of the next record.
    pub fn index(&self) -> usize {
        self.index
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc32c_matches_the_published_check_value() {
        // The standard check value of CRC-32C over the ASCII digits 1–9.
        assert_eq!(crc32c(b"123456789"), 0xE306_9283);
        assert_eq!(crc32c(b""), 0);
    }

    #[test]
    fn framed_records_read_back_and_damage_is_caught() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.tfrecord");
        let mut bytes = frame(b"first");
        bytes.extend(frame(b""));
        bytes.extend(frame(&[7u8; 1000]));
        std::fs::write(&path, &bytes).unwrap();
        let mut r = Records::open(&path).unwrap();
        assert_eq!(r.next_record().unwrap().unwrap(), b"first");
        assert_eq!(r.next_record().unwrap().unwrap(), b"");
        assert_eq!(r.next_record().unwrap().unwrap().len(), 1000);
        assert!(r.next_record().unwrap().is_none());
        let mut r = Records::open(&path).unwrap();
        let mut n = 0;
        while r.skip_record().unwrap() {
            n += 1;
        }
        assert_eq!(n, 3);

        let mut flipped = bytes.clone();
        flipped[12 + 2] ^= 0x10; // inside the first record's data
        std::fs::write(&path, &flipped).unwrap();
        let e = Records::open(&path).unwrap().next_record().unwrap_err();
        assert!(e.1.contains("record 0") && e.1.contains("data CRC"), "{}", e.1);

        let mut flipped = bytes.clone();
        flipped[1] ^= 0x01; // the length field
        std::fs::write(&path, &flipped).unwrap();
        let e = Records::open(&path).unwrap().next_record().unwrap_err();
        assert!(e.1.contains("length CRC"), "{}", e.1);

        std::fs::write(&path, &bytes[..bytes.len() - 3]).unwrap();
        let mut r = Records::open(&path).unwrap();
        r.next_record().unwrap();
        r.next_record().unwrap();
        let e = r.next_record().unwrap_err();
        assert!(e.1.contains("record 2") && e.1.contains("truncated"), "{}", e.1);
    }
}
