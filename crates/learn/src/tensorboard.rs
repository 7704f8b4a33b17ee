//! TensorBoard event files (`train --tensorboard DIR`, `pretrain --tensorboard DIR`),
//! written from the format rather than through TensorFlow: a file of TFRecords
//! (`u64` length, masked CRC-32C of the length, the bytes, masked CRC-32C of the bytes),
//! each an `Event` protobuf: first `file_version = "brain.Event:2"`, then per logged
//! point `wall_time`, `step` and a `Summary` of scalar values (`tag`, `simple_value`).
//!
//! An event file is a log that TensorBoard reads while it grows, so records are
//! appended and flushed as they come (the one file gtpcl writes in place); a record cut
//! short by a crash is skipped by readers.

use crate::error::{LearnError, Result};
use std::io::Write;
use std::path::{Path, PathBuf};

/// CRC-32C (Castagnoli), bitwise over the reflected polynomial 0x82F63B78.
pub fn crc32c(bytes: &[u8]) -> u32 {
    let mut crc = !0u32;
    for &b in bytes {
        crc ^= b as u32;
        for _ in 0..8 {
            crc = if crc & 1 != 0 { (crc >> 1) ^ 0x82F6_3B78 } else { crc >> 1 };
        }
    }
    !crc
}

/// The TFRecord checksum: CRC-32C rotated right by 15 bits plus a constant.
pub fn masked_crc(bytes: &[u8]) -> u32 {
    let c = crc32c(bytes);
    c.rotate_right(15).wrapping_add(0xa282_ead8)
}

fn varint(mut v: u64, out: &mut Vec<u8>) {
    while v >= 0x80 {
        out.push((v as u8 & 0x7f) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

fn bytes_field(field: u32, b: &[u8], out: &mut Vec<u8>) {
    varint(((field << 3) | 2) as u64, out);
    varint(b.len() as u64, out);
    out.extend_from_slice(b);
}

/// An `Event` with `wall_time`, `step` and either the file version or scalars.
fn event(wall_time: f64, step: i64, version: Option<&str>, scalars: &[(&str, f32)]) -> Vec<u8> {
    let mut e = Vec::new();
    e.push(0x09); // field 1, 64-bit: wall_time
    e.extend_from_slice(&wall_time.to_le_bytes());
    e.push(0x10); // field 2, varint: step
    varint(step as u64, &mut e);
    if let Some(v) = version {
        bytes_field(3, v.as_bytes(), &mut e);
    }
    if !scalars.is_empty() {
        let mut summary = Vec::new();
        for (tag, value) in scalars {
            let mut v = Vec::new();
            bytes_field(1, tag.as_bytes(), &mut v);
            v.push(0x15); // field 2, 32-bit: simple_value
            v.extend_from_slice(&value.to_le_bytes());
            bytes_field(1, &v, &mut summary);
        }
        bytes_field(5, &summary, &mut e);
    }
    e
}

fn record(data: &[u8]) -> Vec<u8> {
    let len = (data.len() as u64).to_le_bytes();
    let mut r = Vec::with_capacity(data.len() + 16);
    r.extend_from_slice(&len);
    r.extend_from_slice(&masked_crc(&len).to_le_bytes());
    r.extend_from_slice(data);
    r.extend_from_slice(&masked_crc(data).to_le_bytes());
    r
}

fn now() -> f64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0.0, |d| d.as_secs_f64())
}

/// Appends scalar events to `events.out.tfevents.<seconds>.gtpcl` in a folder.
pub struct EventWriter {
    path: PathBuf,
    file: std::fs::File,
}

impl EventWriter {
    /// Creates `dir` if needed and a new event file in it.
    pub fn create(dir: &Path) -> Result<EventWriter> {
        std::fs::create_dir_all(dir).map_err(|e| LearnError::io(dir, e))?;
        let t = now();
        let path = dir.join(format!("events.out.tfevents.{}.gtpcl.{}", t as u64, std::process::id()));
        let file = std::fs::File::create(&path).map_err(|e| LearnError::io(&path, e))?;
        let mut w = EventWriter { path, file };
        w.write(&record(&event(t, 0, Some("brain.Event:2"), &[])))?;
        Ok(w)
    }

    /// The event file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn write(&mut self, bytes: &[u8]) -> Result<()> {
        self.file.write_all(bytes).and_then(|_| self.file.flush()).map_err(|e| LearnError::io(&self.path, e))
    }

    /// Logs `scalars` (tag, value) at `step`; non-finite values are left out.
    pub fn scalars(&mut self, step: u64, scalars: &[(&str, f64)]) -> Result<()> {
        let v: Vec<(&str, f32)> =
            scalars.iter().filter(|(_, x)| x.is_finite()).map(|(t, x)| (*t, *x as f32)).collect();
        if v.is_empty() {
            return Ok(());
        }
        self.write(&record(&event(now(), step as i64, None, &v)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc32c_matches_the_standard_check_values() {
        // The CRC catalogue's check value for CRC-32C, and RFC 3720's 32 zero bytes.
        assert_eq!(crc32c(b"123456789"), 0xE306_9283);
        assert_eq!(crc32c(&[0u8; 32]), 0x8A91_36AA);
        assert_eq!(crc32c(&[0xffu8; 32]), 0x62A8_AB43);
    }

    /// Reads the records back, checking both checksums of each.
    fn records(bytes: &[u8]) -> Vec<Vec<u8>> {
        let mut out = Vec::new();
        let mut i = 0;
        while i < bytes.len() {
            let len_bytes = &bytes[i..i + 8];
            let len = u64::from_le_bytes(len_bytes.try_into().unwrap()) as usize;
            assert_eq!(u32::from_le_bytes(bytes[i + 8..i + 12].try_into().unwrap()), masked_crc(len_bytes));
            let data = &bytes[i + 12..i + 12 + len];
            assert_eq!(
                u32::from_le_bytes(bytes[i + 12 + len..i + 16 + len].try_into().unwrap()),
                masked_crc(data)
            );
            out.push(data.to_vec());
            i += 16 + len;
        }
        out
    }

    #[test]
    fn an_event_file_holds_the_version_then_the_scalars() {
        let t = tempfile::tempdir().unwrap();
        let mut w = EventWriter::create(&t.path().join("tb")).unwrap();
        w.scalars(7, &[("train/loss", 0.5), ("val/top1", f64::NAN)]).unwrap();
        w.scalars(8, &[("val/top1", f64::NAN)]).unwrap(); // nothing finite: no record
        let r = records(&std::fs::read(w.path()).unwrap());
        assert_eq!(r.len(), 2);
        assert!(r[0].windows(13).any(|x| x == b"brain.Event:2"));
        // wall_time, step 7, then summary → value → tag "train/loss", simple_value 0.5.
        let e = &r[1];
        assert_eq!((e[0], e[9], e[10]), (0x09, 0x10, 7));
        let mut value = vec![0x0a, 10];
        value.extend_from_slice(b"train/loss");
        value.push(0x15);
        value.extend_from_slice(&0.5f32.to_le_bytes());
        let mut summary = vec![0x0a, value.len() as u8];
        summary.extend_from_slice(&value);
        let mut want = vec![0x2a, summary.len() as u8];
        want.extend_from_slice(&summary);
        assert_eq!(&e[11..], &want[..]);
    }
}
