//! Row-major buffer helpers the agents share: concatenating, splitting, gathering and
//! scattering rows of `f32` matrices (`[n, w]` stored as `n·w` consecutive values).

/// `out[n, da + db]` = `[a[n, da] | b[n, db]]`, row by row.
pub fn concat_rows(a: &[f32], da: usize, b: &[f32], db: usize, n: usize, out: &mut [f32]) {
    concat_parts(&[(a, da), (b, db)], n, out);
}

/// `out[n, Σ widths]` = the row-wise concatenation of `parts` (`(buffer[n, width], width)`).
pub fn concat_parts(parts: &[(&[f32], usize)], n: usize, out: &mut [f32]) {
    let w: usize = parts.iter().map(|p| p.1).sum();
    for r in 0..n {
        let mut o = r * w;
        for &(buf, d) in parts {
            out[o..o + d].copy_from_slice(&buf[r * d..(r + 1) * d]);
            o += d;
        }
    }
}

/// Splits `src[n, 2w]` into its left halves `left[n, w]` and right halves `right[n, w]` (e.g. a
/// Gaussian head's output into mean and raw log-std).
pub fn split_halves(src: &[f32], w: usize, n: usize, left: &mut [f32], right: &mut [f32]) {
    for r in 0..n {
        left[r * w..(r + 1) * w].copy_from_slice(&src[r * 2 * w..r * 2 * w + w]);
        right[r * w..(r + 1) * w].copy_from_slice(&src[r * 2 * w + w..(r + 1) * 2 * w]);
    }
}

/// `out[i] = src[idx[i]]` for rows of width `w`.
pub fn gather_rows(src: &[f32], idx: &[usize], w: usize, out: &mut [f32]) {
    for (i, &o) in idx.iter().enumerate() {
        out[i * w..(i + 1) * w].copy_from_slice(&src[o * w..(o + 1) * w]);
    }
}

/// `out[idx[i]] = src[i]` for rows of width `w`; the other rows of `out` are left as they are.
pub fn put_rows(src: &[f32], idx: &[usize], w: usize, out: &mut [f32]) {
    for (i, &o) in idx.iter().enumerate() {
        out[o * w..(o + 1) * w].copy_from_slice(&src[i * w..(i + 1) * w]);
    }
}

/// `out` all zeros except `out[idx[i]] = src[i]`, rows of width `w` (the inverse of
/// [`gather_rows`] on the gathered rows).
pub fn scatter_rows(src: &[f32], idx: &[usize], w: usize, out: &mut [f32]) {
    out.fill(0.0);
    put_rows(src, idx, w, out);
}

#[cfg(test)]
mod tests;
