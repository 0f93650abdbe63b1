use super::*;

/// A minimal reader of what [`events_from_csv`] writes: checks both CRCs of every record
/// and returns `(step, tag, value)` of the scalar events.
fn read_back(bytes: &[u8]) -> Vec<(i64, String, f32)> {
    fn varint(b: &[u8], i: &mut usize) -> u64 {
        let (mut v, mut shift) = (0u64, 0);
        loop {
            let x = b[*i];
            *i += 1;
            v |= ((x & 0x7f) as u64) << shift;
            if x < 0x80 {
                return v;
            }
            shift += 7;
        }
    }
    /// `(field, payload)` of a message's fields; fixed-width payloads as their bytes.
    fn fields(b: &[u8]) -> Vec<(u64, Vec<u8>)> {
        let mut i = 0;
        let mut out = Vec::new();
        while i < b.len() {
            let key = varint(b, &mut i);
            let payload = match key & 7 {
                0 => varint(b, &mut i).to_le_bytes().to_vec(),
                1 => {
                    i += 8;
                    b[i - 8..i].to_vec()
                }
                5 => {
                    i += 4;
                    b[i - 4..i].to_vec()
                }
                2 => {
                    let n = varint(b, &mut i) as usize;
                    i += n;
                    b[i - n..i].to_vec()
                }
                w => panic!("wire type {w}"),
            };
            out.push((key >> 3, payload));
        }
        out
    }
    let mut i = 0;
    let mut out = Vec::new();
    while i < bytes.len() {
        let len_bytes = &bytes[i..i + 8];
        let n = u64::from_le_bytes(len_bytes.try_into().unwrap()) as usize;
        let crc = u32::from_le_bytes(bytes[i + 8..i + 12].try_into().unwrap());
        assert_eq!(crc, masked_crc32c(len_bytes));
        let data = &bytes[i + 12..i + 12 + n];
        let crc = u32::from_le_bytes(bytes[i + 12 + n..i + 16 + n].try_into().unwrap());
        assert_eq!(crc, masked_crc32c(data));
        i += 16 + n;
        let ev = fields(data);
        let Some((_, summary)) = ev.iter().find(|f| f.0 == 5) else { continue };
        let step = ev
            .iter()
            .find(|f| f.0 == 2)
            .map(|f| i64::from_le_bytes(f.1[..8].try_into().unwrap()))
            .unwrap_or(0);
        for (_, value) in fields(summary) {
            let v = fields(&value);
            let tag = String::from_utf8(v[0].1.clone()).unwrap();
            let x = f32::from_le_bytes(v[1].1[..4].try_into().unwrap());
            out.push((step, tag, x));
        }
    }
    out
}

#[test]
fn crc32c_matches_the_standard_check_values() {
    // RFC 3720 B.4 and the usual "123456789" check value of CRC-32C.
    assert_eq!(crc32c(b"123456789"), 0xE306_9283);
    assert_eq!(crc32c(&[0u8; 32]), 0x8A91_36AA);
    assert_eq!(crc32c(&[0xffu8; 32]), 0x62A8_AB43);
    assert_eq!(crc32c(b""), 0);
}

#[test]
fn every_finite_cell_becomes_one_scalar_at_its_epoch() {
    let csv = "epoch,updates,time/epoch_secs,eval/return_mean\n0,10,1.5,NaN\n1,20,2.5,312.25\n";
    let got = read_back(&events_from_csv(csv));
    let want = [
        (0, "updates", 10.0),
        (0, "time/epoch_secs", 1.5),
        (1, "updates", 20.0),
        (1, "time/epoch_secs", 2.5),
        (1, "eval/return_mean", 312.25),
    ];
    assert_eq!(got.len(), want.len());
    for ((s, t, v), (ws, wt, wv)) in got.iter().zip(want) {
        assert_eq!((*s, t.as_str(), *v), (ws, wt, wv));
    }
}

#[test]
fn a_header_only_csv_writes_the_version_record_alone() {
    let b = events_from_csv("epoch,updates\n");
    assert_eq!(read_back(&b).len(), 0);
    assert_eq!(b.len(), 16 + version_event().len());
}
