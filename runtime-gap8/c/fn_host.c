/* Host platform layer: the memories as static arrays sized by the emitted network, transfers
 * as copies that land when they are started (the plan executor has already proven that no
 * access touches a transfer in flight), and the cluster's cores run one after the other, so
 * every kernel's split over the layer's cores is exercised exactly as on the chip. */
#include <string.h>

#include "fn_runtime.h"

extern uint8_t fn_l1[], fn_l2[], fn_l3[];

uint8_t *fn_memory(int level) {
    return level == FN_L1 ? fn_l1 : (level == FN_L2 ? fn_l2 : fn_l3);
}

void fn_store(int level, uint32_t offset, const void *src, uint32_t bytes) {
    memcpy(fn_memory(level) + offset, src, bytes);
}

void fn_load(int level, uint32_t offset, void *dst, uint32_t bytes) {
    memcpy(dst, fn_memory(level) + offset, bytes);
}

void fn_dma_start(uint32_t id, int src_level, uint32_t src, int dst_level, uint32_t dst, const fn_copy3d *c) {
    (void)id;
    const uint8_t *s = fn_memory(src_level) + src;
    uint8_t *d = fn_memory(dst_level) + dst;
    for (uint32_t j = 0; j < c->n2; j++)
        for (uint32_t i = 0; i < c->n1; i++)
            memcpy(d + j * c->dst_stride2 + i * c->dst_stride1, s + j * c->src_stride2 + i * c->src_stride1, c->len);
}

void fn_dma_wait(uint32_t id) {
    (void)id;
}

static uint32_t current_core;

void fn_parallel(uint32_t cores, void (*body)(void *), void *arg) {
    for (current_core = 0; current_core < cores; current_core++) body(arg);
    current_core = 0;
}

uint32_t fn_core_id(void) {
    return current_core;
}

/* The host build is about results, not time: no cycle counter. */
uint32_t fn_cycles(void) {
    return 0;
}
