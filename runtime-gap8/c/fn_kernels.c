/* Integer tile kernels on L1 buffers, each split over the layer's cluster cores. A convolution
 * runs as PULP-NN does: each core gathers two output pixels' receptive fields into its im2col
 * columns, then a 4x2 kernel dots them with four output channels' weight rows at a time, four
 * bytes per step. The 4-byte dot product is XpulpV2's sdotusp4 when built with FN_XPULPV2 (the
 * GAP8 toolchain; network.mk sets it), portable C otherwise: the same loops either way. */
#include <string.h>

#include "fn_runtime.h"

#ifdef FN_XPULPV2
typedef unsigned char fn_v4u __attribute__((vector_size(4), may_alias));
typedef signed char fn_v4s __attribute__((vector_size(4), may_alias));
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

/* The kernels' helpers are inlined into their callers, so that a kernel's arguments, copied to
 * locals at entry, stay in registers (no reloads from L2 between byte stores that may alias). */
#define FN_INLINE static inline __attribute__((always_inline))

/* 4-byte words of L1 buffers: the tiler aligns every L1 buffer to 4 bytes. */
typedef uint32_t fn_word __attribute__((may_alias));
typedef int32_t fn_sword __attribute__((may_alias));

FN_INLINE uint32_t round4(uint32_t n) {
    return (n + 3u) & ~3u;
}

/* One row of n activations against one weight row. */
static int32_t dot(const uint8_t *x, const int8_t *w, uint32_t n) {
    int32_t acc = 0;
    uint32_t i = 0;
    for (; i + 4 <= n; i += 4) DOT4(acc, x + i, w + i);
    for (; i < n; i++) acc += x[i] * w[i];
    return acc;
}

FN_INLINE int64_t requantize(int64_t v, const fn_requant *r) {
    int64_t s = v >> r->shift; /* arithmetic: floor */
    return s < r->lo ? r->lo : (s > r->hi ? r->hi : s);
}

/* A requantization's bounds as 32-bit locals: clamping a 32-bit value to bounds saturated to
 * 32 bits gives what clamping to the wide bounds gives. */
typedef struct {
    uint32_t shift;
    int32_t lo;
    uint32_t range; /* hi - lo */
} fn_rq32;

FN_INLINE fn_rq32 rq32_of(const fn_requant *r) {
    int64_t lo = r->lo < INT32_MIN ? INT32_MIN : (r->lo > INT32_MAX ? INT32_MAX : r->lo);
    int64_t hi = r->hi < lo ? lo : (r->hi > INT32_MAX ? INT32_MAX : r->hi);
    fn_rq32 q = {r->shift, (int32_t)lo, (uint32_t)(hi - lo)};
    return q;
}

/* clamp(v >> shift, lo, hi) in 32 bits: one unsigned compare when v lands inside. */
FN_INLINE int32_t requantize32(int32_t v, fn_rq32 r) {
    int32_t s = v >> r.shift;
    uint32_t d = (uint32_t)s - (uint32_t)r.lo;
    if (d > r.range) s = s < r.lo ? r.lo : (int32_t)((uint32_t)r.lo + r.range);
    return s;
}

/* clamp((k * acc + l) >> shift, lo, hi) with a 64-bit k * acc + l but 32-bit halves, for
 * shifts of 1 to 31: the low word of the shifted value, and its high word only to tell
 * whether it left the 32-bit range (then it saturates by its sign). */
FN_INLINE int32_t requantize_split(int32_t k, int32_t acc, int32_t l, fn_rq32 r) {
    int64_t v = (int64_t)k * acc + l;
    uint32_t lo = (uint32_t)v, hi = (uint32_t)((uint64_t)v >> 32);
    int32_t top = (int32_t)hi >> r.shift;
    int32_t low = (int32_t)((lo >> r.shift) | (hi << (32u - r.shift)));
    if (top != (low >> 31)) return top < 0 ? r.lo : (int32_t)((uint32_t)r.lo + r.range);
    fn_rq32 unshifted = {0, r.lo, r.range};
    return requantize32(low, unshifted);
}

/* A parameter (kappa, lambda, bias) of `width` bytes, little endian. The 4-byte ones are word
 * loads: the tiler aligns every L1 buffer to 4 bytes and L1 is declared as words. */
FN_INLINE int64_t read_int(const uint8_t *p, uint32_t width) {
    if (width == 1) return (int8_t)p[0];
    if (width == 4) return *(const fn_sword *)(const void *)p;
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

FN_INLINE uint32_t conv_out_h(const fn_conv_args *a) {
    return (a->in_h + a->pad_t + a->pad_b - ((a->k_h - 1) * a->d_h + 1)) / a->s_h + 1;
}

FN_INLINE uint32_t conv_out_w(const fn_conv_args *a) {
    return (a->in_w + a->pad_l + a->pad_r - ((a->k_w - 1) * a->d_w + 1)) / a->s_w + 1;
}

/* Taps of one output pixel (one group), and the same rounded up to whole words. */
FN_INLINE uint32_t conv_taps(const fn_conv_args *a) {
    return a->k_h * a->k_w * a->in_c;
}

/* n bytes from s to d: as words when both ends and the length allow, else bytes. */
FN_INLINE void copy_run(uint8_t *restrict d, const uint8_t *restrict s, uint32_t n) {
    if ((((uintptr_t)d | (uintptr_t)s | n) & 3u) == 0) {
        fn_word *dw = (fn_word *)(void *)d;
        const fn_word *sw = (const fn_word *)(const void *)s;
        for (uint32_t i = 0; i < n / 4; i++) dw[i] = sw[i];
        return;
    }
    for (uint32_t i = 0; i < n; i++) d[i] = s[i];
}

FN_INLINE void zero_run(uint8_t *d, uint32_t n) {
    for (uint32_t i = 0; i < n; i++) d[i] = 0;
}

/* Output pixel (oy, ox)'s receptive field as one column of n4 bytes, HWC order like a weight
 * row; taps in the padding and the column's tail past n taps are zeros. */
static void im2col(const fn_conv_args *a, const uint8_t *x, uint32_t oy, uint32_t ox, uint8_t *col, uint32_t n4) {
    uint32_t row = a->k_w * a->in_c;
    int32_t c0 = (int32_t)(ox * a->s_w) - (int32_t)a->pad_l, c1 = c0 + (int32_t)((a->k_w - 1) * a->d_w);
    int inside_w = a->d_w == 1 && c0 >= 0 && c1 < (int32_t)a->in_w;
    uint8_t *start = col;
    for (uint32_t ky = 0; ky < a->k_h; ky++) {
        int32_t r = (int32_t)(oy * a->s_h + ky * a->d_h) - (int32_t)a->pad_t;
        int inside_h = r >= 0 && r < (int32_t)a->in_h;
        /* Inside the tile and undilated, a kernel row is one contiguous run of the input. */
        if (inside_w && inside_h) {
            copy_run(col, x + ((uint32_t)r * a->in_w + (uint32_t)c0) * a->in_c, row);
            col += row;
            continue;
        }
        for (uint32_t kx = 0; kx < a->k_w; kx++, col += a->in_c) {
            int32_t c = (int32_t)(ox * a->s_w + kx * a->d_w) - (int32_t)a->pad_l;
            if (!inside_h || c < 0 || c >= (int32_t)a->in_w)
                zero_run(col, a->in_c);
            else
                copy_run(col, x + ((uint32_t)r * a->in_w + (uint32_t)c) * a->in_c, a->in_c);
        }
    }
    zero_run(col, n4 - (uint32_t)(col - start));
}

/* PULP-NN's 4x2 kernel: columns p and q (n4 bytes, a multiple of 4) against the weight rows
 * w, w + stride, w + 2 stride, w + 3 stride. Pointer walks only, so the loop body is the loads
 * and the dot products; on XpulpV2 two words per pass. */
FN_INLINE void dot_4x2(const uint8_t *p, const uint8_t *q, const int8_t *w, uint32_t stride, uint32_t n4,
                       int32_t acc[8]) {
    const int8_t *w0 = w, *w1 = w + stride, *w2 = w1 + stride, *w3 = w2 + stride;
    const uint8_t *end = p + n4;
    int32_t s0 = 0, s1 = 0, s2 = 0, s3 = 0, t0 = 0, t1 = 0, t2 = 0, t3 = 0;
#ifdef FN_XPULPV2
    for (; p + 8 <= end; p += 8, q += 8, w0 += 8, w1 += 8, w2 += 8, w3 += 8) {
        DOT4(s0, p, w0), DOT4(s1, p, w1), DOT4(s2, p, w2), DOT4(s3, p, w3);
        DOT4(t0, q, w0), DOT4(t1, q, w1), DOT4(t2, q, w2), DOT4(t3, q, w3);
        DOT4(s0, p + 4, w0 + 4), DOT4(s1, p + 4, w1 + 4), DOT4(s2, p + 4, w2 + 4), DOT4(s3, p + 4, w3 + 4);
        DOT4(t0, q + 4, w0 + 4), DOT4(t1, q + 4, w1 + 4), DOT4(t2, q + 4, w2 + 4), DOT4(t3, q + 4, w3 + 4);
    }
    if (p < end) {
        DOT4(s0, p, w0), DOT4(s1, p, w1), DOT4(s2, p, w2), DOT4(s3, p, w3);
        DOT4(t0, q, w0), DOT4(t1, q, w1), DOT4(t2, q, w2), DOT4(t3, q, w3);
    }
#else
    /* Byte products, each activation and weight loaded once per 8 MACs. */
    for (; p < end; p += 4, q += 4, w0 += 4, w1 += 4, w2 += 4, w3 += 4) {
        for (int b = 0; b < 4; b++) {
            int32_t x = p[b], y = q[b], a0 = w0[b], a1 = w1[b], a2 = w2[b], a3 = w3[b];
            s0 += x * a0, s1 += x * a1, s2 += x * a2, s3 += x * a3;
            t0 += y * a0, t1 += y * a1, t2 += y * a2, t3 += y * a3;
        }
    }
#endif
    acc[0] = s0, acc[1] = s1, acc[2] = s2, acc[3] = s3, acc[4] = t0, acc[5] = t1, acc[6] = t2, acc[7] = t3;
}

/* The weights the im2col kernel reads: in place when a row is whole words, else a copy with
 * every row padded to whole words, after the cores' columns in the im2col buffer. */
FN_INLINE uint32_t packed_weights(const fn_conv_args *a, uint32_t n4) {
    return a->im2col + team * 2 * n4;
}

static void repack_weights(void *arg) {
    const fn_conv_args a = *(const fn_conv_args *)arg;
    uint8_t *l1 = fn_memory(FN_L1);
    uint32_t n = conv_taps(&a), n4 = round4(n), lo, hi;
    const uint8_t *src = l1 + a.weights;
    uint8_t *dst = l1 + packed_weights(&a, n4);
    share(a.out_c, &lo, &hi);
    for (uint32_t co = lo; co < hi; co++) {
        copy_run(dst + co * n4, src + co * n, n);
        zero_run(dst + co * n4 + n, n4 - n);
    }
}

/* How a conv's batch-norm and requantization run, chosen once per call: in 32 bits when the plan proved
 * kappa * acc + lambda fits; with 32-bit halves of the 64-bit value for word parameters and
 * shifts of 1 to 31; in 64-bit arithmetic otherwise. */
enum { RQ_NARROW, RQ_SPLIT, RQ_WIDE };

/* A dense convolution (one group) by im2col + 4x2 kernel, split over the cores as the plan says. */
FN_INLINE void conv_im2col(const fn_conv_args *args, int mode) {
    const fn_conv_args a = *args; /* one read of the L2 arguments */
    uint8_t *l1 = fn_memory(FN_L1);
    const uint8_t *x = l1 + a.in;
    uint32_t n = conv_taps(&a), n4 = round4(n), ho = conv_out_h(&a), wo = conv_out_w(&a), oc = a.out_c, lo, hi;
    const int8_t *w = (const int8_t *)(l1 + (n == n4 ? a.weights : packed_weights(&a, n4)));
    uint8_t *dst = l1 + (a.pool ? a.scratch : a.out);
    uint8_t *p = l1 + a.im2col + fn_core_id() * 2 * n4, *q = p + n4;
    const uint8_t *kap = l1 + a.kappa, *lam = l1 + a.lambda;
    const fn_sword *k32 = (const fn_sword *)(const void *)kap, *l32 = (const fn_sword *)(const void *)lam;
    uint32_t pb = a.param_bytes;
    fn_rq32 r32 = rq32_of(&a.rq);
    /* This core's pixels [first, last) (row-major) and channels [c_lo, c_hi): a run of pixel
     * pairs, or (split_channels) a run of 4-channel blocks of every pixel. */
    uint32_t pixels = ho * wo, first = 0, last = pixels, c_lo = 0, c_hi = oc;
    if (a.split_channels) {
        share((oc + 3) / 4, &c_lo, &c_hi);
        c_lo *= 4, c_hi = c_hi * 4 < oc ? c_hi * 4 : oc;
        if (c_lo >= c_hi) last = 0;
    } else {
        share((pixels + 1) / 2, &lo, &hi);
        first = 2 * lo, last = 2 * hi < pixels ? 2 * hi : pixels;
    }
    uint32_t oy = wo ? first / wo : 0, ox = wo ? first % wo : 0;
    for (uint32_t i = first; i < last; i += 2) {
        /* The pair's second pixel may start the next row. */
        uint32_t oy2 = oy, ox2 = ox + 1;
        if (ox2 == wo) ox2 = 0, oy2++;
        int two = i + 1 < last;
        im2col(&a, x, oy, ox, p, n4);
        if (two) im2col(&a, x, oy2, ox2, q, n4);
        oy = oy2, ox = ox2 + 1;
        if (ox == wo) ox = 0, oy++;
        {
            const uint8_t *second = two ? q : p;
            uint8_t *out = dst + i * oc;
            for (uint32_t co = c_lo; co < c_hi; co += 4) {
                int32_t acc[8];
                uint32_t group = c_hi - co < 4 ? c_hi - co : 4;
                if (group == 4) {
                    dot_4x2(p, second, w + co * n4, n4, n4, acc);
                } else {
                    for (uint32_t j = 0; j < group; j++) {
                        acc[j] = dot(p, w + (co + j) * n4, n4);
                        acc[4 + j] = dot(second, w + (co + j) * n4, n4);
                    }
                }
                for (uint32_t j = 0; j < group; j++) {
                    uint32_t c = co + j;
                    if (mode == RQ_NARROW) {
                        int32_t kj = k32[c], lj = l32[c];
                        out[c] = (uint8_t)requantize32((int32_t)((uint32_t)kj * (uint32_t)acc[j] + (uint32_t)lj), r32);
                        if (two)
                            out[oc + c] =
                                (uint8_t)requantize32((int32_t)((uint32_t)kj * (uint32_t)acc[4 + j] + (uint32_t)lj), r32);
                    } else if (mode == RQ_SPLIT) {
                        int32_t kj = k32[c], lj = l32[c];
                        out[c] = (uint8_t)requantize_split(kj, acc[j], lj, r32);
                        if (two) out[oc + c] = (uint8_t)requantize_split(kj, acc[4 + j], lj, r32);
                    } else {
                        int64_t kj = read_int(kap + c * pb, pb), lj = read_int(lam + c * pb, pb);
                        out[c] = (uint8_t)requantize(kj * acc[j] + lj, &a.rq);
                        if (two) out[oc + c] = (uint8_t)requantize(kj * acc[4 + j] + lj, &a.rq);
                    }
                }
            }
        }
    }
}

static void conv_im2col_body(void *arg) {
    const fn_conv_args *a = arg;
    int mode = a->param_bytes != 4                        ? RQ_WIDE
               : a->narrow                                ? RQ_NARROW
               : a->rq.shift >= 1 && a->rq.shift <= 31 ? RQ_SPLIT
                                                          : RQ_WIDE;
    conv_im2col(a, mode);
}

/* Whether the im2col path applies: one group, the plan's buffer holds two word-padded columns
 * per core (and the padded weights when rows are not whole words), and 32-bit sums are exact. */
static int im2col_fits(const fn_conv_args *a) {
    uint32_t n = conv_taps(a), n4 = round4(n);
    uint32_t need = team * 2 * n4 + (n == n4 ? 0 : a->out_c * n4);
    return !a->depthwise && a->cin_g == a->in_c && a->im2col_bytes >= need && n <= MAX_EXACT_TERMS;
}

/* Direct loops for what im2col does not cover (depthwise, grouped), split by output rows. */
static void conv_rows(void *arg) {
    const fn_conv_args a = *(const fn_conv_args *)arg;
    uint8_t *l1 = fn_memory(FN_L1);
    const uint8_t *x = l1 + a.in;
    const int8_t *w = (const int8_t *)(l1 + a.weights);
    const uint8_t *kap = l1 + a.kappa, *lam = l1 + a.lambda;
    uint32_t ho = conv_out_h(&a), wo = conv_out_w(&a), pb = a.param_bytes, lo, hi;
    uint8_t *dst = l1 + (a.pool ? a.scratch : a.out);
    share(ho, &lo, &hi);
    for (uint32_t oy = lo; oy < hi; oy++) {
        for (uint32_t ox = 0; ox < wo; ox++) {
            for (uint32_t co = 0; co < a.out_c; co++) {
                uint32_t ci_base = a.depthwise ? co : ((a.out_c0 + co) / a.cout_g) * a.cin_g;
                int64_t acc = 0;
                for (uint32_t ky = 0; ky < a.k_h; ky++) {
                    int32_t r = (int32_t)(oy * a.s_h + ky * a.d_h) - (int32_t)a.pad_t;
                    if (r < 0 || r >= (int32_t)a.in_h) continue;
                    for (uint32_t kx = 0; kx < a.k_w; kx++) {
                        int32_t c = (int32_t)(ox * a.s_w + kx * a.d_w) - (int32_t)a.pad_l;
                        if (c < 0 || c >= (int32_t)a.in_w) continue;
                        const uint8_t *px = x + ((uint32_t)r * a.in_w + (uint32_t)c) * a.in_c + ci_base;
                        const int8_t *pwt = w + ((co * a.k_h + ky) * a.k_w + kx) * a.cin_g;
                        for (uint32_t ci = 0; ci < a.cin_g; ci++) acc += (int64_t)px[ci] * pwt[ci];
                    }
                }
                int64_t v = read_int(kap + co * pb, pb) * acc + read_int(lam + co * pb, pb);
                dst[(oy * wo + ox) * a.out_c + co] = (uint8_t)requantize(v, &a.rq);
            }
        }
    }
}

/* A max-pool without padding: every window inside the tile, no per-tap bounds tests; on
 * XpulpV2 four channels per word when the rows are whole words. */
FN_INLINE void max_pool_inside(const fn_pool_args *a, const uint8_t *x, uint8_t *out, uint32_t lo, uint32_t hi) {
    uint32_t c = a->in_c, row = a->in_w * c, kh = a->k_h, kw = a->k_w;
#ifdef FN_XPULPV2
    if ((c & 3u) == 0 && (((uintptr_t)x | (uintptr_t)out) & 3u) == 0) {
        for (uint32_t oy = lo; oy < hi; oy++)
            for (uint32_t ox = 0; ox < a->out_w; ox++) {
                const uint8_t *win = x + oy * a->s_h * row + ox * a->s_w * c;
                fn_word *o = (fn_word *)(void *)(out + (oy * a->out_w + ox) * c);
                for (uint32_t ch = 0; ch < c; ch += 4) {
                    fn_v4u m = *(const fn_v4u *)(const void *)(win + ch);
                    for (uint32_t ky = 0; ky < kh; ky++)
                        for (uint32_t kx = 0; kx < kw; kx++)
                            m = __builtin_pulp_maxu4(m, *(const fn_v4u *)(const void *)(win + ky * row + kx * c + ch));
                    o[ch / 4] = *(const fn_word *)(const void *)&m;
                }
            }
        return;
    }
#endif
    for (uint32_t oy = lo; oy < hi; oy++)
        for (uint32_t ox = 0; ox < a->out_w; ox++) {
            const uint8_t *win = x + oy * a->s_h * row + ox * a->s_w * c;
            uint8_t *o = out + (oy * a->out_w + ox) * c;
            for (uint32_t ch = 0; ch < c; ch++) {
                uint32_t m = 0;
                for (uint32_t ky = 0; ky < kh; ky++)
                    for (uint32_t kx = 0; kx < kw; kx++) {
                        uint32_t v = win[ky * row + kx * c + ch];
                        m = v > m ? v : m;
                    }
                o[ch] = (uint8_t)m;
            }
        }
}

static void pool_body(void *arg) {
    const fn_pool_args a = *(const fn_pool_args *)arg;
    uint8_t *l1 = fn_memory(FN_L1);
    const uint8_t *x = l1 + a.in;
    uint8_t *out = l1 + a.out;
    uint32_t lo, hi;
    share(a.out_h, &lo, &hi);
    if (!a.average && (a.pad_t | a.pad_l | a.pad_b | a.pad_r) == 0) {
        max_pool_inside(&a, x, out, lo, hi);
        return;
    }
    for (uint32_t oy = lo; oy < hi; oy++)
        for (uint32_t ox = 0; ox < a.out_w; ox++)
            for (uint32_t ch = 0; ch < a.in_c; ch++) {
                /* 32-bit window arithmetic: a tile's coordinates and a window's byte sum fit. */
                uint32_t best = 0, sum = 0, taps = 0;
                for (uint32_t ky = 0; ky < a.k_h; ky++) {
                    int32_t r = (int32_t)(oy * a.s_h + ky) - (int32_t)a.pad_t;
                    if (r < 0 || r >= (int32_t)a.in_h) continue;
                    for (uint32_t kx = 0; kx < a.k_w; kx++) {
                        int32_t c = (int32_t)(ox * a.s_w + kx) - (int32_t)a.pad_l;
                        if (c < 0 || c >= (int32_t)a.in_w) continue;
                        uint32_t v = x[((uint32_t)r * a.in_w + (uint32_t)c) * a.in_c + ch];
                        if (v > best) best = v;
                        sum += v;
                        taps++;
                    }
                }
                int64_t y = best;
                if (a.average) {
                    int64_t n = a.count_include_pad ? (int64_t)(a.k_h * a.k_w) : (int64_t)taps;
                    if (n < 1) n = 1;
                    int64_t qv = (int64_t)sum * a.mul;
                    int64_t d = qv >= 0 ? qv / n : -((-qv + n - 1) / n); /* floor */
                    y = requantize(d + a.add, &a.rq);
                }
                out[(oy * a.out_w + ox) * a.in_c + ch] = (uint8_t)y;
            }
}

void fn_pool(const fn_pool_args *a) {
    fork_team(pool_body, a);
}

/* A fused max-pool is the pooling kernel over the conv tile in the scratch buffer (no padding).
 * It reads conv rows other cores wrote, so it runs as a second fork after the first has joined;
 * so does the im2col kernel after the cores have padded the weight rows. */
void fn_conv(const fn_conv_args *a) {
    if (im2col_fits(a)) {
        uint32_t n = conv_taps(a);
        if (n != round4(n)) fork_team(repack_weights, a);
        fork_team(conv_im2col_body, a);
    } else {
        fork_team(conv_rows, a);
    }
    if (!a->pool) return;
    fn_pool_args p = {.in = a->scratch, .out = a->out, .in_h = conv_out_h(a), .in_w = conv_out_w(a),
                      .in_c = a->out_c, .out_h = a->out_h, .out_w = a->out_w, .k_h = a->pool_k_h,
                      .k_w = a->pool_k_w, .s_h = a->pool_s_h, .s_w = a->pool_s_w, .mul = 1,
                      .rq = {.shift = 0, .lo = 0, .hi = 255}};
    fork_team(pool_body, &p);
}

static void add_body(void *arg) {
    const fn_add_args a = *(const fn_add_args *)arg;
    uint8_t *l1 = fn_memory(FN_L1);
    const uint8_t *x = l1 + a.a, *y = l1 + a.b;
    uint8_t *out = l1 + a.out;
    uint32_t lo, hi;
    share(a.n, &lo, &hi);
    for (uint32_t i = lo; i < hi; i++) out[i] = (uint8_t)requantize((int64_t)x[i] * a.mul_a + (int64_t)y[i] * a.mul_b, &a.rq);
}

void fn_add(const fn_add_args *a) {
    fork_team(add_body, a);
}

static void requant_body(void *arg) {
    const fn_requant_args a = *(const fn_requant_args *)arg;
    uint8_t *l1 = fn_memory(FN_L1);
    const uint8_t *x = l1 + a.in;
    uint8_t *out = l1 + a.out;
    uint32_t lo, hi;
    share(a.n, &lo, &hi);
    for (uint32_t i = lo; i < hi; i++) out[i] = (uint8_t)requantize((int64_t)x[i] * a.mul + a.add, &a.rq);
}

void fn_requantize(const fn_requant_args *a) {
    fork_team(requant_body, a);
}

/* Split by output neuron: each core reads the whole input and its own weight rows. */
static void linear_body(void *arg) {
    const fn_linear_args a = *(const fn_linear_args *)arg;
    uint8_t *l1 = fn_memory(FN_L1);
    const uint8_t *x = l1 + a.in;
    const int8_t *w = (const int8_t *)(l1 + a.weights);
    uint8_t *out = l1 + a.out;
    uint32_t lo, hi;
    share(a.out_c, &lo, &hi);
    for (uint32_t o = lo; o < hi; o++) {
        int64_t acc = a.has_bias ? read_int(l1 + a.bias + o * a.param_bytes, a.param_bytes) : 0;
        const int8_t *row = w + o * a.n_in;
        if (a.n_in <= MAX_EXACT_TERMS)
            acc += dot(x, row, a.n_in);
        else
            for (uint32_t i = 0; i < a.n_in; i++) acc += (int64_t)x[i] * row[i];
        if (a.requant)
            out[o] = (uint8_t)requantize(acc * a.mul + a.add, &a.rq);
        else
            write_int32(out + 4 * o, acc);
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
