/* The GAP8 (PMSIS) side of the API: see network_gap8.h. */
#include "bsp/flash/hyperflash.h"
#include "bsp/fs.h"
#include "bsp/fs/readfs.h"
#include "bsp/ram.h"
#include "bsp/ram/hyperram.h"

#include "fn_runtime.h"
#include "network_gap8.h"

static uint32_t l3_base;

#if NETWORK_L3_FILE_BYTES > 0
/* The flash reaches L2 only: the file goes to HyperRAM through this buffer. */
#define STAGING_BYTES 2048u
static PI_L2 uint8_t staging[STAGING_BYTES];

static int copy_file_to_ram(struct pi_device *ram) {
    struct pi_device flash, fs;
    struct pi_hyperflash_conf flash_conf;
    struct pi_readfs_conf fs_conf;
    pi_hyperflash_conf_init(&flash_conf);
    pi_open_from_conf(&flash, &flash_conf);
    if (pi_flash_open(&flash)) {
        printf("error: cannot open the HyperFlash\n");
        return -1;
    }
    pi_readfs_conf_init(&fs_conf);
    fs_conf.fs.flash = &flash;
    pi_open_from_conf(&fs, &fs_conf);
    if (pi_fs_mount(&fs)) {
        printf("error: cannot mount the read-only file system on the HyperFlash\n");
        pi_flash_close(&flash);
        return -1;
    }
    int rc = 0;
    pi_fs_file_t *file = pi_fs_open(&fs, NETWORK_L3_FILE, PI_FS_FLAGS_READ);
    if (!file) {
        printf("error: %s is not in the flash's file system (network.mk's READFS_FILES flashes it)\n", NETWORK_L3_FILE);
        rc = -1;
    }
    for (uint32_t at = 0; rc == 0 && at < NETWORK_L3_FILE_BYTES; at += STAGING_BYTES) {
        uint32_t n = NETWORK_L3_FILE_BYTES - at < STAGING_BYTES ? NETWORK_L3_FILE_BYTES - at : STAGING_BYTES;
        int32_t got = pi_fs_read(file, staging, n);
        if (got != (int32_t)n) {
            printf("error: %s ends at %lu B, the network needs %u B\n", NETWORK_L3_FILE,
                   (unsigned long)(at + (got > 0 ? (uint32_t)got : 0)), NETWORK_L3_FILE_BYTES);
            rc = -1;
        } else {
            pi_ram_write(ram, l3_base + at, staging, n);
        }
    }
    if (file) pi_fs_close(file);
    pi_fs_unmount(&fs);
    pi_flash_close(&flash);
    return rc;
}
#endif

int network_open_l3(struct pi_device *ram) {
    struct pi_hyperram_conf conf;
    pi_hyperram_conf_init(&conf);
    pi_open_from_conf(ram, &conf);
    if (pi_ram_open(ram)) {
        printf("error: cannot open the HyperRAM\n");
        return -1;
    }
    if (pi_ram_alloc(ram, &l3_base, NETWORK_L3_BYTES)) {
        printf("error: cannot allocate %u B in the HyperRAM\n", NETWORK_L3_BYTES);
        pi_ram_close(ram);
        return -1;
    }
    fn_pmsis_use_ram(ram, l3_base);
#if NETWORK_L3_FILE_BYTES > 0
    if (copy_file_to_ram(ram)) {
        network_close_l3(ram);
        return -1;
    }
#endif
    return 0;
}

void network_close_l3(struct pi_device *ram) {
    pi_ram_free(ram, l3_base, NETWORK_L3_BYTES);
    pi_ram_close(ram);
}

void network_cluster_entry(void *arg) {
    network_job *job = arg;
    if (job->init) network_init();
    pi_perf_conf(1 << PI_PERF_CYCLES);
    pi_perf_reset();
    pi_perf_start();
    uint32_t t0 = (uint32_t)pi_perf_read(PI_PERF_CYCLES);
    network_run(job->input, job->output);
    job->cycles = (uint32_t)pi_perf_read(PI_PERF_CYCLES) - t0;
    pi_perf_stop();
}

int network_run_async(struct pi_device *cluster, network_job *job, struct pi_cluster_task *task, pi_task_t *done) {
    /* The plan's L1, taken from the cluster's L1 heap once (the cluster stays open). */
    static void *l1;
    if (!l1) {
        l1 = pi_cl_l1_malloc(cluster, NETWORK_L1_BYTES);
        if (!l1) {
            printf("error: cannot allocate the network's %u B of cluster L1\n", NETWORK_L1_BYTES);
            return -1;
        }
        fn_pmsis_use_l1(l1, NETWORK_L1_BYTES);
    }
    pi_cluster_task(task, network_cluster_entry, job);
    /* The stacks the plan's L1 budget left room for, not the SDK's defaults. */
    task->stack_size = NETWORK_MASTER_STACK_BYTES;
    pi_cluster_task_stacks(task, NULL, NETWORK_SLAVE_STACK_BYTES);
    return pi_cluster_send_task_to_cl_async(cluster, task, done);
}

int network_run_on_cluster(struct pi_device *cluster, network_job *job) {
    struct pi_cluster_task task;
    pi_task_t done;
    pi_task_block(&done);
    int rc = network_run_async(cluster, job, &task, &done);
    if (rc == 0) pi_task_wait_on(&done);
    return rc;
}
