/* GAP8 (PMSIS) main: the fabric controller opens the HyperRAM when the plan uses L3, opens the
 * cluster and sends it one task that loads the constants and runs the embedded frame on
 * cluster core 0 (the kernels fork onto all FN_CORES cores), then prints the result and the
 * cluster cycles the run took, per layer and in all; built with FN_EXPECTED_CRC it checks every
 * layer's CRC-32 against expected_crc.h (made by the host build) and fails on a mismatch. */
#include "pmsis.h"
#include "bsp/ram.h"
#include "bsp/ram/hyperram.h"

#include "fn_io.h"
#include "fn_runtime.h"

extern const unsigned char fn_input_data[];
extern const unsigned long fn_input_size;

static PI_L2 uint8_t input[NETWORK_INPUT_BYTES];
static PI_L2 uint8_t output[NETWORK_OUTPUT_BYTES];
static uint32_t cycles;

static void on_cluster(void *arg) {
    (void)arg;
    network_init();
    pi_perf_conf(1 << PI_PERF_CYCLES);
    pi_perf_reset();
    pi_perf_start();
    network_run(input, output);
    pi_perf_stop();
    cycles = (uint32_t)pi_perf_read(PI_PERF_CYCLES);
}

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
    struct pi_cluster_task task;
    pi_cluster_task(&task, on_cluster, NULL);
    pi_cluster_send_task_to_cl(&cluster, &task);
    pi_cluster_close(&cluster);
    fn_print_result(output);
    for (unsigned i = 0; i < NETWORK_LAYERS; i++)
        printf("layer %2u %-28s %10lu cycles\n", i, network_layer_name(i), (unsigned long)network_layer_cycles(i));
    printf("cluster cycles: %lu\n", (unsigned long)cycles);
#ifdef FN_EXPECTED_CRC
    pmsis_exit(fn_check_crcs() ? 1 : 0);
#else
    pmsis_exit(0);
#endif
}

int main(void) {
    return pmsis_kickoff((void *)start);
}
