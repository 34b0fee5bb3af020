//! Layout conversions from ONNX (NCHW activations, OIHW weights, CHW flatten) to the IR's
//! (HWC activations, OHWI weights, HWC flatten).

/// OIHW → OHWI (`[Cout][Kh][Kw][Cin]`).
pub fn oihw_to_ohwi<T: Copy>(w: &[T], [o, i, kh, kw]: [usize; 4]) -> Vec<T> {
    let mut out = Vec::with_capacity(w.len());
    for co in 0..o {
        for y in 0..kh {
            for x in 0..kw {
                for ci in 0..i {
                    out.push(w[((co * i + ci) * kh + y) * kw + x]);
                }
            }
        }
    }
    out
}

/// Reorders the columns of a `[Out][C·H·W]` linear weight that reads a CHW-flattened input so
/// that it reads the HWC-flattened input instead.
pub fn chw_columns_to_hwc<T: Copy>(w: &[T], outs: usize, [c, h, wd]: [usize; 3]) -> Vec<T> {
    let n = c * h * wd;
    let mut out = Vec::with_capacity(w.len());
    for o in 0..outs {
        for y in 0..h {
            for x in 0..wd {
                for ch in 0..c {
                    out.push(w[o * n + (ch * h + y) * wd + x]);
                }
            }
        }
    }
    out
}

/// `[In][Out]` (MatMul's right-hand side) → `[Out][In]`.
pub fn transpose<T: Copy>(w: &[T], rows: usize, cols: usize) -> Vec<T> {
    let mut out = Vec::with_capacity(w.len());
    for c in 0..cols {
        for r in 0..rows {
            out.push(w[r * cols + c]);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flatten_permutation_maps_chw_index_to_hwc_index() {
        // One output, C=2, H=1, W=3: CHW column k holds value k.
        let w: Vec<usize> = (0..6).collect();
        // HWC order visits (w0,c0),(w0,c1),(w1,c0)… = CHW indices 0,3,1,4,2,5.
        assert_eq!(chw_columns_to_hwc(&w, 1, [2, 1, 3]), vec![0, 3, 1, 4, 2, 5]);
    }

    #[test]
    fn oihw_to_ohwi_puts_input_channel_last() {
        let w: Vec<usize> = (0..8).collect(); // O=1, I=2, 2x2
        assert_eq!(oihw_to_ohwi(&w, [1, 2, 2, 2]), vec![0, 4, 1, 5, 2, 6, 3, 7]);
    }
}
