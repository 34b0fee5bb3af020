//! A plan in a few lines of text: each layer's kernel, tiling, requantization, work split,
//! buffers and transfers, then the memory map. What the filetests compare, so that a change in
//! tiling or cost shows up as a reviewed diff.

use std::fmt::Write;

use frontnet_ir::plan::{DeployPlan, Engine, Kernel, Level, Step, WorkSplit};

fn kernel(k: &Kernel) -> String {
    match k {
        Kernel::Conv(c) => {
            let mut s = format!(
                "conv {}x{}/{} d{} groups {}{}{}",
                c.kernel[0],
                c.kernel[1],
                c.stride[0],
                c.dilation[0],
                c.groups,
                if c.depthwise { " depthwise" } else { "" },
                if c.im2col { " im2col" } else { " direct" }
            );
            if let Some(p) = &c.pool {
                let _ = write!(s, " +maxpool {}x{}/{}", p.kernel[0], p.kernel[1], p.stride[0]);
            }
            s
        }
        Kernel::MaxPool(p) => format!("maxpool {}x{}/{}", p.kernel[0], p.kernel[1], p.stride[0]),
        Kernel::AvgPool(a) => format!("avgpool {}x{}/{}", a.window.kernel[0], a.window.kernel[1], a.window.stride[0]),
        Kernel::Add(_) => "add".into(),
        Kernel::Requant(_) => "requant".into(),
        Kernel::Linear(l) => format!("linear {}{}", l.inputs, if l.fused.is_some() { " +requant" } else { "" }),
    }
}

fn level(l: Level) -> &'static str {
    match l {
        Level::L1 => "L1",
        Level::L2 => "L2",
        Level::L3 => "L3",
    }
}

pub fn render_plan_summary(plan: &DeployPlan) -> String {
    let mut out = String::new();
    let b = plan.budgets;
    let _ = writeln!(
        out,
        "plan {} policy {}: L1 {}/{} B, L2 {}/{} B (+{} code), L3 {} B",
        plan.model,
        plan.policy.name(),
        plan.used[0],
        b.l1,
        plan.used[1],
        b.l2,
        b.code_reserve,
        plan.used[2]
    );
    for (i, lp) in plan.layers.iter().enumerate() {
        let (mut dma, mut udma, mut kernels, mut channel_split, mut grid_split) = (0u64, 0u64, 0, 0, 0);
        for s in &lp.steps {
            match s {
                Step::Start(t) if t.engine == Engine::ClusterDma => dma += t.copy.bytes(),
                Step::Start(t) => udma += t.copy.bytes(),
                Step::Kernel(k) => {
                    kernels += 1;
                    channel_split += usize::from(k.split == WorkSplit::Channels);
                    grid_split += usize::from(k.split == WorkSplit::Grid);
                }
                Step::Wait(_) => {}
            }
        }
        let _ = writeln!(
            out,
            "{i} {} [{}] {:?}x{:?}: {}; tile {}x{}x{} x{} on {} cores, {} slots, {:?}, L1 {} B; {} calls ({} by channels, {} on a grid), DMA {} B, uDMA {} B, weights {} B in {}",
            lp.name,
            lp.op,
            lp.in_shape,
            lp.out_shape,
            kernel(&lp.kernel),
            lp.tile.h,
            lp.tile.w,
            lp.tile.c,
            lp.tiles,
            lp.cores,
            lp.buffering,
            lp.requant,
            lp.l1_bytes,
            kernels,
            channel_split,
            grid_split,
            dma,
            udma,
            lp.weight_bytes,
            lp.weights_home.map_or("-", |h| if h == frontnet_ir::plan::WeightsHome::L2 { "L2" } else { "L3" })
        );
    }
    let _ = writeln!(out, "buffers:");
    for buf in &plan.buffers {
        let _ = writeln!(out, "  {} {}[{}] {} B", buf.name, level(buf.addr.level), buf.addr.offset, buf.bytes);
    }
    let _ = writeln!(
        out,
        "input {}[{}], output {}[{}] {} B, {} constants, {} prologue steps",
        level(plan.input.level),
        plan.input.offset,
        level(plan.output.level),
        plan.output.offset,
        plan.output_bytes,
        plan.preloads.len(),
        plan.prologue.len()
    );
    out
}
