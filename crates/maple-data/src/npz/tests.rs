use super::*;

#[test]
fn header_parsing() {
    let dict = b"{'descr': '<f4', 'fortran_order': False, 'shape': (12, 3), }";
    let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
    bytes.extend_from_slice(&(dict.len() as u16).to_le_bytes());
    bytes.extend_from_slice(dict);
    let h = parse_header(&bytes).expect("parses");
    assert_eq!(h.kind, Ok(Kind::F32));
    assert_eq!(h.shape, vec![12, 3]);
    let dict = b"{'descr': '|b1', 'fortran_order': False, 'shape': (5,), }";
    let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
    bytes.extend_from_slice(&(dict.len() as u16).to_le_bytes());
    bytes.extend_from_slice(dict);
    let h = parse_header(&bytes).expect("parses");
    assert_eq!((h.kind, h.shape), (Ok(Kind::Bool), vec![5]));
    assert!(parse_header(b"garbage!!!!!").is_err());
}
