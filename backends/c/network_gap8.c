/* The GAP8 (PMSIS) side of the API: see network_gap8.h. */
#include "network_gap8.h"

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
    pi_cluster_task(task, network_cluster_entry, job);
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
