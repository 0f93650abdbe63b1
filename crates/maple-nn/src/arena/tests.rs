use super::*;

#[test]
fn alloc_views_and_split() {
    let mut a = ParamArena::new();
    let w = a.alloc("w", &[2, 3]);
    let b = a.alloc("b", &[3]);
    assert_eq!(a.len(), 9);
    a.view_mut(w).fill(1.0);
    a.view_mut(b).fill(2.0);
    assert_eq!(a.data, [1., 1., 1., 1., 1., 1., 2., 2., 2.]);
    let (gw, gb) = two_mut(&mut a.grad, w, b);
    gw[0] = 5.0;
    gb[2] = 7.0;
    assert_eq!(a.grad[0], 5.0);
    assert_eq!(a.grad[8], 7.0);
    assert_eq!(a.entry("b").unwrap().shape, vec![3]);
}

#[test]
fn copy_checks_layout() {
    let mut a = ParamArena::new();
    a.alloc("w", &[2]);
    let mut b = ParamArena::new();
    b.alloc("v", &[2]);
    assert!(a.copy_values_from(&b).is_err());
    let mut c = a.clone();
    c.data[1] = 3.0;
    a.copy_values_from(&c).unwrap();
    assert_eq!(a.data[1], 3.0);
}
