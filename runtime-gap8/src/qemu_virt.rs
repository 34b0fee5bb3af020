//! Bare-metal RV32 on QEMU's `virt` machine: the entry point (stack, zeroed .bss), the 16550
//! UART for output, the SiFive test device to end QEMU with a status, the instruction counter
//! (`minstret`: with `-icount` exact and repeatable), and the panic handler. Not part of a
//! GAP8 build (feature `pmsis` leaves it out). The platform layer: its `unsafe` is the devices'
//! registers, the counter CSR and the entry point.
#![allow(unsafe_code)]

use core::fmt;

const UART: usize = 0x1000_0000;
const UART_LSR_THR_EMPTY: u8 = 0x20;
const TEST_DEVICE: usize = 0x10_0000;

// The entry point QEMU jumps to (the ELF entry): a stack, zeroed .bss, then the example.
#[cfg(not(feature = "pmsis"))]
core::arch::global_asm!(
    ".section .text.start, \"ax\"",
    ".globl _start",
    "_start:",
    "    la sp, __stack_top",
    "    la t0, __bss_start",
    "    la t1, __bss_end",
    "1:  bgeu t0, t1, 2f",
    "    sw zero, 0(t0)",
    "    addi t0, t0, 4",
    "    j 1b",
    "2:  call fn_qemu_main",
    "    call {exit}",
    exit = sym exit_with,
);

#[cfg(not(feature = "pmsis"))]
extern "C" fn exit_with(status: i32) -> ! {
    exit(status)
}

/// The example's `main`, called by the entry point as `fn_qemu_main() -> i32` (its status).
#[macro_export]
macro_rules! qemu_entry {
    ($main:path) => {
        #[unsafe(no_mangle)]
        extern "C" fn fn_qemu_main() -> i32 {
            $main()
        }
    };
}

/// The console: QEMU's UART 0, which `-nographic` sends to standard output.
pub struct Uart;

impl fmt::Write for Uart {
    fn write_str(&mut self, s: &str) -> fmt::Result {
        for b in s.bytes() {
            // SAFETY: the virt machine's 16550 UART registers (THR at +0, LSR at +5), written
            // and read as the device expects; nothing else maps these addresses.
            #[allow(unsafe_code)]
            unsafe {
                while core::ptr::read_volatile((UART + 5) as *const u8) & UART_LSR_THR_EMPTY == 0 {}
                core::ptr::write_volatile(UART as *mut u8, b);
            }
        }
        Ok(())
    }
}

/// Ends QEMU: status 0 passes, others fail with that code.
pub fn exit(status: i32) -> ! {
    let word = if status == 0 { 0x5555 } else { ((status as u32) << 16) | 0x3333 };
    // SAFETY: the SiFive test device's register; writing it ends the machine.
    #[allow(unsafe_code)]
    unsafe {
        core::ptr::write_volatile(TEST_DEVICE as *mut u32, word);
        // The machine is gone; wait for interrupts that never come, should it not be.
        loop {
            core::arch::asm!("wfi", options(nomem, nostack));
        }
    }
}

/// Instructions retired (GAP8's cores would count cycles; under QEMU `-icount` this is the
/// repeatable measure of the code's work).
pub fn instret() -> u32 {
    let n: u32;
    // SAFETY: reads a counter CSR; no memory, no side effect.
    #[allow(unsafe_code)]
    unsafe {
        core::arch::asm!("csrr {0}, minstret", out(reg) n, options(nomem, nostack));
    }
    n
}

#[cfg(not(feature = "pmsis"))]
#[panic_handler]
fn panic(info: &core::panic::PanicInfo<'_>) -> ! {
    use core::fmt::Write;
    let _ = writeln!(Uart, "panic: {info}");
    exit(101)
}
