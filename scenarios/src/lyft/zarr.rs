//! Just enough zarr v2 to read l5kit datasets: 1-D arrays of packed numpy structured records,
//! stored as Blosc-compressed chunk files, read one chunk at a time.
//!
//! Blosc frames (c-blosc 1.x): a 16-byte header (version, lz version, flags, typesize, nbytes,
//! blocksize, cbytes, all little endian), then the start offset of every block, then the blocks.
//! A block holds one stream, or `typesize` streams when it was split, each as a 4-byte size and
//! its LZ4 data (stored raw when the size equals the stream length). Byte shuffle is undone per
//! block. Flags: bit 0 byte shuffle, bit 1 stored uncompressed, bit 2 bit shuffle (not
//! supported), bit 4 streams not split, bits 5–7 the codec (1 = LZ4, 2 = LZ4HC, same format).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use serde::Deserialize;

/// Where an error happened and what it is.
pub(crate) type ZarrResult<T> = Result<T, (PathBuf, String)>;

/// Largest decompressed chunk accepted, bytes: far above l5kit's (its agents chunks hold 20,000
/// records of 105 bytes), low enough that a damaged header cannot ask for memory without bound.
pub(crate) const MAX_CHUNK_BYTES: usize = 1 << 30;

/// Decompresses one Blosc frame (at most [`MAX_CHUNK_BYTES`] of output).
pub(crate) fn blosc_decompress(src: &[u8]) -> Result<Vec<u8>, String> {
    if src.len() < 16 {
        return Err(format!("Blosc frame of {} bytes is shorter than its 16-byte header", src.len()));
    }
    let u32_at = |i: usize| u32::from_le_bytes([src[i], src[i + 1], src[i + 2], src[i + 3]]) as usize;
    let (flags, typesize) = (src[2], src[3] as usize);
    let (nbytes, blocksize, cbytes) = (u32_at(4), u32_at(8), u32_at(12));
    if cbytes != src.len() {
        return Err(format!("Blosc header says {cbytes} bytes but the chunk has {}; it may be truncated", src.len()));
    }
    if nbytes > MAX_CHUNK_BYTES {
        return Err(format!("Blosc header says {nbytes} bytes decompressed, over the {MAX_CHUNK_BYTES} accepted"));
    }
    if flags & 0x02 != 0 {
        return src.get(16..16 + nbytes).map(<[u8]>::to_vec).ok_or_else(|| "stored chunk shorter than its size".into());
    }
    if flags & 0x04 != 0 {
        return Err("Blosc bit shuffle is not supported".into());
    }
    let codec = flags >> 5;
    if codec != 1 && codec != 2 {
        return Err(format!("Blosc codec {codec} is not supported (only LZ4)"));
    }
    if blocksize == 0 || typesize == 0 {
        return Err("Blosc header with a zero block or type size".into());
    }
    let nblocks = nbytes.div_ceil(blocksize);
    if src.len() < 16 + 4 * nblocks {
        return Err("Blosc block table is cut short".into());
    }
    let mut out = Vec::with_capacity(nbytes);
    for b in 0..nblocks {
        let bsize = blocksize.min(nbytes - b * blocksize);
        let streams = if flags & 0x10 == 0 && typesize <= 16 && bsize % typesize == 0 { typesize } else { 1 };
        let mut pos = u32_at(16 + 4 * b);
        let mut block = Vec::with_capacity(bsize);
        for s in 0..streams {
            let len = bsize / streams + if s + 1 == streams { bsize % streams } else { 0 };
            let size_bytes =
                src.get(pos..pos + 4).ok_or_else(|| format!("block {b} starts past the end of the chunk"))?;
            let csize = i32::from_le_bytes([size_bytes[0], size_bytes[1], size_bytes[2], size_bytes[3]]);
            pos += 4;
            if csize < 0 {
                return Err(format!("block {b}: negative stream size"));
            }
            let data = src
                .get(pos..pos + csize as usize)
                .ok_or_else(|| format!("block {b}: stream runs past the end of the chunk"))?;
            pos += csize as usize;
            if csize as usize == len {
                block.extend_from_slice(data);
            } else {
                let start = block.len();
                block.resize(start + len, 0);
                let n = lz4_flex::block::decompress_into(data, &mut block[start..])
                    .map_err(|e| format!("block {b}: LZ4: {e}"))?;
                if n != len {
                    return Err(format!("block {b}: LZ4 gave {n} bytes, expected {len}"));
                }
            }
        }
        if flags & 0x01 != 0 && typesize > 1 {
            block = unshuffle(&block, typesize);
        }
        out.extend_from_slice(&block);
    }
    Ok(out)
}

/// Undoes Blosc's byte shuffle of one block: byte j of element i was stored at j·n + i.
fn unshuffle(src: &[u8], typesize: usize) -> Vec<u8> {
    let n = src.len() / typesize;
    let mut out = vec![0u8; src.len()];
    for j in 0..typesize {
        for i in 0..n {
            out[i * typesize + j] = src[j * n + i];
        }
    }
    out[n * typesize..].copy_from_slice(&src[n * typesize..]);
    out
}

#[derive(Deserialize)]
struct ZArray {
    zarr_format: u32,
    shape: Vec<usize>,
    chunks: Vec<usize>,
    dtype: Vec<serde_json::Value>,
    compressor: Option<serde_json::Value>,
    order: String,
}

/// A field of a structured record: byte offset, numpy type string and shape (`[]` for a scalar).
#[derive(Clone, Debug)]
pub(crate) struct Field {
    pub offset: usize,
    pub kind: String,
    pub shape: Vec<usize>,
}

fn type_size(t: &str) -> Option<usize> {
    let t = t.trim_start_matches(['<', '|', '=']);
    if let Some(n) = t.strip_prefix('U') {
        return n.parse::<usize>().ok().map(|n| 4 * n);
    }
    match t {
        "f8" | "i8" | "u8" => Some(8),
        "f4" | "i4" | "u4" => Some(4),
        "i2" | "u2" | "f2" => Some(2),
        "i1" | "u1" | "b1" => Some(1),
        _ => None,
    }
}

/// Largest record accepted, bytes (l5kit's largest is 105).
const MAX_RECORD_BYTES: usize = 1 << 16;

/// A 1-D zarr array of structured records, read chunk by chunk (one chunk cached).
pub(crate) struct RecordArray {
    dir: PathBuf,
    pub len: usize,
    chunk: usize,
    pub record_size: usize,
    fields: HashMap<String, Field>,
    blosc: bool,
    cached: Option<(usize, Vec<u8>)>,
}

impl RecordArray {
    /// Opens `dir` (a zarr array folder with `.zarray`).
    pub fn open(dir: &Path) -> ZarrResult<Self> {
        let meta_path = dir.join(".zarray");
        let err = |what: String| (meta_path.clone(), what);
        let text = std::fs::read_to_string(&meta_path).map_err(|e| err(e.to_string()))?;
        let z: ZArray = serde_json::from_str(&text).map_err(|e| err(format!("bad .zarray: {e}")))?;
        if z.zarr_format != 2 || z.shape.len() != 1 || z.chunks.len() != 1 || z.order != "C" {
            return Err(err("expected a 1-D, C-order zarr v2 array".into()));
        }
        let mut fields = HashMap::new();
        let mut offset: usize = 0;
        for f in &z.dtype {
            let parts = f.as_array().ok_or_else(|| err(format!("dtype entry {f} is not a list")))?;
            let name =
                parts.first().and_then(|v| v.as_str()).ok_or_else(|| err(format!("dtype entry {f} has no name")))?;
            let kind =
                parts.get(1).and_then(|v| v.as_str()).ok_or_else(|| err(format!("dtype entry {f} has no type")))?;
            let size = type_size(kind).ok_or_else(|| err(format!("field `{name}`: unsupported type {kind}")))?;
            let shape: Vec<usize> = match parts.get(2) {
                None => vec![],
                Some(dims) => dims
                    .as_array()
                    .and_then(|d| d.iter().map(|x| x.as_u64().and_then(|x| usize::try_from(x).ok())).collect())
                    .ok_or_else(|| err(format!("field `{name}`: shape {dims} is not a list of sizes")))?,
            };
            let bytes = shape
                .iter()
                .try_fold(size, |acc, &d| acc.checked_mul(d))
                .filter(|&b| b <= MAX_RECORD_BYTES)
                .ok_or_else(|| err(format!("field `{name}`: shape {shape:?} is too large")))?;
            fields.insert(name.to_string(), Field { offset, kind: kind.to_string(), shape });
            offset += bytes;
            if offset > MAX_RECORD_BYTES {
                return Err(err(format!("records of over {MAX_RECORD_BYTES} bytes")));
            }
        }
        if offset == 0 {
            return Err(err("the dtype has no field".into()));
        }
        let (len, chunk) = (z.shape[0], z.chunks[0]);
        if chunk == 0 {
            return Err(err("chunks of 0 records".into()));
        }
        // A chunk larger than the array is allowed (zarr pads the last one); only the records
        // that exist are ever read, so the largest chunk that can matter is the array's length.
        if chunk.min(len).checked_mul(offset).is_none_or(|b| b > MAX_CHUNK_BYTES) {
            return Err(err(format!(
                "chunks of {chunk} records of {offset} bytes are over the {MAX_CHUNK_BYTES} bytes accepted"
            )));
        }
        let blosc = match &z.compressor {
            None => false,
            Some(c) if c["id"] == "blosc" => true,
            Some(c) => return Err(err(format!("compressor {c} is not supported (only Blosc)"))),
        };
        Ok(RecordArray { dir: dir.to_path_buf(), len, chunk, record_size: offset, fields, blosc, cached: None })
    }

    /// The offset of field `name`, checking its type and its shape (`&[]` for a scalar), so a
    /// file whose layout differs from l5kit's is refused rather than read at the wrong offsets.
    pub fn field(&self, name: &str, kind: &str, shape: &[usize]) -> ZarrResult<usize> {
        let err = |what: String| (self.dir.join(".zarray"), what);
        match self.fields.get(name) {
            Some(f) if f.kind != kind => Err(err(format!("field `{name}` has type {}, expected {kind}", f.kind))),
            Some(f) if f.shape != shape => {
                Err(err(format!("field `{name}` has shape {:?}, expected {shape:?} (l5kit's layout)", f.shape)))
            }
            Some(f) => Ok(f.offset),
            None => Err(err(format!("no field `{name}`"))),
        }
    }

    fn load_chunk(&mut self, k: usize) -> ZarrResult<&[u8]> {
        if self.cached.as_ref().map(|c| c.0) != Some(k) {
            let path = self.dir.join(k.to_string());
            let raw = std::fs::read(&path).map_err(|e| (path.clone(), e.to_string()))?;
            let bytes = if self.blosc { blosc_decompress(&raw).map_err(|e| (path.clone(), e))? } else { raw };
            // At most MAX_CHUNK_BYTES (checked at open): no overflow.
            let want = self.chunk.min(self.len) * self.record_size;
            if bytes.len() < want.min((self.len - k * self.chunk) * self.record_size) {
                return Err((path, format!("chunk holds {} bytes, expected {want}", bytes.len())));
            }
            self.cached = Some((k, bytes));
        }
        Ok(&self.cached.as_ref().expect("just loaded").1)
    }

    /// The bytes of record `i`.
    pub fn record(&mut self, i: usize) -> ZarrResult<Vec<u8>> {
        if i >= self.len {
            return Err((self.dir.clone(), format!("record {i} is past the end ({} records)", self.len)));
        }
        let (k, r) = (i / self.chunk, i % self.chunk);
        let size = self.record_size;
        let chunk = self.load_chunk(k)?;
        Ok(chunk[r * size..(r + 1) * size].to_vec())
    }
}

/// Little-endian readers over a record.
pub(crate) fn f64_at(rec: &[u8], off: usize) -> f64 {
    f64::from_le_bytes(rec[off..off + 8].try_into().expect("8 bytes"))
}
pub(crate) fn f32_at(rec: &[u8], off: usize) -> f32 {
    f32::from_le_bytes(rec[off..off + 4].try_into().expect("4 bytes"))
}
pub(crate) fn i64_at(rec: &[u8], off: usize) -> i64 {
    i64::from_le_bytes(rec[off..off + 8].try_into().expect("8 bytes"))
}
pub(crate) fn u64_at(rec: &[u8], off: usize) -> u64 {
    u64::from_le_bytes(rec[off..off + 8].try_into().expect("8 bytes"))
}
/// A numpy `<Un` string (UTF-32LE, NUL padded).
pub(crate) fn utf32_at(rec: &[u8], off: usize, chars: usize) -> String {
    (0..chars)
        .map(|c| u32::from_le_bytes(rec[off + 4 * c..off + 4 * c + 4].try_into().expect("4 bytes")))
        .take_while(|&u| u != 0)
        .filter_map(char::from_u32)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Builds a Blosc frame the way c-blosc does for one unsplit, shuffled LZ4 block.
    fn frame(data: &[u8], typesize: usize) -> Vec<u8> {
        let n = data.len() / typesize;
        let mut shuffled = vec![0u8; data.len()];
        for i in 0..n {
            for j in 0..typesize {
                shuffled[j * n + i] = data[i * typesize + j];
            }
        }
        shuffled[n * typesize..].copy_from_slice(&data[n * typesize..]);
        let comp = lz4_flex::block::compress(&shuffled);
        let mut out = vec![2u8, 1, 0x31, typesize as u8];
        let total = 16 + 4 + 4 + comp.len();
        for v in [data.len() as u32, data.len() as u32, total as u32] {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out.extend_from_slice(&20u32.to_le_bytes());
        out.extend_from_slice(&(comp.len() as i32).to_le_bytes());
        out.extend_from_slice(&comp);
        out
    }

    #[test]
    fn blosc_round_trip_and_damage() {
        let data: Vec<u8> = (0..1000u32).flat_map(|i| (i as f64 * 0.37).to_le_bytes()).chain([7u8, 9]).collect();
        let f = frame(&data, 8);
        assert_eq!(blosc_decompress(&f).unwrap(), data);
        assert!(blosc_decompress(&f[..f.len() - 10]).unwrap_err().contains("truncated"));
        assert!(blosc_decompress(&f[..8]).is_err());
    }

    #[test]
    fn utf32_strings_stop_at_nul() {
        let mut rec = vec![0u8; 64];
        for (i, c) in "host-a101".chars().enumerate() {
            rec[4 * i..4 * i + 4].copy_from_slice(&(c as u32).to_le_bytes());
        }
        assert_eq!(utf32_at(&rec, 0, 16), "host-a101");
    }
}
