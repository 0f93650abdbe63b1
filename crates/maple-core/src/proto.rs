//! A protobuf wire-format **writer** for the few messages the project emits by hand
//! (TensorBoard events, ONNX models): varints, fixed-width numbers and length-delimited
//! fields, each behind its field number. Nothing reads protobuf here; messages nest by writing
//! the inner one into its own [`Proto`] and passing its bytes to [`Proto::message`].
//!
//! ```
//! use maple_core::proto::Proto;
//! let mut m = Proto::new();
//! m.int(1, 150);
//! assert_eq!(m.into_bytes(), [0x08, 0x96, 0x01]); // the protobuf guide's example
//! ```

/// A message being written, field by field, in the order the calls make.
#[derive(Clone, Debug, Default)]
pub struct Proto(Vec<u8>);

impl Proto {
    /// An empty message.
    pub fn new() -> Self {
        Proto(Vec::new())
    }

    /// The encoded bytes.
    pub fn into_bytes(self) -> Vec<u8> {
        self.0
    }

    /// The encoded bytes so far.
    pub fn as_bytes(&self) -> &[u8] {
        &self.0
    }

    fn varint(&mut self, mut v: u64) {
        while v >= 0x80 {
            self.0.push((v as u8) | 0x80);
            v >>= 7;
        }
        self.0.push(v as u8);
    }

    fn key(&mut self, field: u32, wire: u8) {
        self.varint((u64::from(field) << 3) | u64::from(wire));
    }

    /// A `double` field (wire type 1).
    pub fn double(&mut self, field: u32, v: f64) {
        self.key(field, 1);
        self.0.extend_from_slice(&v.to_le_bytes());
    }

    /// A `float` field (wire type 5).
    pub fn float(&mut self, field: u32, v: f32) {
        self.key(field, 5);
        self.0.extend_from_slice(&v.to_le_bytes());
    }

    /// An `int64`/`int32`/enum field (varint; negative values take ten bytes, as protobuf's
    /// two's-complement encoding does).
    pub fn int(&mut self, field: u32, v: i64) {
        self.key(field, 0);
        self.varint(v as u64);
    }

    /// A `bytes` or `string` field.
    pub fn bytes(&mut self, field: u32, v: &[u8]) {
        self.key(field, 2);
        self.varint(v.len() as u64);
        self.0.extend_from_slice(v);
    }

    /// A `string` field.
    pub fn string(&mut self, field: u32, v: &str) {
        self.bytes(field, v.as_bytes());
    }

    /// An embedded message field.
    pub fn message(&mut self, field: u32, m: &Proto) {
        self.bytes(field, &m.0);
    }

    /// A packed `repeated int64` field.
    pub fn packed_ints(&mut self, field: u32, v: &[i64]) {
        let mut inner = Proto::new();
        for &x in v {
            inner.varint(x as u64);
        }
        self.bytes(field, &inner.0);
    }
}

#[cfg(test)]
mod tests;
