/* One frame through the network: on GAP8 with the GAP SDK, and against pmsis_shim/ on the host
 * (`make host`) and on bare-metal RV32 under QEMU (`make qemu`) — the same sources everywhere.
 * The fabric controller prepares L3 when the plan uses it (HyperRAM, filled from the flash's file
 * system), opens the cluster, sends it the frame as a task and, while the cluster computes, is
 * free; then it prints the result as `frontnet-compile run --format json` does, with each layer's
 * cluster cycles. Built with FN_EXPECTED_CRC it also checks every layer's CRC-32 against
 * expected_crc.h (the host build's, `make gap8-inputs`) and fails on a mismatch.
 * The frame: embedded (input_data.c, FN_EMBEDDED_INPUT) on the chip and under QEMU; on the host
 * the file named on the command line (a .pgm or a raw .bin), `--crc-header` printing
 * expected_crc.h instead of the result. */
#include <string.h>

#include "pmsis.h"

#include "fn_io.h"
#include "fn_runtime.h"
#include "network_gap8.h"

static PI_L2 uint8_t input[NETWORK_INPUT_BYTES];
static PI_L2 uint8_t output[NETWORK_OUTPUT_BYTES];
static int print_crc_header;

static void start(void) {
#if NETWORK_L3_USED
    static struct pi_device ram;
    if (network_open_l3(&ram)) pmsis_exit(1);
#endif
    struct pi_device cluster;
    struct pi_cluster_conf conf;
    pi_cluster_conf_init(&conf);
    conf.id = 0;
    pi_open_from_conf(&cluster, &conf);
    if (pi_cluster_open(&cluster)) {
        printf("error: cannot open the cluster\n");
        pmsis_exit(1);
    }
    /* The first frame also loads the constants; later frames would pass init = 0. */
    network_job job = {input, output, 1, 0};
    struct pi_cluster_task task;
    pi_task_t done;
    pi_task_block(&done);
    if (network_run_async(&cluster, &job, &task, &done)) {
        printf("error: cannot send the frame to the cluster\n");
        pmsis_exit(1);
    }
    pi_task_wait_on(&done); /* the FC is free until here: grab the next camera frame, say */
    pi_cluster_close(&cluster);
#if NETWORK_L3_USED
    network_close_l3(&ram);
#endif
    if (print_crc_header) {
        fn_print_crc_header();
        pmsis_exit(0);
    }
    fn_print_result(output, job.cycles);
#ifdef FN_EXPECTED_CRC
    pmsis_exit(fn_check_crcs() ? 1 : 0);
#else
    pmsis_exit(0);
#endif
}

#ifdef FN_EMBEDDED_INPUT
extern const unsigned char fn_input_data[];
extern const unsigned long fn_input_size;

int main(void) {
    if (fn_parse_frame(fn_input_data, fn_input_size, input)) return 1;
    return pmsis_kickoff((void *)start);
}
#else
int main(int argc, char **argv) {
    if (argc < 2 || argc > 3 || (argc == 3 && strcmp(argv[2], "--crc-header") != 0)) {
        fprintf(stderr, "usage: %s INPUT.pgm|INPUT.bin [--crc-header]\n", argv[0]);
        return 2;
    }
    FILE *f = fopen(argv[1], "rb");
    if (!f) {
        fprintf(stderr, "error: cannot open %s\n", argv[1]);
        return 1;
    }
    /* Room for the frame and a PGM header; one byte more tells a longer file from an exact one. */
    static uint8_t buf[NETWORK_INPUT_BYTES + 4097];
    size_t n = fread(buf, 1, sizeof buf, f);
    fclose(f);
    if (n == sizeof buf) {
        fprintf(stderr, "error: %s is longer than a frame of %u bytes with a PGM header\n", argv[1], NETWORK_INPUT_BYTES);
        return 1;
    }
    if (fn_parse_frame(buf, n, input)) return 1;
    print_crc_header = argc == 3;
    return pmsis_kickoff((void *)start);
}
#endif
