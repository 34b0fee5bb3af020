/* Integer tile kernels on L1 buffers, each split over the layer's cluster cores. A convolution
 * runs as PULP-NN does: each core gathers two output pixels' receptive fields into its im2col
 * columns, then a 4x2 kernel dots them with four output channels' weight rows at a time, four
 * bytes per step. The 4-byte dot product is XpulpV2's sdotusp4 when built with FN_XPULPV2 (the
 * GAP8 toolchain; network.mk sets it), portable C otherwise: the same loops either way. */
#include <string.h>

#include "fn_runtime.h"

#ifdef FN_XPULPV2
typedef unsigned char fn_v4u __attribute__((vector_size(4)));
typedef signed char fn_v4s __attribute__((vector_size(4)));
/* The cores take misaligned words in two accesses, so rows need no padding. */
#define DOT4(acc, a, b) ((acc) = __builtin_pulp_sdotusp4(*(const fn_v4u *)(a), *(const fn_v4s *)(b), (acc)))
#else
static inline int32_t dot4(const uint8_t *a, const int8_t *b, int32_t acc) {
    return acc + a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3];
}
#define DOT4(acc, a, b) ((acc) = dot4((a), (b), (acc)))
#endif

/* 8-bit products summed in 32 bits stay exact up to this many terms (255 * 128 * n < 2^31). */
#define MAX_EXACT_TERMS 65793u

/* One row of n activations against one weight row. */
static int32_t dot(const uint8_t *x, const int8_t *w, uint32_t n) {
    int32_t acc = 0;
    uint32_t i = 0;
    for (; i + 4 <= n; i += 4) DOT4(acc, x + i, w + i);
    for (; i < n; i++) acc += x[i] * w[i];
    return acc;
}

static int64_t requantize(int64_t v, const fn_requant *r) {
    int64_t s = v >> r->shift; /* arithmetic: floor */
    return s < r->lo ? r->lo : (s > r->hi ? r->hi : s);
}

/* A parameter (kappa, lambda, bias) of `width` bytes, little endian. The 4-byte ones are word
 * loads: the tiler aligns every L1 buffer to 4 bytes and L1 is declared as words. */
static int64_t read_int(const uint8_t *p, uint32_t width) {
    if (width == 1) return (int8_t)p[0];
    if (width == 4) return *(const int32_t *)(const void *)p;
    uint64_t v = 0;
    for (int i = 7; i >= 0; i--) v = v << 8 | p[i];
    return (int64_t)v;
}

static void write_int32(uint8_t *p, int64_t v) {
    uint32_t u = (uint32_t)(int32_t)v;
    p[0] = (uint8_t)u;
    p[1] = (uint8_t)(u >> 8);
    p[2] = (uint8_t)(u >> 16);
    p[3] = (uint8_t)(u >> 24);
}

static uint32_t team; /* set by fn_set_cores before each layer's kernels (network.c) */

void fn_set_cores(uint32_t cores) {
    team = cores ? cores : 1;
}

/* Runs body on the team. */
static void fork_team(void (*body)(void *), const void *args) {
    fn_parallel(team, body, (void *)args);
}

/* This core's share [lo, hi) of n work items: contiguous chunks, the last ones possibly short. */
static void share(uint32_t n, uint32_t *lo, uint32_t *hi) {
    uint32_t chunk = (n + team - 1) / team, id = fn_core_id();
    *lo = id * chunk < n ? id * chunk : n;
    *hi = *lo + chunk < n ? *lo + chunk : n;
}

static uint32_t conv_out_h(const fn_conv_args *a) {
    return (a->in_h + a->pad_t + a->pad_b - ((a->k_h - 1) * a->d_h + 1)) / a->s_h + 1;
}

static uint32_t conv_out_w(const fn_conv_args *a) {
    return (a->in_w + a->pad_l + a->pad_r - ((a->k_w - 1) * a->d_w + 1)) / a->s_w + 1;
}

/* Output channel co's result from its accumulator: the batch-norm / requantization. With 4-byte
 * parameters and a 32-bit sum (the im2col path) the product is one 32x32->64 multiply. */
static inline uint8_t conv_output(const fn_conv_args *a, const uint8_t *l1, uint32_t co, int64_t acc) {
    const uint8_t *k = l1 + a->kappa + co * a->param_bytes, *l = l1 + a->lambda + co * a->param_bytes;
    int64_t v = a->param_bytes == 4 ? (int64_t)(int32_t)read_int(k, 4) * acc + (int32_t)read_int(l, 4)
                                    : read_int(k, a->param_bytes) * acc + read_int(l, a->param_bytes);
    return (uint8_t)requantize(v, &a->rq);
}

/* Output pixel (oy, ox)'s receptive field as one column, HWC order like a weight row; taps
 * in the padding are zeros. */
static void im2col(const fn_conv_args *a, const uint8_t *x, uint32_t oy, uint32_t ox, uint8_t *col) {
    uint32_t row = a->k_w * a->in_c;
    int64_t c0 = (int64_t)(ox * a->s_w) - a->pad_l, c1 = c0 + (int64_t)((a->k_w - 1) * a->d_w);
    for (uint32_t ky = 0; ky < a->k_h; ky++) {
        int64_t r = (int64_t)(oy * a->s_h + ky * a->d_h) - a->pad_t;
        /* Inside the tile and undilated, a kernel row is one contiguous run of the input. */
        if (a->d_w == 1 && r >= 0 && r < (int64_t)a->in_h && c0 >= 0 && c1 < (int64_t)a->in_w) {
            memcpy(col, x + ((uint32_t)r * a->in_w + (uint32_t)c0) * a->in_c, row);
            col += row;
            continue;
        }
        for (uint32_t kx = 0; kx < a->k_w; kx++, col += a->in_c) {
            int64_t c = (int64_t)(ox * a->s_w + kx * a->d_w) - a->pad_l;
            if (r < 0 || r >= (int64_t)a->in_h || c < 0 || c >= (int64_t)a->in_w)
                memset(col, 0, a->in_c);
            else
                memcpy(col, x + ((uint32_t)r * a->in_w + (uint32_t)c) * a->in_c, a->in_c);
        }
    }
}

/* PULP-NN's 4x2 kernel: columns p and q against weight rows w0..w3 (n bytes each). */
static void dot_4x2(const uint8_t *p, const uint8_t *q, const int8_t *w, uint32_t n, int32_t acc[8]) {
    const int8_t *w0 = w, *w1 = w + n, *w2 = w + 2 * n, *w3 = w + 3 * n;
    int32_t s0 = 0, s1 = 0, s2 = 0, s3 = 0, t0 = 0, t1 = 0, t2 = 0, t3 = 0;
    uint32_t i = 0;
    for (; i + 4 <= n; i += 4) {
        DOT4(s0, p + i, w0 + i);
        DOT4(s1, p + i, w1 + i);
        DOT4(s2, p + i, w2 + i);
        DOT4(s3, p + i, w3 + i);
        DOT4(t0, q + i, w0 + i);
        DOT4(t1, q + i, w1 + i);
        DOT4(t2, q + i, w2 + i);
        DOT4(t3, q + i, w3 + i);
    }
    for (; i < n; i++) {
        s0 += p[i] * w0[i], s1 += p[i] * w1[i], s2 += p[i] * w2[i], s3 += p[i] * w3[i];
        t0 += q[i] * w0[i], t1 += q[i] * w1[i], t2 += q[i] * w2[i], t3 += q[i] * w3[i];
    }
    acc[0] = s0, acc[1] = s1, acc[2] = s2, acc[3] = s3, acc[4] = t0, acc[5] = t1, acc[6] = t2, acc[7] = t3;
}

/* A dense convolution (one group) by im2col + 4x2 kernel, output rows split over the cores. */
static void conv_im2col_rows(void *arg) {
    const fn_conv_args *a = arg;
    uint8_t *l1 = fn_memory(FN_L1);
    const uint8_t *x = l1 + a->in;
    const int8_t *w = (const int8_t *)(l1 + a->weights);
    uint32_t n = a->k_h * a->k_w * a->in_c, ho = conv_out_h(a), wo = conv_out_w(a), lo, hi;
    uint8_t *dst = l1 + (a->pool ? a->scratch : a->out);
    uint8_t *cols = l1 + a->im2col + fn_core_id() * 2 * n;
    share(ho, &lo, &hi);
    for (uint32_t oy = lo; oy < hi; oy++) {
        for (uint32_t ox = 0; ox < wo; ox += 2) {
            uint32_t pixels = ox + 1 < wo ? 2 : 1;
            im2col(a, x, oy, ox, cols);
            if (pixels == 2) im2col(a, x, oy, ox + 1, cols + n);
            const uint8_t *second = pixels == 2 ? cols + n : cols;
            uint8_t *out = dst + (oy * wo + ox) * a->out_c;
            uint32_t co = 0;
            for (; co + 4 <= a->out_c; co += 4) {
                int32_t acc[8];
                dot_4x2(cols, second, w + co * n, n, acc);
                for (uint32_t j = 0; j < 4; j++) {
                    out[co + j] = conv_output(a, l1, co + j, acc[j]);
                    if (pixels == 2) out[a->out_c + co + j] = conv_output(a, l1, co + j, acc[4 + j]);
                }
            }
            for (; co < a->out_c; co++) {
                out[co] = conv_output(a, l1, co, dot(cols, w + co * n, n));
                if (pixels == 2) out[a->out_c + co] = conv_output(a, l1, co, dot(second, w + co * n, n));
            }
        }
    }
}

/* Whether the im2col path applies: one group, the plan's buffer holds two columns per core,
 * and 32-bit sums are exact. */
static int im2col_fits(const fn_conv_args *a) {
    uint32_t n = a->k_h * a->k_w * a->in_c;
    return !a->depthwise && a->cin_g == a->in_c && a->im2col_bytes >= team * 2 * n && n <= MAX_EXACT_TERMS;
}

/* Direct loops for what im2col does not cover (depthwise, grouped), split by output rows. */
static void conv_rows(void *arg) {
    const fn_conv_args *a = arg;
    uint8_t *l1 = fn_memory(FN_L1);
    const uint8_t *x = l1 + a->in;
    const int8_t *w = (const int8_t *)(l1 + a->weights);
    uint32_t ho = conv_out_h(a), wo = conv_out_w(a), lo, hi;
    uint8_t *dst = l1 + (a->pool ? a->scratch : a->out);
    share(ho, &lo, &hi);
    for (uint32_t oy = lo; oy < hi; oy++) {
        for (uint32_t ox = 0; ox < wo; ox++) {
            for (uint32_t co = 0; co < a->out_c; co++) {
                uint32_t ci_base = a->depthwise ? co : ((a->out_c0 + co) / a->cout_g) * a->cin_g;
                int64_t acc = 0;
                for (uint32_t ky = 0; ky < a->k_h; ky++) {
                    int64_t r = (int64_t)(oy * a->s_h + ky * a->d_h) - a->pad_t;
                    if (r < 0 || r >= (int64_t)a->in_h) continue;
                    for (uint32_t kx = 0; kx < a->k_w; kx++) {
                        int64_t c = (int64_t)(ox * a->s_w + kx * a->d_w) - a->pad_l;
                        if (c < 0 || c >= (int64_t)a->in_w) continue;
                        const uint8_t *px = x + ((uint32_t)r * a->in_w + (uint32_t)c) * a->in_c + ci_base;
                        const int8_t *pwt = w + ((co * a->k_h + ky) * a->k_w + kx) * a->cin_g;
                        for (uint32_t ci = 0; ci < a->cin_g; ci++) acc += (int64_t)px[ci] * pwt[ci];
                    }
                }
                dst[(oy * wo + ox) * a->out_c + co] = conv_output(a, l1, co, acc);
            }
        }
    }
}

static void pool_body(void *arg) {
    const fn_pool_args *a = arg;
    uint8_t *l1 = fn_memory(FN_L1);
    const uint8_t *x = l1 + a->in;
    uint8_t *out = l1 + a->out;
    uint32_t lo, hi;
    share(a->out_h, &lo, &hi);
    for (uint32_t oy = lo; oy < hi; oy++)
        for (uint32_t ox = 0; ox < a->out_w; ox++)
            for (uint32_t ch = 0; ch < a->in_c; ch++) {
                /* 32-bit window arithmetic: a tile's coordinates and a window's byte sum fit. */
                uint32_t best = 0, sum = 0, taps = 0;
                for (uint32_t ky = 0; ky < a->k_h; ky++) {
                    int32_t r = (int32_t)(oy * a->s_h + ky) - (int32_t)a->pad_t;
                    if (r < 0 || r >= (int32_t)a->in_h) continue;
                    for (uint32_t kx = 0; kx < a->k_w; kx++) {
                        int32_t c = (int32_t)(ox * a->s_w + kx) - (int32_t)a->pad_l;
                        if (c < 0 || c >= (int32_t)a->in_w) continue;
                        uint32_t v = x[((uint32_t)r * a->in_w + (uint32_t)c) * a->in_c + ch];
                        if (v > best) best = v;
                        sum += v;
                        taps++;
                    }
                }
                int64_t y = best;
                if (a->average) {
                    int64_t n = a->count_include_pad ? (int64_t)(a->k_h * a->k_w) : (int64_t)taps;
                    if (n < 1) n = 1;
                    int64_t q = (int64_t)sum * a->mul;
                    int64_t d = q >= 0 ? q / n : -((-q + n - 1) / n); /* floor */
                    y = requantize(d + a->add, &a->rq);
                }
                out[(oy * a->out_w + ox) * a->in_c + ch] = (uint8_t)y;
            }
}

void fn_pool(const fn_pool_args *a) {
    fork_team(pool_body, a);
}

/* A fused max-pool is the pooling kernel over the conv tile in the scratch buffer (no padding).
 * It reads conv rows other cores wrote, so it runs as a second fork after the first has joined. */
void fn_conv(const fn_conv_args *a) {
    fork_team(im2col_fits(a) ? conv_im2col_rows : conv_rows, a);
    if (!a->pool) return;
    fn_pool_args p = {.in = a->scratch, .out = a->out, .in_h = conv_out_h(a), .in_w = conv_out_w(a),
                      .in_c = a->out_c, .out_h = a->out_h, .out_w = a->out_w, .k_h = a->pool_k_h,
                      .k_w = a->pool_k_w, .s_h = a->pool_s_h, .s_w = a->pool_s_w, .mul = 1,
                      .rq = {.shift = 0, .lo = 0, .hi = 255}};
    fork_team(pool_body, &p);
}

static void add_body(void *arg) {
    const fn_add_args *a = arg;
    uint8_t *l1 = fn_memory(FN_L1);
    uint32_t lo, hi;
    share(a->n, &lo, &hi);
    for (uint32_t i = lo; i < hi; i++)
        l1[a->out + i] = (uint8_t)requantize((int64_t)l1[a->a + i] * a->mul_a + (int64_t)l1[a->b + i] * a->mul_b, &a->rq);
}

void fn_add(const fn_add_args *a) {
    fork_team(add_body, a);
}

static void requant_body(void *arg) {
    const fn_requant_args *a = arg;
    uint8_t *l1 = fn_memory(FN_L1);
    uint32_t lo, hi;
    share(a->n, &lo, &hi);
    for (uint32_t i = lo; i < hi; i++) l1[a->out + i] = (uint8_t)requantize((int64_t)l1[a->in + i] * a->mul + a->add, &a->rq);
}

void fn_requantize(const fn_requant_args *a) {
    fork_team(requant_body, a);
}

/* Split by output neuron: each core reads the whole input and its own weight rows. */
static void linear_body(void *arg) {
    const fn_linear_args *a = arg;
    uint8_t *l1 = fn_memory(FN_L1);
    const uint8_t *x = l1 + a->in;
    const int8_t *w = (const int8_t *)(l1 + a->weights);
    uint32_t lo, hi;
    share(a->out_c, &lo, &hi);
    for (uint32_t o = lo; o < hi; o++) {
        int64_t acc = a->has_bias ? read_int(l1 + a->bias + o * a->param_bytes, a->param_bytes) : 0;
        const int8_t *row = w + o * a->n_in;
        if (a->n_in <= MAX_EXACT_TERMS)
            acc += dot(x, row, a->n_in);
        else
            for (uint32_t i = 0; i < a->n_in; i++) acc += (int64_t)x[i] * row[i];
        if (a->requant)
            l1[a->out + o] = (uint8_t)requantize(acc * a->mul + a->add, &a->rq);
        else
            write_int32(l1 + a->out + 4 * o, acc);
    }
}

void fn_linear(const fn_linear_args *a) {
    fork_team(linear_body, a);
}

uint32_t fn_byte_sum(const uint8_t *p, uint32_t n) {
    uint32_t s = 0;
    for (uint32_t i = 0; i < n; i++) s += p[i];
    return s;
}

/* Feeds a memory's bytes to `eat` in chunks (L3 is not addressable on the chip). */
static uint32_t fold_level(int level, uint32_t offset, uint32_t n, uint32_t acc,
                           uint32_t (*eat)(uint32_t, const uint8_t *, uint32_t)) {
    static uint8_t chunk[256];
    for (uint32_t at = 0; at < n; at += sizeof chunk) {
        uint32_t len = n - at < sizeof chunk ? n - at : (uint32_t)sizeof chunk;
        fn_load(level, offset + at, chunk, len);
        acc = eat(acc, chunk, len);
    }
    return acc;
}

static uint32_t add_bytes(uint32_t acc, const uint8_t *p, uint32_t n) {
    return acc + fn_byte_sum(p, n);
}

/* Bitwise CRC-32 on the reflected polynomial: no table, the checksum is off the hot path. */
static uint32_t crc_bytes(uint32_t crc, const uint8_t *p, uint32_t n) {
    for (uint32_t i = 0; i < n; i++) {
        crc ^= p[i];
        for (int b = 0; b < 8; b++) crc = (crc >> 1) ^ (0xEDB88320u & (0u - (crc & 1u)));
    }
    return crc;
}

uint32_t fn_level_byte_sum(int level, uint32_t offset, uint32_t n) {
    return fold_level(level, offset, n, 0, add_bytes);
}

uint32_t fn_level_crc32(int level, uint32_t offset, uint32_t n) {
    return ~fold_level(level, offset, n, 0xFFFFFFFFu, crc_bytes);
}
