//! The bytes of an event file: a hand-encoded `Event` protobuf (the two messages
//! TensorBoard needs) framed as a TFRecord with masked CRC-32C checksums.

/// What an event carries.
pub enum EventBody<'a> {
    /// The first event of a file: its format version.
    FileVersion(&'a str),
    /// Scalar summaries, tag and value.
    Scalars(&'a [(String, f64)]),
}

/// `Event { wall_time = 1 (double), step = 2 (int64), file_version = 3 | summary = 5 }`,
/// `Summary { value = 1 (repeated) }`, `Summary.Value { tag = 1, simple_value = 2 (float) }`.
pub fn encode_event(wall_time: f64, step: i64, body: EventBody<'_>) -> Vec<u8> {
    let mut ev = Vec::with_capacity(64);
    key(&mut ev, 1, 1);
    ev.extend_from_slice(&wall_time.to_le_bytes());
    key(&mut ev, 2, 0);
    varint(&mut ev, step as u64);
    match body {
        EventBody::FileVersion(v) => bytes_field(&mut ev, 3, v.as_bytes()),
        EventBody::Scalars(values) => {
            let mut summary = Vec::new();
            for (tag, x) in values {
                let mut val = Vec::with_capacity(tag.len() + 8);
                bytes_field(&mut val, 1, tag.as_bytes());
                key(&mut val, 2, 5);
                val.extend_from_slice(&(*x as f32).to_le_bytes());
                bytes_field(&mut summary, 1, &val);
            }
            bytes_field(&mut ev, 5, &summary);
        }
    }
    ev
}

fn key(out: &mut Vec<u8>, field: u32, wire: u32) {
    varint(out, u64::from((field << 3) | wire));
}

fn varint(out: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        out.push((v as u8) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

fn bytes_field(out: &mut Vec<u8>, field: u32, data: &[u8]) {
    key(out, field, 2);
    varint(out, data.len() as u64);
    out.extend_from_slice(data);
}

/// TFRecord: `u64 length, u32 masked_crc(length), data, u32 masked_crc(data)`, little-endian.
pub fn tfrecord(data: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(data.len() + 16);
    let len = (data.len() as u64).to_le_bytes();
    out.extend_from_slice(&len);
    out.extend_from_slice(&masked_crc(&len).to_le_bytes());
    out.extend_from_slice(data);
    out.extend_from_slice(&masked_crc(data).to_le_bytes());
    out
}

/// The CRC-32C (Castagnoli) of `data`, masked as TFRecord wants it.
pub fn masked_crc(data: &[u8]) -> u32 {
    crc32c::crc32c(data)
        .rotate_right(15)
        .wrapping_add(0xa282_ead8)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc32c_matches_the_standard_check_value() {
        assert_eq!(crc32c::crc32c(b"123456789"), 0xe306_9283);
        // The mask TensorFlow applies (tensorflow/core/lib/hash/crc32c.h).
        assert_eq!(masked_crc(b""), 0xa282_ead8);
    }

    #[test]
    fn varints_and_records_are_framed() {
        let mut v = Vec::new();
        varint(&mut v, 300);
        assert_eq!(v, [0xac, 0x02]);
        let r = tfrecord(b"abc");
        assert_eq!(r.len(), 8 + 4 + 3 + 4);
        assert_eq!(&r[..8], &3u64.to_le_bytes());
        assert_eq!(&r[12..15], b"abc");
        assert_eq!(&r[15..], &masked_crc(b"abc").to_le_bytes());
    }
}
