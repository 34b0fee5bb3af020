/* The GAP8 (PMSIS) side of the API: preparing L3 and running frames on the cluster from the
 * fabric controller. */
#ifndef NETWORK_GAP8_H
#define NETWORK_GAP8_H

#include "pmsis.h"

#include "network.h"

/* When the plan uses L3 (NETWORK_L3_USED): opens the HyperRAM in `ram`, allocates the network's
 * NETWORK_L3_BYTES in it and fills it with the L3-bound constants, read from the HyperFlash's
 * read-only file system (the file NETWORK_L3_FILE, flashed by network.mk's READFS_FILES).
 * From the fabric controller, before the first frame. 0, or -1 after printing why. */
int network_open_l3(struct pi_device *ram);

/* Frees the L3 area and closes the HyperRAM opened by network_open_l3. */
void network_close_l3(struct pi_device *ram);

/* One frame for the cluster. `init` runs network_init first (the first frame); `cycles` is the
 * cluster cycles network_run took, filled in when the frame is done. */
typedef struct {
    const uint8_t *input;
    uint8_t *output;
    int init;
    uint32_t cycles;
} network_job;

/* The cluster-side entry, for pi_cluster_task(task, network_cluster_entry, job). */
void network_cluster_entry(void *job);

/* Sends `job` to the opened cluster and returns at once; `done` is pushed when the frame is
 * finished (pi_task_block(done) before, pi_task_wait_on(done) to block; or a callback task).
 * One frame at a time: `job`, `task` and the buffers must live until then. */
int network_run_async(struct pi_device *cluster, network_job *job, struct pi_cluster_task *task, pi_task_t *done);

/* The same, blocking until the frame is done. */
int network_run_on_cluster(struct pi_device *cluster, network_job *job);

#endif
