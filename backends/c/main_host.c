/* Runs one frame on the host (or bare metal, frame embedded) and prints it as
 * `frontnet-compile run --format json` does. */
#include <stdio.h>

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
    if (argc != 2) { fprintf(stderr, "usage: %s INPUT.pgm|INPUT.bin\n", argv[0]); return 2; }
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
    fn_print_result(output);
    return 0;
}
