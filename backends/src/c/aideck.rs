//! The AI-deck application (`--app aideck`): camera → network → pose over the UART, added to
//! the C folder. The sources are fixed (`backends/c/aideck_app.c`, the shim's camera and UART);
//! this module checks the plan fits the demonstrator and writes its settings (`aideck.h`) and
//! build files.

use frontnet_ir::DType;
use frontnet_ir::plan::DeployPlan;

use crate::{BackendError, Result};

/// The application's settings: the camera and field of view from the target file, the rest
/// from the command line.
#[derive(Clone, Debug, PartialEq)]
pub struct AideckApp {
    /// The HM01B0's half-mode frame, pixels per side (square).
    pub camera_px: u32,
    /// Where the network's square field of view starts (both axes) and its side: the network
    /// reads its top rows, at full width or halved.
    pub field_origin_px: u32,
    pub field_side_px: u32,
    /// The example main's share of the target's application figure, which this application
    /// replaces (its own buffers are counted instead).
    pub replaces_bytes: u32,
    pub fc_hz: u32,
    pub cl_hz: u32,
    pub vdd_mv: u32,
    pub uart_baud: u32,
    /// The 24-byte message with a timestamp (`90 19 08 32`); false: the 20-byte `90 19 08 31`.
    pub uart_v2: bool,
}

/// The network input's `[height, width]` and the downscale factor from the field of view.
fn input_geometry(plan: &DeployPlan, app: &AideckApp) -> Result<([u32; 2], u32)> {
    let io = &plan.io;
    let wrong = |why: String| {
        BackendError::Plan(format!(
            "--app aideck: {why}; the AI-deck preset feeds a one-channel uint8 input of width {side} (the \
             camera's {cam}x{cam} half frame less its border, from the top) or {half} (the same halved)",
            side = app.field_side_px,
            cam = app.camera_px,
            half = app.field_side_px / 2
        ))
    };
    let &[h, w, c] = io.input_shape.as_slice() else {
        return Err(wrong(format!("the input is {:?}, not [H, W, 1]", io.input_shape)));
    };
    if c != 1 || io.input_dtype != DType::U8 {
        return Err(wrong(format!("the input is {:?} of {}", io.input_shape, io.input_dtype)));
    }
    let side = app.field_side_px;
    let scale = side.checked_div(w).unwrap_or(0);
    let fits = app.field_origin_px.saturating_add(side) <= app.camera_px;
    if !fits || !(scale == 1 || scale == 2) || w * scale != side || h == 0 || h * scale > side {
        return Err(wrong(format!("the input is {h}x{w}")));
    }
    if io.output_count != 4 || io.dequantize.is_none() {
        return Err(BackendError::Plan(format!(
            "--app aideck: the pose message carries 4 dequantized outputs (x, y, z, phi); the model has {}{}",
            io.output_count,
            if io.dequantize.is_none() { " integer outputs and no dequantization" } else { "" }
        )));
    }
    Ok(([h, w], scale))
}

/// L2 the application takes besides the network: two camera frames, the input and the output.
pub fn buffer_bytes(plan: &DeployPlan, app: &AideckApp) -> u64 {
    2 * u64::from(app.camera_px).pow(2) + u64::from(plan.io.input_bytes) + u64::from(plan.io.output_count) * 4
}

/// The application's files.
pub fn files(plan: &DeployPlan, app: &AideckApp) -> Result<Vec<(String, Vec<u8>)>> {
    let ([h, w], scale) = input_geometry(plan, app)?;
    let header = format!(
        "/* The AI-deck application's settings, written by frontnet-compile --app aideck. */\n\
         #ifndef AIDECK_H\n#define AIDECK_H\n\
         /* The camera's frame (HM01B0 half mode) and the window the network reads: origin, size,\n \
         * and the averaging factor (SCALE x SCALE pixels per input pixel). */\n\
         #define AIDECK_CAMERA_WIDTH {cw}u\n#define AIDECK_CAMERA_HEIGHT {ch}u\n\
         #define AIDECK_CROP_X {ox}u\n#define AIDECK_CROP_Y {oy}u\n\
         #define AIDECK_INPUT_WIDTH {w}u\n#define AIDECK_INPUT_HEIGHT {h}u\n#define AIDECK_SCALE {scale}u\n\
         /* Clocks and the supply voltage they need (the target file's operating points). */\n\
         #define AIDECK_FC_HZ {fc}u\n#define AIDECK_CL_HZ {cl}u\n#define AIDECK_VDD_MV {mv}u\n\
         /* The UART to the STM32 and the message form (1: 90 19 08 32 with a timestamp). */\n\
         #define AIDECK_UART_BAUD {baud}u\n#define AIDECK_UART_V2 {v2}\n\
         /* Frames to run (0: forever; the off-chip builds stop at the end of the recording). */\n\
         #ifndef AIDECK_FRAMES\n#define AIDECK_FRAMES 0u\n#endif\n\
         /* 1: print each frame's cluster cycles (on the chip's console). */\n\
         #ifndef AIDECK_LOG_CYCLES\n#define AIDECK_LOG_CYCLES 0\n#endif\n#endif\n",
        cw = app.camera_px,
        ch = app.camera_px,
        ox = app.field_origin_px,
        oy = app.field_origin_px,
        fc = app.fc_hz,
        cl = app.cl_hz,
        mv = app.vdd_mv,
        baud = app.uart_baud,
        v2 = u8::from(app.uart_v2),
    );
    let sources = super::NETWORK_SOURCES.join(" ");
    Ok(vec![
        ("aideck.h".into(), header.into_bytes()),
        ("aideck_app.c".into(), include_str!("../../c/aideck_app.c").as_bytes().to_vec()),
        ("aideck.mk".into(), include_str!("../../c/aideck.mk").replace("@NETWORK_SOURCES@", &sources).into_bytes()),
        ("Makefile.aideck".into(), include_str!("../../c/Makefile.aideck").as_bytes().to_vec()),
        ("AIDECK.md".into(), include_str!("../../c/AIDECK.md").as_bytes().to_vec()),
    ])
}
