//! File container for training checkpoints (trained models are safetensors folders, see
//! [`crate::train::save_model`]).
//!
//! Layout (little-endian): magic `VSLEARN1`, `u64` header length, header JSON, `u64` blob
//! count, then per blob `u64` length + bytes, and a trailing `u64` FNV-1a checksum of all
//! preceding bytes. Blobs are burn `ModuleRecord`/`ModuleOptimizer` bytes (burnpack format,
//! burn's own recorder in 0.22); the JSON header holds configs, standardiser, split and
//! history. Files are written with `vservo_io::write_atomic`, so a crash leaves the
//! previous file intact; a truncated or altered file fails the checksum with a clear error.

use std::path::Path;

use crate::error::{Error, Result, io_err};

const MAGIC: &[u8; 8] = b"VSLEARN1";

/// FNV-1a (64-bit) of `bytes`.
#[must_use]
pub fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

/// Encode a header and blobs.
#[must_use]
pub fn encode(header: &serde_json::Value, blobs: &[&[u8]]) -> Vec<u8> {
    let head = header.to_string().into_bytes();
    let mut out =
        Vec::with_capacity(32 + head.len() + blobs.iter().map(|b| b.len() + 8).sum::<usize>());
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&(head.len() as u64).to_le_bytes());
    out.extend_from_slice(&head);
    out.extend_from_slice(&(blobs.len() as u64).to_le_bytes());
    for b in blobs {
        out.extend_from_slice(&(b.len() as u64).to_le_bytes());
        out.extend_from_slice(b);
    }
    let sum = fnv1a(&out);
    out.extend_from_slice(&sum.to_le_bytes());
    out
}

/// Decode bytes read from `path` (used in errors).
pub fn decode(bytes: &[u8], path: &Path) -> Result<(serde_json::Value, Vec<Vec<u8>>)> {
    let err = |msg: String| Error::Checkpoint {
        path: path.to_path_buf(),
        msg,
    };
    if bytes.len() < 8 + 8 + 8 + 8 || &bytes[..8] != MAGIC {
        return Err(err(
            "not a vservo-learn file (bad magic or too short)".into()
        ));
    }
    let (body, tail) = bytes.split_at(bytes.len() - 8);
    let mut sum = [0u8; 8];
    sum.copy_from_slice(tail);
    if fnv1a(body) != u64::from_le_bytes(sum) {
        return Err(err(format!(
            "checksum mismatch: file is corrupt or truncated ({} bytes)",
            bytes.len()
        )));
    }
    let mut cur = Cursor { body, pos: 8 };
    let hl = cur.len().map_err(err)?;
    let header: serde_json::Value = serde_json::from_slice(cur.take(hl).map_err(err)?)
        .map_err(|e| err(format!("header is not valid JSON: {e}")))?;
    let n = cur.len().map_err(err)?;
    let mut blobs = Vec::with_capacity(n.min(16));
    for _ in 0..n {
        let l = cur.len().map_err(err)?;
        blobs.push(cur.take(l).map_err(err)?.to_vec());
    }
    Ok((header, blobs))
}

struct Cursor<'a> {
    body: &'a [u8],
    pos: usize,
}

impl<'a> Cursor<'a> {
    fn take(&mut self, n: usize) -> std::result::Result<&'a [u8], String> {
        let end = self.pos.checked_add(n).ok_or("length overflow")?;
        let s = self
            .body
            .get(self.pos..end)
            .ok_or_else(|| format!("truncated at byte {}", self.pos))?;
        self.pos = end;
        Ok(s)
    }
    fn len(&mut self) -> std::result::Result<usize, String> {
        let mut b = [0u8; 8];
        b.copy_from_slice(self.take(8)?);
        usize::try_from(u64::from_le_bytes(b)).map_err(|_| "length overflow".to_owned())
    }
}

/// Read and decode a file.
pub fn read(path: &Path) -> Result<(serde_json::Value, Vec<Vec<u8>>)> {
    let bytes = std::fs::read(path).map_err(io_err(path))?;
    decode(&bytes, path)
}

/// Encode and write atomically.
pub fn write(path: &Path, header: &serde_json::Value, blobs: &[&[u8]]) -> Result<()> {
    Ok(vservo_io::write_atomic(path, &encode(header, blobs))?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn roundtrip_and_corruption() {
        let h = serde_json::json!({"kind": "x", "n": 3});
        let bytes = encode(&h, &[b"abc", b""]);
        let p = Path::new("mem");
        let (h2, blobs) = decode(&bytes, p).unwrap();
        assert_eq!(h2, h);
        assert_eq!(blobs, vec![b"abc".to_vec(), Vec::new()]);
        let mut bad = bytes.clone();
        bad[20] ^= 1;
        let e = decode(&bad, p).unwrap_err().to_string();
        assert!(e.contains("checksum mismatch"), "{e}");
        let e = decode(&bytes[..bytes.len() - 3], p)
            .unwrap_err()
            .to_string();
        assert!(e.contains("checksum") || e.contains("short"), "{e}");
        let e = decode(b"hello world, this is not it....", p)
            .unwrap_err()
            .to_string();
        assert!(e.contains("bad magic"), "{e}");
    }
}
