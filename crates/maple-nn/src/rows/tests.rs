use super::*;

#[test]
fn rows_round_trip() {
    let a = [1.0, 2.0, 3.0, 4.0]; // [2, 2]
    let b = [9.0, 8.0]; // [2, 1]
    let mut ab = [0.0; 6];
    concat_rows(&a, 2, &b, 1, 2, &mut ab);
    assert_eq!(ab, [1.0, 2.0, 9.0, 3.0, 4.0, 8.0]);
    let (mut l, mut r) = ([0.0; 2], [0.0; 2]);
    split_halves(&a, 1, 2, &mut l, &mut r);
    assert_eq!((l, r), ([1.0, 3.0], [2.0, 4.0]));
    let src = [1.0, 1.0, 2.0, 2.0, 3.0, 3.0]; // [3, 2]
    let mut g = [0.0; 4];
    gather_rows(&src, &[2, 0], 2, &mut g);
    assert_eq!(g, [3.0, 3.0, 1.0, 1.0]);
    let mut s = [7.0; 6];
    scatter_rows(&g, &[2, 0], 2, &mut s);
    assert_eq!(s, [1.0, 1.0, 0.0, 0.0, 3.0, 3.0]);
}
