/* GAP8 (PMSIS) main: the fabric controller opens the HyperRAM when the plan uses L3, opens the
 * cluster and sends it one task that loads the constants and runs the embedded frame on
 * cluster core 0 (the kernels fork onto each layer's cores), then prints the result and the
 * cluster cycles the run took, per layer and in all; built with FN_EXPECTED_CRC it checks every
 * layer's CRC-32 against expected_crc.h (made by the host build) and fails on a mismatch. */
#include "pmsis.h"
#include "bsp/ram.h"
#include "bsp/ram/hyperram.h"

#include "fn_io.h"
#include "fn_runtime.h"
#include "network_gap8.h"

extern const unsigned char fn_input_data[];
extern const unsigned long fn_input_size;

static PI_L2 uint8_t input[NETWORK_INPUT_BYTES];
static PI_L2 uint8_t output[NETWORK_OUTPUT_BYTES];

#if NETWORK_L3_USED
static struct pi_device ram;

static void open_ram(void) {
    struct pi_hyperram_conf conf;
    uint32_t base;
    pi_hyperram_conf_init(&conf);
    pi_open_from_conf(&ram, &conf);
    if (pi_ram_open(&ram) || pi_ram_alloc(&ram, &base, NETWORK_L3_BYTES)) {
        printf("error: cannot open the HyperRAM or allocate %u B in it\n", NETWORK_L3_BYTES);
        pmsis_exit(1);
    }
    fn_pmsis_use_ram(&ram, base);
}
#endif

static void start(void) {
    if (fn_parse_frame(fn_input_data, fn_input_size, input)) pmsis_exit(1);
#if NETWORK_L3_USED
    open_ram();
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
    fn_print_result(output);
    for (unsigned i = 0; i < NETWORK_LAYERS; i++)
        printf("layer %2u %-28s %10lu cycles\n", i, network_layer_name(i), (unsigned long)network_layer_cycles(i));
    printf("cluster cycles: %lu\n", (unsigned long)job.cycles);
#ifdef FN_EXPECTED_CRC
    pmsis_exit(fn_check_crcs() ? 1 : 0);
#else
    pmsis_exit(0);
#endif
}

int main(void) {
    return pmsis_kickoff((void *)start);
}
