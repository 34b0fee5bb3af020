/* frontnet-compile runtime for GAP8: integer tile kernels and DMA helpers.
 * Portable C99; the same semantics as the golden interpreter (NEMO/DORY integer arithmetic:
 * accumulate exactly, requantize with an arithmetic shift, clip). */
#ifndef FN_RUNTIME_H
#define FN_RUNTIME_H

#include <stddef.h>
#include <stdint.h>

/* The kernel ABI's constants (FN_MAX_IN_FLIGHT, the inner kernel's blocks, the exact-sum and
 * fused-pool limits), written by the C backend from runtime-gap8's abi module, their one
 * definition. */
#include "fn_abi.h"

/* The most bytes one cluster-DMA command and one HyperRAM request may move: the plan's (the
 * target's) figures, defined by the generated network.c. */
extern const uint32_t fn_max_command_bytes, fn_ram_max_command_bytes;

/* The L2 array the plan addresses, defined by the generated network.c. */
extern uint8_t fn_l2[];

/* Memory levels of the DeployPlan. */
enum fn_level { FN_L1 = 0, FN_L2 = 1, FN_L3 = 2 };

/* The memories the cores address (L1, L2); the platform layer provides them. */
uint8_t *fn_memory(int level);

/* Copies between a memory and a plain buffer (constants, the frame, the output): on the chip
 * L3 is HyperRAM, reached through its driver rather than by address. */
void fn_store(int level, uint32_t offset, const void *src, uint32_t bytes);
void fn_load(int level, uint32_t offset, void *dst, uint32_t bytes);

/* L2 is an array in the L2 section, L1 an area of the cluster's L1 allocated when the cluster
 * is open (PMSIS: the GAP SDK on the chip, its shim in the emitted folder's pmsis_shim/ on the
 * host and under QEMU). */
#include "pmsis.h"
#define FN_L2_DATA PI_L2
void fn_pmsis_use_l1(void *base, uint32_t bytes);
/* The HyperRAM device and the base of the network's L3 area in it (before network_init). */
void fn_pmsis_use_ram(struct pi_device *ram, uint32_t base);

/* Runs body(arg) once on each of `cores` cluster cores and returns when all have finished;
 * inside, fn_core_id() is the running core's index, 0 .. cores-1. */
void fn_parallel(uint32_t cores, void (*body)(void *), void *arg);
uint32_t fn_core_id(void);

/* The cores the following kernels are split over: the layer's count in the plan (set by
 * network.c at the start of each layer). */
void fn_set_cores(uint32_t cores);

/* A strided 3-D copy: n2 blocks of n1 runs of len contiguous bytes. */
typedef struct {
    uint32_t len, n1, src_stride1, dst_stride1, n2, src_stride2, dst_stride2;
} fn_copy3d;

/* Starts a transfer; fn_dma_wait blocks until transfer `id` has landed. */
void fn_dma_start(uint32_t id, int src_level, uint32_t src, int dst_level, uint32_t dst, const fn_copy3d *copy);
void fn_dma_wait(uint32_t id);

/* Requantization: clamp(v >> shift, lo, hi), the shift arithmetic (floor). */
typedef struct {
    uint32_t shift;
    int64_t lo, hi;
} fn_requant;

/* How a conv requantizes (the plan's RequantMode): in 32 bits (kappa * acc + lambda proved to
 * fit), through per-channel accumulator windows, with the 64-bit value in 32-bit halves, or in
 * 64-bit arithmetic. Every mode gives the same values. */
enum { FN_RQ_NARROW, FN_RQ_WINDOW, FN_RQ_SPLIT, FN_RQ_WIDE };

/* One tile of a convolution (optionally followed by a fused max-pool). */
typedef struct {
    uint32_t in, out, weights, kappa, lambda, scratch; /* L1 offsets */
    uint32_t im2col, im2col_bytes;                     /* two word-padded columns per core (+ padded weights) */
    uint32_t im2col_core_bytes;                        /* one core's columns (abi::im2col_layout) */
    uint32_t im2col_weights, im2col_windows;           /* L1 offsets of the padded weights and the windows */
    uint32_t in_h, in_w, in_c;                         /* stored input tile */
    uint32_t pad_t, pad_l, pad_b, pad_r;
    uint32_t k_h, k_w, s_h, s_w, d_h, d_w;
    uint32_t cin_g, cout_g, depthwise;
    uint32_t out_c0, out_c;                            /* output channels of the tile */
    uint32_t param_bytes;
    fn_requant rq;
    uint32_t requant_mode;                             /* FN_RQ_*: how the plan has it requantize */
    uint32_t split;                                    /* FN_SPLIT_*: how the cores share the im2col path */
    uint32_t uses_im2col;                              /* 1: the plan runs im2col, 0: direct loops */
    uint32_t pool, pool_k_h, pool_k_w, pool_s_h, pool_s_w, out_h, out_w;
} fn_conv_args;

typedef struct {
    uint32_t in, out;
    uint32_t in_h, in_w, in_c, out_h, out_w;
    uint32_t pad_t, pad_l, pad_b, pad_r;
    uint32_t k_h, k_w, s_h, s_w;
    uint32_t average, count_include_pad;
    int64_t mul, add;
    fn_requant rq;
} fn_pool_args;

typedef struct {
    uint32_t a, b, out, n;
    int64_t mul_a, mul_b;
    fn_requant rq;
    uint32_t second;   /* 1: the sum requantized again, clamp((s·mul + add) >> shift2) (rq2) */
    int64_t mul, add;
    fn_requant rq2;
} fn_add_args;

typedef struct {
    uint32_t in, out, n;
    int64_t mul, add;
    fn_requant rq;
} fn_requant_args;

typedef struct {
    uint32_t in, out, weights, bias, has_bias;
    uint32_t n_in, out_c, param_bytes;
    uint32_t requant;            /* 1: fused QRequant below, 0: int32 output */
    int64_t mul, add;
    fn_requant rq;
} fn_linear_args;

void fn_conv(const fn_conv_args *a);
void fn_pool(const fn_pool_args *a);
void fn_add(const fn_add_args *a);
void fn_requantize(const fn_requant_args *a);
void fn_linear(const fn_linear_args *a);

/* DORY's checksum: the 32-bit sum of a buffer's bytes, read as unsigned; of bytes in a memory. */
uint32_t fn_byte_sum(const uint8_t *p, uint32_t n);
uint32_t fn_level_byte_sum(int level, uint32_t offset, uint32_t n);
/* CRC-32 (IEEE 802.3, reflected, as zlib's crc32) of bytes in a memory. */
uint32_t fn_level_crc32(int level, uint32_t offset, uint32_t n);

/* A free-running cycle count (0 where the platform has none). */
uint32_t fn_cycles(void);

#endif
