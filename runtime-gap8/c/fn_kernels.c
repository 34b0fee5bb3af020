/* Integer tile kernels on L1 buffers (portable C), each split over the layer's cluster cores. */
#include "fn_runtime.h"

static int64_t requantize(int64_t v, const fn_requant *r) {
    int64_t s = v >> r->shift; /* arithmetic: floor */
    return s < r->lo ? r->lo : (s > r->hi ? r->hi : s);
}

static int64_t read_int(const uint8_t *p, uint32_t width) {
    if (width == 1) return (int8_t)p[0];
    if (width == 4) return (int32_t)((uint32_t)p[0] | (uint32_t)p[1] << 8 | (uint32_t)p[2] << 16 | (uint32_t)p[3] << 24);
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

/* The convolution's output rows, split over the cores (as PULP-NN splits the output height). */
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
                int64_t k = read_int(l1 + a->kappa + co * a->param_bytes, a->param_bytes);
                int64_t l = read_int(l1 + a->lambda + co * a->param_bytes, a->param_bytes);
                dst[(oy * wo + ox) * a->out_c + co] = (uint8_t)requantize(k * acc + l, &a->rq);
            }
        }
    }
}

/* The fused max-pool over the conv tile in the scratch buffer (no padding), split by output row.
 * It reads conv rows other cores wrote, so it runs as a second fork after the first has joined. */
static void pool_rows(void *arg) {
    const fn_conv_args *a = arg;
    uint8_t *l1 = fn_memory(FN_L1);
    const uint8_t *src = l1 + a->scratch;
    uint8_t *out = l1 + a->out;
    uint32_t wo = conv_out_w(a), lo, hi;
    share(a->out_h, &lo, &hi);
    for (uint32_t oy = lo; oy < hi; oy++)
        for (uint32_t ox = 0; ox < a->out_w; ox++)
            for (uint32_t ch = 0; ch < a->out_c; ch++) {
                uint8_t m = 0;
                for (uint32_t ky = 0; ky < a->pool_k_h; ky++)
                    for (uint32_t kx = 0; kx < a->pool_k_w; kx++) {
                        uint32_t r = oy * a->pool_s_h + ky, c = ox * a->pool_s_w + kx;
                        uint8_t v = src[(r * wo + c) * a->out_c + ch];
                        if (v > m) m = v;
                    }
                out[(oy * a->out_w + ox) * a->out_c + ch] = m;
            }
}

void fn_conv(const fn_conv_args *a) {
    fork_team(conv_rows, a);
    if (a->pool) fork_team(pool_rows, a);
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
                int64_t best = 0, sum = 0;
                uint32_t taps = 0;
                for (uint32_t ky = 0; ky < a->k_h; ky++) {
                    int64_t r = (int64_t)(oy * a->s_h + ky) - a->pad_t;
                    if (r < 0 || r >= (int64_t)a->in_h) continue;
                    for (uint32_t kx = 0; kx < a->k_w; kx++) {
                        int64_t c = (int64_t)(ox * a->s_w + kx) - a->pad_l;
                        if (c < 0 || c >= (int64_t)a->in_w) continue;
                        int64_t v = x[((uint32_t)r * a->in_w + (uint32_t)c) * a->in_c + ch];
                        if (v > best) best = v;
                        sum += v;
                        taps++;
                    }
                }
                int64_t y = best;
                if (a->average) {
                    int64_t n = a->count_include_pad ? (int64_t)(a->k_h * a->k_w) : (int64_t)taps;
                    if (n < 1) n = 1;
                    int64_t q = sum * a->mul;
                    int64_t d = q >= 0 ? q / n : -((-q + n - 1) / n); /* floor */
                    y = requantize(d + a->add, &a->rq);
                }
                out[(oy * a->out_w + ox) * a->in_c + ch] = (uint8_t)y;
            }
}

void fn_pool(const fn_pool_args *a) {
    fork_team(pool_body, a);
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
