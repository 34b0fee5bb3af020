/* NOT part of the GAP8 build: the board layer of the QEMU `virt` machine for `make qemu`
 * (picolibc, no OS). Standard output goes to the machine's 16550 UART; exit(status) ends QEMU
 * with that status through the SiFive test device. */
#include <stdint.h>
#include <stdio.h>

#define UART ((volatile uint8_t *)0x10000000u)
#define UART_LSR_THR_EMPTY 0x20u
#define TEST_DEVICE ((volatile uint32_t *)0x100000u)
#define TEST_PASS 0x5555u
#define TEST_FAIL 0x3333u

static int uart_put(char c, FILE *file) {
    (void)file;
    while (!(UART[5] & UART_LSR_THR_EMPTY)) {
    }
    UART[0] = (uint8_t)c;
    return (unsigned char)c;
}

static FILE uart = FDEV_SETUP_STREAM(uart_put, NULL, NULL, _FDEV_SETUP_WRITE);
FILE *const stdin = &uart;
FILE *const stdout = &uart;
FILE *const stderr = &uart;

void _exit(int status) {
    *TEST_DEVICE = status == 0 ? TEST_PASS : ((uint32_t)status << 16) | TEST_FAIL;
    for (;;) {
    }
}
