/* Runs one frame on the host (or bare metal, frame embedded) and prints it as
 * `frontnet-compile run --format json` does; with --crc-header, the layers' CRC-32s as the
 * expected_crc.h a GAP8 build checks itself against. */
#include <stdio.h>
#include <string.h>

#include "fn_io.h"

static uint8_t input[NETWORK_INPUT_BYTES];
static uint8_t output[NETWORK_OUTPUT_BYTES];

#ifdef FN_EMBEDDED_INPUT
/* Bare-metal builds (QEMU) carry the frame in the image: see fn_embed.c and the Makefile. */
extern const unsigned char fn_input_data[];
extern const unsigned long fn_input_size;

static int read_input(int argc, char **argv) {
    (void)argc;
    (void)argv;
    return fn_parse_frame(fn_input_data, fn_input_size, input);
}
#else
static int read_input(int argc, char **argv) {
    if (argc < 2 || argc > 3 || (argc == 3 && strcmp(argv[2], "--crc-header") != 0)) {
        fprintf(stderr, "usage: %s INPUT.pgm|INPUT.bin [--crc-header]\n", argv[0]);
        return 2;
    }
    FILE *f = fopen(argv[1], "rb");
    if (!f) { fprintf(stderr, "error: cannot open %s\n", argv[1]); return 1; }
    static uint8_t buf[NETWORK_INPUT_BYTES + 4096];
    size_t n = fread(buf, 1, sizeof buf, f);
    fclose(f);
    return fn_parse_frame(buf, n, input);
}
#endif

int main(int argc, char **argv) {
    int rc = read_input(argc, argv);
    if (rc) return rc;
    network_init();
    network_run(input, output);
#ifndef FN_EMBEDDED_INPUT
    if (argc == 3) {
        fn_print_crc_header();
        return 0;
    }
#endif
    fn_print_result(output);
    return 0;
}
