use super::*;

#[test]
fn encodings_match_the_protobuf_specification() {
    let mut m = Proto::new();
    m.string(2, "testing");
    assert_eq!(m.as_bytes(), [0x12, 0x07, b't', b'e', b's', b't', b'i', b'n', b'g']);
    let mut m = Proto::new();
    m.int(1, -1);
    assert_eq!(m.as_bytes(), [0x08, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0x01]);
    let mut m = Proto::new();
    m.packed_ints(4, &[3, 270, 86942]);
    assert_eq!(m.as_bytes(), [0x22, 0x06, 0x03, 0x8e, 0x02, 0x9e, 0xa7, 0x05]);
    let mut m = Proto::new();
    m.float(2, 1.0);
    m.double(1, 0.5);
    assert_eq!(m.as_bytes(), [0x15, 0, 0, 0x80, 0x3f, 0x09, 0, 0, 0, 0, 0, 0, 0xe0, 0x3f]);
}
