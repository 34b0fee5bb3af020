//! Tile kernels on L1 bytes, with the same integer semantics as the golden interpreter:
//! they read the dense tile buffers the plan's transfers filled and write the output tile.

use frontnet_ir::plan::{ConvKernel, Kernel, KernelCall, PoolWindow};

/// A tile kernel's failure, to be reported with layer and tile.
pub type KResult<T> = std::result::Result<T, String>;

/// Reads `n` little-endian signed integers of `width` bytes.
fn read_ints(mem: &[u8], at: u32, n: u32, width: u32) -> KResult<Vec<i64>> {
    if !matches!(width, 1 | 4 | 8) {
        return Err(format!("integers of {width} bytes"));
    }
    let start = at as usize;
    let end = start + n as usize * width as usize;
    let bytes = mem.get(start..end).ok_or_else(|| format!("read L1[{start}..{end}) is out of bounds"))?;
    Ok(bytes
        .chunks_exact(width as usize)
        .map(|c| match width {
            1 => c[0] as i8 as i64,
            4 => i32::from_le_bytes([c[0], c[1], c[2], c[3]]) as i64,
            _ => i64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]),
        })
        .collect())
}

fn read_u8(mem: &[u8], at: u32, n: u32) -> KResult<&[u8]> {
    let end = at as usize + n as usize;
    mem.get(at as usize..end).ok_or_else(|| format!("read L1[{at}..{end}) is out of bounds"))
}

fn write_out(mem: &mut [u8], at: u32, values: &[i64], elem: u32) -> KResult<()> {
    let end = at as usize + values.len() * elem as usize;
    let dst = mem.get_mut(at as usize..end).ok_or_else(|| format!("write L1[{at}..{end}) is out of bounds"))?;
    for (i, &v) in values.iter().enumerate() {
        match elem {
            1 => dst[i] = v as u8,
            _ => dst[i * 4..i * 4 + 4].copy_from_slice(&(v as i32).to_le_bytes()),
        }
    }
    Ok(())
}

/// A padded HWC tile: reads outside the stored region are padding (`None`).
struct PaddedTile<'a> {
    data: &'a [u8],
    h: u32,
    w: u32,
    c: u32,
    pads: [u32; 4],
    signed: bool,
}

impl PaddedTile<'_> {
    /// Value at padded coordinates (row, col), channel `ch`.
    fn get(&self, row: i64, col: i64, ch: u32) -> Option<i64> {
        let (r, c) = (row - self.pads[0] as i64, col - self.pads[1] as i64);
        if r < 0 || c < 0 || r >= self.h as i64 || c >= self.w as i64 {
            return None;
        }
        let b = self.data[((r as u32 * self.w + c as u32) * self.c + ch) as usize];
        Some(if self.signed { b as i8 as i64 } else { b as i64 })
    }
}

/// The call's (first) input tile with its padding.
fn input_tile<'a>(l1: &'a [u8], call: &KernelCall) -> KResult<PaddedTile<'a>> {
    let inp = &call.input;
    Ok(PaddedTile {
        data: read_u8(l1, call.in_addr[0], inp.bytes())?,
        h: inp.h,
        w: inp.w,
        c: inp.c,
        pads: call.pads,
        signed: false,
    })
}

fn conv_tile(
    l1: &[u8],
    call: &KernelCall,
    a: &ConvKernel,
    param_bytes: u32,
    narrow: bool,
) -> KResult<(Vec<i64>, [u32; 2])> {
    let x = input_tile(l1, call)?;
    let [kh, kw] = a.kernel;
    let [sh, sw] = a.stride.map(i64::from);
    let [dh, dw] = a.dilation.map(i64::from);
    let k = Kernel::Conv(a.clone());
    let (ho, wo) = (k.conv_extent(0, x.h, x.pads[0] + x.pads[2]), k.conv_extent(1, x.w, x.pads[1] + x.pads[3]));
    let (tc, cin_g, cout_g, req) = (call.out.c, a.cin_per_group, a.cout_per_group, &a.requant);
    let weights = read_ints(l1, call.weights_addr.ok_or("conv without weights")?, tc * kh * kw * cin_g, 1)?;
    let kappa = read_ints(l1, call.kappa_addr.ok_or("conv without kappa")?, tc, param_bytes)?;
    let lambda = read_ints(l1, call.lambda_addr.ok_or("conv without lambda")?, tc, param_bytes)?;
    // Depthwise tiles carry only their own channels; other grouped convs carry all of them.
    let depthwise = a.depthwise;
    let mut out = Vec::with_capacity((ho * wo * tc) as usize);
    for oy in 0..ho as i64 {
        for ox in 0..wo as i64 {
            for co in 0..tc {
                let global_co = call.out.c0 + co;
                // Local input channel of this output channel's group.
                let ci_base = if depthwise { co } else { (global_co / cout_g) * cin_g };
                let mut acc: i128 = 0;
                for ky in 0..kh as i64 {
                    for kx in 0..kw as i64 {
                        for ci in 0..cin_g {
                            if let Some(v) = x.get(oy * sh + ky * dh, ox * sw + kx * dw, ci_base + ci) {
                                let w = weights[(((co * kh + ky as u32) * kw + kx as u32) * cin_g + ci) as usize];
                                acc += v as i128 * w as i128;
                            }
                        }
                    }
                }
                let v = kappa[co as usize] as i128 * acc + lambda[co as usize] as i128;
                // The kernels requantize such a layer in 32 bits: the plan's claim is checked here.
                if narrow && i32::try_from(v).is_err() {
                    return Err(format!(
                        "the plan requantizes in 32 bits, but kappa*acc+lambda = {v} at output ({oy}, {ox}, {})",
                        call.out.c0 + co
                    ));
                }
                out.push(req.apply(v));
            }
        }
    }
    Ok((out, [ho, wo]))
}

/// Pooling over an HWC buffer of `[h, w, c]` (padding `pads`), window `p`.
fn pool_values(x: &PaddedTile, p: &PoolWindow, oh: u32, ow: u32, reduce: impl Fn(&[i64], u32) -> i64) -> Vec<i64> {
    let mut out = Vec::with_capacity((oh * ow * x.c) as usize);
    let mut win = Vec::new();
    for oy in 0..oh as i64 {
        for ox in 0..ow as i64 {
            for ch in 0..x.c {
                win.clear();
                for ky in 0..p.kernel[0] as i64 {
                    for kx in 0..p.kernel[1] as i64 {
                        if let Some(v) = x.get(oy * p.stride[0] as i64 + ky, ox * p.stride[1] as i64 + kx, ch) {
                            win.push(v);
                        }
                    }
                }
                out.push(reduce(&win, p.kernel[0] * p.kernel[1]));
            }
        }
    }
    out
}

/// Runs one kernel call of a layer running `kernel`; writes its output tile into `l1`.
pub fn run_kernel(
    kernel: &Kernel,
    param_bytes: u32,
    narrow: bool,
    out_elem: u32,
    l1: &mut [u8],
    call: &KernelCall,
) -> KResult<()> {
    let out = call.out;
    let values = match kernel {
        Kernel::Conv(a) => {
            let (conv_out, [ho, wo]) = conv_tile(l1, call, a, param_bytes, narrow)?;
            match &a.pool {
                None => conv_out,
                Some(pa) => {
                    // The conv tile lands in the scratch buffer, the pool reads it there.
                    let scratch = call.scratch_addr.ok_or("fused pool without scratch")?;
                    write_out(l1, scratch, &conv_out, 1)?;
                    let data = read_u8(l1, scratch, ho * wo * out.c)?;
                    let x = PaddedTile { data, h: ho, w: wo, c: out.c, pads: [0; 4], signed: false };
                    pool_values(&x, pa, out.h, out.w, |win, _| win.iter().copied().max().unwrap_or(0))
                }
            }
        }
        Kernel::MaxPool(p) => {
            let x = input_tile(l1, call)?;
            pool_values(&x, p, out.h, out.w, |win, _| win.iter().copied().max().unwrap_or(0))
        }
        Kernel::AvgPool(a) => {
            let x = input_tile(l1, call)?;
            pool_values(&x, &a.window, out.h, out.w, |win, full| {
                let count = if a.count_include_pad { full } else { win.len() as u32 }.max(1) as i128;
                let sum: i128 = win.iter().map(|&v| v as i128).sum();
                a.requant.apply((sum * a.mul as i128).div_euclid(count) + a.add as i128)
            })
        }
        Kernel::Add(k) => {
            let a = read_u8(l1, call.in_addr[0], out.bytes())?.to_vec();
            let b = read_u8(l1, call.in_addr.get(1).copied().ok_or("an add with one input")?, out.bytes())?;
            a.iter().zip(b).map(|(&x, &y)| k.apply(x, y)).collect()
        }
        Kernel::Requant(r) => {
            let x = read_u8(l1, call.in_addr[0], out.bytes())?;
            x.iter().map(|&v| r.requant.apply(v as i128 * r.mul as i128 + r.add as i128)).collect()
        }
        Kernel::Linear(k) => {
            let n_in = call.input.c;
            let x = read_u8(l1, call.in_addr[0], n_in)?.to_vec();
            let w = read_ints(l1, call.weights_addr.ok_or("linear without weights")?, out.c * n_in, 1)?;
            let bias = match call.lambda_addr {
                Some(at) => read_ints(l1, at, out.c, param_bytes)?,
                None => vec![0; out.c as usize],
            };
            let mut vals = Vec::with_capacity(out.c as usize);
            for o in 0..out.c as usize {
                let dot: i128 = w[o * n_in as usize..(o + 1) * n_in as usize]
                    .iter()
                    .zip(&x)
                    .map(|(&a, &b)| a as i128 * b as i128)
                    .sum();
                let acc = dot + bias[o] as i128;
                let acc = i32::try_from(acc).map_err(|_| format!("accumulator {acc} overflows int32"))?;
                let v = match &k.fused {
                    Some(f) => f.requant.apply(acc as i128 * f.mul as i128 + f.add as i128),
                    None => acc as i64,
                };
                vals.push(v);
            }
            vals
        }
    };
    let expected = (out.h * out.w * out.c) as usize;
    if values.len() != expected {
        return Err(format!("computed {} values for a {}x{}x{} tile", values.len(), out.h, out.w, out.c));
    }
    write_out(l1, call.out_addr, &values, out_elem)
}
