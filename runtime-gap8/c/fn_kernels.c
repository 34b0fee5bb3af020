/* Integer tile kernels on L1 buffers, each split over the layer's cluster cores. A convolution
 * runs as PULP-NN does: each core gathers two output pixels' receptive fields into its im2col
 * columns, then a 4x2 kernel dots them with four output channels' weight rows at a time, four
 * bytes per step. The 4-byte dot product is XpulpV2's sdotusp4 when built with FN_XPULPV2 (the
 * GAP8 toolchain; network.mk sets it), portable C otherwise; on the chip the inner loops are
 * hardware loops of post-increment loads. A fused 2x2/2 max-pool is taken on the accumulators
 * (one requantization per pooled output): on the chip a 4x4 kernel over the window's four
 * columns, on cores without SIMD (the host, rv32imac) a direct 4-pixel x 4-channel kernel for
 * one-channel 5x5/2 first layers; those cores also take a lone last pixel with a 4x1 kernel.
 * Every path gives the same bits. */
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

/* clamp(v >> shift, lo, hi) in 32 bits: one unsigned compare when v lands inside; on XpulpV2
 * one p.clipur when lo is 0 (a ReLU's clip). */
FN_INLINE int32_t requantize32(int32_t v, fn_rq32 r) {
    int32_t s = v >> r.shift;
#ifdef FN_XPULPV2
    if (r.lo == 0) return __builtin_pulp_clipu_r(s, (int32_t)r.range);
#endif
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

#if defined(FN_XPULPV2) && defined(__riscv)
/* n words from s to d (either may be misaligned: the cores take a misaligned word in two
 * accesses) in a hardware loop of post-increment loads and stores, two words a pass so that
 * no store waits for its load; no branch per word. */
FN_INLINE void copy_words(uint8_t *d, const uint8_t *s, uint32_t n) {
    uint32_t a, b, pairs = n / 2;
    if (pairs)
        __asm__ volatile("lp.setup x0, %[n], 1f\n\t"
                         "p.lw %[a], 4(%[s]!)\n\tp.lw %[b], 4(%[s]!)\n\tp.sw %[a], 4(%[d]!)\n\t"
                         "1: p.sw %[b], 4(%[d]!)\n\t"
                         : [s] "+r"(s), [d] "+r"(d), [a] "=&r"(a), [b] "=&r"(b)
                         : [n] "r"(pairs)
                         : "memory");
    if (n & 1u) {
        __asm__ volatile("lw %0, 0(%1)" : "=r"(a) : "r"(s) : "memory");
        __asm__ volatile("sw %0, 0(%1)" : : "r"(a), "r"(d) : "memory");
    }
}

/* n zero words at d (aligned), a hardware loop of post-increment stores. */
FN_INLINE void zero_words(uint8_t *d, uint32_t n) {
    if (n) __asm__ volatile("lp.setup x0, %[n], 1f\n\t1: p.sw zero, 4(%[d]!)\n\t" : [d] "+r"(d) : [n] "r"(n) : "memory");
}
#endif

/* n bytes from s to d: as words when both ends and the length allow, else bytes. On the chip
 * a core loads and stores misaligned words in two accesses, so every run goes a word at a
 * time there (the asm keeps the compiler from splitting them), then its last bytes. */
FN_INLINE void copy_run(uint8_t *restrict d, const uint8_t *restrict s, uint32_t n) {
#if defined(FN_XPULPV2) && defined(__riscv)
    copy_words(d, s, n / 4);
    for (uint32_t i = n & ~3u; i < n; i++) d[i] = s[i];
#else
    if ((((uintptr_t)d | (uintptr_t)s | n) & 3u) == 0) {
        fn_word *dw = (fn_word *)(void *)d;
        const fn_word *sw = (const fn_word *)(const void *)s;
        for (uint32_t i = 0; i < n / 4; i++) dw[i] = sw[i];
        return;
    }
    for (uint32_t i = 0; i < n; i++) d[i] = s[i];
#endif
}

FN_INLINE void zero_run(uint8_t *d, uint32_t n) {
    uint32_t i = 0;
    if ((((uintptr_t)d | n) & 3u) == 0) {
#if defined(FN_XPULPV2) && defined(__riscv)
        zero_words(d, n / 4);
        return;
#else
        for (; i < n; i += 4) *(fn_word *)(void *)(d + i) = 0;
#endif
    }
    for (; i < n; i++) d[i] = 0;
}

/* Output pixel (oy, ox)'s receptive field as one column of n4 bytes, HWC order like a weight
 * row; taps in the padding and the column's tail past n taps are zeros. The general path: the
 * conv loop copies windows wholly inside the tile itself (column_inside). */
static void im2col(const fn_conv_args *a, const uint8_t *x, uint32_t oy, uint32_t ox, uint8_t *col, uint32_t n4) {
    uint32_t row = a->k_w * a->in_c;
    int32_t c0 = (int32_t)(ox * a->s_w) - (int32_t)a->pad_l;
    /* Undilated, a kernel row's taps inside the tile are one run [kx_lo, kx_hi) of the input. */
    uint32_t kx_lo = 0, kx_hi = a->k_w;
    if (a->d_w == 1) {
        kx_lo = c0 < 0 ? (uint32_t)-c0 : 0;
        int32_t past = c0 + (int32_t)a->k_w - (int32_t)a->in_w;
        kx_hi = past > 0 ? ((uint32_t)past >= a->k_w ? 0 : a->k_w - (uint32_t)past) : a->k_w;
        if (kx_hi < kx_lo) kx_hi = kx_lo;
    }
    uint8_t *start = col;
    for (uint32_t ky = 0; ky < a->k_h; ky++, col += row) {
        int32_t r = (int32_t)(oy * a->s_h + ky * a->d_h) - (int32_t)a->pad_t;
        if (r < 0 || r >= (int32_t)a->in_h) {
            zero_run(col, row);
            continue;
        }
        const uint8_t *src = x + (uint32_t)r * a->in_w * a->in_c;
        if (a->d_w == 1) {
            zero_run(col, kx_lo * a->in_c);
            copy_run(col + kx_lo * a->in_c, src + (uint32_t)(c0 + (int32_t)kx_lo) * a->in_c, (kx_hi - kx_lo) * a->in_c);
            zero_run(col + kx_hi * a->in_c, (a->k_w - kx_hi) * a->in_c);
            continue;
        }
        for (uint32_t kx = 0; kx < a->k_w; kx++) {
            int32_t c = c0 + (int32_t)(kx * a->d_w);
            if (c < 0 || c >= (int32_t)a->in_w)
                zero_run(col + kx * a->in_c, a->in_c);
            else
                copy_run(col + kx * a->in_c, src + (uint32_t)c * a->in_c, a->in_c);
        }
    }
    zero_run(col, n4 - (uint32_t)(col - start));
}

/* Which output pixels' windows lie wholly inside the tile: oy in [oy_lo, oy_hi], ox in
 * [ox_lo, ox_hi] (empty when lo > hi); with the input's row bytes, a kernel row's bytes and the
 * input bytes between kernel rows. */
typedef struct {
    uint32_t oy_lo, oy_hi, ox_lo, ox_hi, in_row, row, stride;
} window_geometry;

FN_INLINE uint32_t first_inside(uint32_t pad, uint32_t s) {
    return (pad + s - 1) / s;
}

/* The last output index whose window [o * s - pad, o * s - pad + span] ends inside n, or
 * none (returns 0 with *ok = 0). */
FN_INLINE uint32_t last_inside(uint32_t n, uint32_t pad, uint32_t span, uint32_t s, int *ok) {
    *ok = n + pad > span;
    return *ok ? (n + pad - span - 1) / s : 0;
}

FN_INLINE window_geometry geometry_of(const fn_conv_args *a) {
    window_geometry g;
    int ok_h, ok_w;
    g.oy_lo = first_inside(a->pad_t, a->s_h);
    g.oy_hi = last_inside(a->in_h, a->pad_t, (a->k_h - 1) * a->d_h, a->s_h, &ok_h);
    g.ox_lo = first_inside(a->pad_l, a->s_w);
    g.ox_hi = last_inside(a->in_w, a->pad_l, (a->k_w - 1) * a->d_w, a->s_w, &ok_w);
    /* Dilated rows are not one run: those windows take the general path. */
    if (!ok_h || !ok_w || a->d_w != 1) g.oy_lo = 1, g.oy_hi = 0;
    g.in_row = a->in_w * a->in_c, g.row = a->k_w * a->in_c, g.stride = a->d_h * g.in_row;
    return g;
}

FN_INLINE int inside(const window_geometry *g, uint32_t oy, uint32_t ox) {
    return oy >= g->oy_lo && oy <= g->oy_hi && ox >= g->ox_lo && ox <= g->ox_hi;
}

/* A window wholly inside the tile as one column: `rows` runs of `row` bytes, `stride` apart in
 * the input; the tail past the taps zeroed. Inlined in the conv loop: no call, no tests per
 * row beyond the run copy. */
FN_INLINE void column_inside(uint8_t *restrict col, const uint8_t *restrict src, uint32_t rows, uint32_t row,
                             uint32_t stride, uint32_t n4) {
    /* The tail (under a word) first, as a zero word the runs then partly overwrite. */
    *(fn_word *)(void *)(col + n4 - 4) = 0;
#if defined(FN_XPULPV2) && defined(__riscv)
    /* Short runs (one or two input channels): a misaligned word and single bytes, no tests. */
    if (row >= 4 && row < 8) {
        for (uint32_t ky = 0; ky < rows; ky++, src += stride, col += row) {
            uint32_t v;
            __asm__ volatile("lw %0, 0(%1)" : "=r"(v) : "r"(src) : "memory");
            __asm__ volatile("sw %0, 0(%1)" : : "r"(v), "r"(col) : "memory");
            for (uint32_t b = 4; b < row; b++) col[b] = src[b];
        }
        return;
    }
#endif
    for (uint32_t ky = 0; ky < rows; ky++, src += stride, col += row) copy_run(col, src, row);
}

/* PULP-NN's 4x2 kernel: columns p and q (n4 bytes, a multiple of 4) against the weight rows
 * w, w + stride, w + 2 stride, w + 3 stride. Pointer walks only, so the loop body is the loads
 * and the dot products; on XpulpV2 two words per pass. */
FN_INLINE void dot_4x2(const uint8_t *p, const uint8_t *q, const int8_t *w, uint32_t stride, uint32_t n4,
                       int32_t acc[8]) {
    const int8_t *w0 = w, *w1 = w + stride, *w2 = w1 + stride, *w3 = w2 + stride;
    const uint8_t *end = p + n4;
    int32_t s0 = 0, s1 = 0, s2 = 0, s3 = 0, t0 = 0, t1 = 0, t2 = 0, t3 = 0;
#if defined(FN_XPULPV2) && defined(__riscv)
    /* On the chip: four words a pass with post-increment loads (p.lw), which the GAP8 cores have
     * and a compiler without the Xpulp extensions would not use: 24 loads and 32 dot products
     * per 128 MACs, no address arithmetic. */
    /* The six loaded words in fixed temporaries (t0-t2, t4-t6): the accumulators and
     * pointers alone use up GCC's 30 asm operands. */
#define FN_WORD_4X2_LOADS                                                                            \
    "p.lw t0, 4(%[p]!)\n\tp.lw t1, 4(%[q]!)\n\tp.lw t2, 4(%[w0]!)\n\tp.lw t4, 4(%[w1]!)\n\t"          \
    "p.lw t5, 4(%[w2]!)\n\tp.lw t6, 4(%[w3]!)\n\t"
#define FN_WORD_4X2_DOTS                                                                             \
    "pv.sdotusp.b %[s0], t0, t2\n\tpv.sdotusp.b %[s1], t0, t4\n\t"                                      \
    "pv.sdotusp.b %[s2], t0, t5\n\tpv.sdotusp.b %[s3], t0, t6\n\t"                                      \
    "pv.sdotusp.b %[t0], t1, t2\n\tpv.sdotusp.b %[t1], t1, t4\n\t"                                      \
    "pv.sdotusp.b %[t2], t1, t5\n\t"
#define FN_WORD_4X2 FN_WORD_4X2_LOADS FN_WORD_4X2_DOTS "pv.sdotusp.b %[t3], t1, t6\n\t"
/* The loop's last word: its last instruction ends the hardware loop (label 1). */
#define FN_LAST_WORD_4X2 FN_WORD_4X2_LOADS FN_WORD_4X2_DOTS "1: pv.sdotusp.b %[t3], t1, t6\n\t"
    /* Four words a pass in a hardware loop (lp.setup: no branch, no counter), then the last
     * one to three words a word a pass. */
    uint32_t quads = n4 / 16, rest = (n4 / 4) & 3u;
    if (quads) {
        __asm__ volatile("lp.setup x0, %[n], 1f\n\t" FN_WORD_4X2 FN_WORD_4X2 FN_WORD_4X2 FN_LAST_WORD_4X2
                         : [p] "+r"(p), [q] "+r"(q), [w0] "+r"(w0), [w1] "+r"(w1), [w2] "+r"(w2), [w3] "+r"(w3),
                           [s0] "+r"(s0), [s1] "+r"(s1), [s2] "+r"(s2), [s3] "+r"(s3), [t0] "+r"(t0),
                           [t1] "+r"(t1), [t2] "+r"(t2), [t3] "+r"(t3)
                         : [n] "r"(quads)
                         : "t0", "t1", "t2", "t4", "t5", "t6", "memory");
    }
    if (rest) {
        __asm__ volatile("lp.setup x0, %[n], 1f\n\t" FN_LAST_WORD_4X2
                         : [p] "+r"(p), [q] "+r"(q), [w0] "+r"(w0), [w1] "+r"(w1), [w2] "+r"(w2), [w3] "+r"(w3),
                           [s0] "+r"(s0), [s1] "+r"(s1), [s2] "+r"(s2), [s3] "+r"(s3), [t0] "+r"(t0),
                           [t1] "+r"(t1), [t2] "+r"(t2), [t3] "+r"(t3)
                         : [n] "r"(rest)
                         : "t0", "t1", "t2", "t4", "t5", "t6", "memory");
    }
    (void)end;
#undef FN_LAST_WORD_4X2
#undef FN_WORD_4X2_DOTS
#undef FN_WORD_4X2_LOADS
#undef FN_WORD_4X2
#elif defined(FN_XPULPV2)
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
    /* Byte products, each activation and weight loaded once per 8 MACs; the word's four bytes
     * written out, so they are loads at fixed offsets from pointers that step once a word. */
#define FN_BYTE_4X2(b)                                                                                 \
    do {                                                                                                \
        int32_t x = p[b], y = q[b], a0 = w0[b], a1 = w1[b], a2 = w2[b], a3 = w3[b];                   \
        s0 += x * a0, s1 += x * a1, s2 += x * a2, s3 += x * a3;                                         \
        t0 += y * a0, t1 += y * a1, t2 += y * a2, t3 += y * a3;                                         \
    } while (0)
    /* An empty asm between the bytes keeps the compiler from hoisting all 24 loads (and spilling
     * the accumulators to make room for them). */
#define FN_NEXT_BYTE() __asm__ volatile("" ::: "memory")
    /* One word's four bytes at offset o of every pointer. */
#define FN_WORD_4X2(o)                                                                                 \
    do {                                                                                                \
        FN_BYTE_4X2(o);                                                                                 \
        FN_NEXT_BYTE();                                                                                 \
        FN_BYTE_4X2((o) + 1);                                                                           \
        FN_NEXT_BYTE();                                                                                 \
        FN_BYTE_4X2((o) + 2);                                                                           \
        FN_NEXT_BYTE();                                                                                 \
        FN_BYTE_4X2((o) + 3);                                                                           \
    } while (0)
    /* Two words a pass (the pointer steps shared by 64 MACs), then the odd word. */
    for (; p + 8 <= end; p += 8, q += 8, w0 += 8, w1 += 8, w2 += 8, w3 += 8) {
        FN_WORD_4X2(0);
        FN_NEXT_BYTE();
        FN_WORD_4X2(4);
    }
    if (p < end) FN_WORD_4X2(0);
#undef FN_WORD_4X2
#undef FN_NEXT_BYTE
#undef FN_BYTE_4X2
#endif
    acc[0] = s0, acc[1] = s1, acc[2] = s2, acc[3] = s3, acc[4] = t0, acc[5] = t1, acc[6] = t2, acc[7] = t3;
}

#ifdef FN_XPULPV2
/* Four columns (c, c + n4, c + 2 n4, c + 3 n4) against four weight rows (w .. w + 3 n4):
 * acc[4 * ch + px], channel ch of pixel px. On the chip one pass loads a word of each column
 * and each row with the rows' and columns' common stride in registers (p.lw rd, rs(base)),
 * then 16 dot products: 8 loads per 64 MACs where the 4x2 kernel needs 12, in a hardware
 * loop. The accumulators start at zero inside the asm (an input-output operand counts twice
 * against GCC's 30). */
FN_INLINE void dot_4x4(const uint8_t *c, const int8_t *w, uint32_t n4, int32_t acc[16]) {
#ifdef __riscv
    uint32_t o1 = n4, o2 = 2 * n4, o3 = 3 * n4, words = n4 / 4;
    int32_t a00, a01, a02, a03, a10, a11, a12, a13, a20, a21, a22, a23, a30, a31, a32, a33;
    __asm__ volatile(
        "li %[a00], 0\n\tli %[a01], 0\n\tli %[a02], 0\n\tli %[a03], 0\n\t"
        "li %[a10], 0\n\tli %[a11], 0\n\tli %[a12], 0\n\tli %[a13], 0\n\t"
        "li %[a20], 0\n\tli %[a21], 0\n\tli %[a22], 0\n\tli %[a23], 0\n\t"
        "li %[a30], 0\n\tli %[a31], 0\n\tli %[a32], 0\n\tli %[a33], 0\n\t"
        "lp.setup x0, %[n], 1f\n\t"
        "p.lw t1, %[o1](%[c])\n\tp.lw t2, %[o2](%[c])\n\tp.lw t3, %[o3](%[c])\n\tp.lw t0, 4(%[c]!)\n\t"
        "p.lw t4, %[o1](%[w])\n\tp.lw t5, %[o2](%[w])\n\t"
        "pv.sdotusp.b %[a10], t0, t4\n\tpv.sdotusp.b %[a11], t1, t4\n\t"
        "pv.sdotusp.b %[a12], t2, t4\n\tpv.sdotusp.b %[a13], t3, t4\n\t"
        "p.lw t4, %[o3](%[w])\n\t"
        "pv.sdotusp.b %[a20], t0, t5\n\tpv.sdotusp.b %[a21], t1, t5\n\t"
        "pv.sdotusp.b %[a22], t2, t5\n\tpv.sdotusp.b %[a23], t3, t5\n\t"
        "p.lw t5, 4(%[w]!)\n\t"
        "pv.sdotusp.b %[a30], t0, t4\n\tpv.sdotusp.b %[a31], t1, t4\n\t"
        "pv.sdotusp.b %[a32], t2, t4\n\tpv.sdotusp.b %[a33], t3, t4\n\t"
        "pv.sdotusp.b %[a00], t0, t5\n\tpv.sdotusp.b %[a01], t1, t5\n\t"
        "pv.sdotusp.b %[a02], t2, t5\n\t1: pv.sdotusp.b %[a03], t3, t5\n\t"
        : [c] "+r"(c), [w] "+r"(w), [a00] "=&r"(a00), [a01] "=&r"(a01), [a02] "=&r"(a02), [a03] "=&r"(a03),
          [a10] "=&r"(a10), [a11] "=&r"(a11), [a12] "=&r"(a12), [a13] "=&r"(a13), [a20] "=&r"(a20),
          [a21] "=&r"(a21), [a22] "=&r"(a22), [a23] "=&r"(a23), [a30] "=&r"(a30), [a31] "=&r"(a31),
          [a32] "=&r"(a32), [a33] "=&r"(a33)
        : [o1] "r"(o1), [o2] "r"(o2), [o3] "r"(o3), [n] "r"(words)
        : "t0", "t1", "t2", "t3", "t4", "t5", "memory");
    acc[0] = a00, acc[1] = a01, acc[2] = a02, acc[3] = a03, acc[4] = a10, acc[5] = a11, acc[6] = a12, acc[7] = a13;
    acc[8] = a20, acc[9] = a21, acc[10] = a22, acc[11] = a23, acc[12] = a30, acc[13] = a31, acc[14] = a32;
    acc[15] = a33;
#else
    int32_t top[8], bottom[8];
    dot_4x2(c, c + n4, w, n4, n4, top);
    dot_4x2(c + 2 * n4, c + 3 * n4, w, n4, n4, bottom);
    for (uint32_t ch = 0; ch < 4; ch++)
        acc[4 * ch] = top[ch], acc[4 * ch + 1] = top[4 + ch], acc[4 * ch + 2] = bottom[ch], acc[4 * ch + 3] = bottom[4 + ch];
#endif
}
#endif

#ifdef FN_XPULPV2
/* dot_4x4 with the 2x2 max-pool taken in the same asm block: each channel's largest accumulator
 * over the four columns, m[0..3]. Only four values leave the block, so the compiler keeps no
 * sixteen accumulators alive (it spilled them, a third of a first layer's time). */
FN_INLINE void dot_4x4_max(const uint8_t *c, const int8_t *w, uint32_t n4, int32_t m[4]) {
#ifdef __riscv
    uint32_t o1 = n4, o2 = 2 * n4, o3 = 3 * n4, words = n4 / 4;
    int32_t a00, a01, a02, a03, a10, a11, a12, a13, a20, a21, a22, a23, a30, a31, a32, a33;
    __asm__ volatile(
        "li %[a00], 0\n\tli %[a01], 0\n\tli %[a02], 0\n\tli %[a03], 0\n\t"
        "li %[a10], 0\n\tli %[a11], 0\n\tli %[a12], 0\n\tli %[a13], 0\n\t"
        "li %[a20], 0\n\tli %[a21], 0\n\tli %[a22], 0\n\tli %[a23], 0\n\t"
        "li %[a30], 0\n\tli %[a31], 0\n\tli %[a32], 0\n\tli %[a33], 0\n\t"
        "lp.setup x0, %[n], 1f\n\t"
        "p.lw t1, %[o1](%[c])\n\tp.lw t2, %[o2](%[c])\n\tp.lw t3, %[o3](%[c])\n\tp.lw t0, 4(%[c]!)\n\t"
        "p.lw t4, %[o1](%[w])\n\tp.lw t5, %[o2](%[w])\n\t"
        "pv.sdotusp.b %[a10], t0, t4\n\tpv.sdotusp.b %[a11], t1, t4\n\t"
        "pv.sdotusp.b %[a12], t2, t4\n\tpv.sdotusp.b %[a13], t3, t4\n\t"
        "p.lw t4, %[o3](%[w])\n\t"
        "pv.sdotusp.b %[a20], t0, t5\n\tpv.sdotusp.b %[a21], t1, t5\n\t"
        "pv.sdotusp.b %[a22], t2, t5\n\tpv.sdotusp.b %[a23], t3, t5\n\t"
        "p.lw t5, 4(%[w]!)\n\t"
        "pv.sdotusp.b %[a30], t0, t4\n\tpv.sdotusp.b %[a31], t1, t4\n\t"
        "pv.sdotusp.b %[a32], t2, t4\n\tpv.sdotusp.b %[a33], t3, t4\n\t"
        "pv.sdotusp.b %[a00], t0, t5\n\tpv.sdotusp.b %[a01], t1, t5\n\t"
        "pv.sdotusp.b %[a02], t2, t5\n\t1: pv.sdotusp.b %[a03], t3, t5\n\t"
        "p.max %[a00], %[a00], %[a01]\n\tp.max %[a02], %[a02], %[a03]\n\tp.max %[a00], %[a00], %[a02]\n\t"
        "p.max %[a10], %[a10], %[a11]\n\tp.max %[a12], %[a12], %[a13]\n\tp.max %[a10], %[a10], %[a12]\n\t"
        "p.max %[a20], %[a20], %[a21]\n\tp.max %[a22], %[a22], %[a23]\n\tp.max %[a20], %[a20], %[a22]\n\t"
        "p.max %[a30], %[a30], %[a31]\n\tp.max %[a32], %[a32], %[a33]\n\tp.max %[a30], %[a30], %[a32]\n\t"
        : [c] "+r"(c), [w] "+r"(w), [a00] "=&r"(a00), [a01] "=&r"(a01), [a02] "=&r"(a02), [a03] "=&r"(a03),
          [a10] "=&r"(a10), [a11] "=&r"(a11), [a12] "=&r"(a12), [a13] "=&r"(a13), [a20] "=&r"(a20),
          [a21] "=&r"(a21), [a22] "=&r"(a22), [a23] "=&r"(a23), [a30] "=&r"(a30), [a31] "=&r"(a31),
          [a32] "=&r"(a32), [a33] "=&r"(a33)
        : [o1] "r"(o1), [o2] "r"(o2), [o3] "r"(o3), [n] "r"(words)
        : "t0", "t1", "t2", "t3", "t4", "t5", "memory");
    m[0] = a00, m[1] = a10, m[2] = a20, m[3] = a30;
#else
    int32_t acc[16];
    dot_4x4(c, w, n4, acc);
    for (uint32_t j = 0; j < 4; j++) {
        int32_t a = acc[4 * j] > acc[4 * j + 1] ? acc[4 * j] : acc[4 * j + 1];
        int32_t b = acc[4 * j + 2] > acc[4 * j + 3] ? acc[4 * j + 2] : acc[4 * j + 3];
        m[j] = a > b ? a : b;
    }
#endif
}

/* dot_4x4_max with each channel's smallest accumulator too, l[0..3] (for the blocks where a
 * channel's kappa is negative: its requantization falls, so the pool takes the smallest). */
FN_INLINE void dot_4x4_maxmin(const uint8_t *c, const int8_t *w, uint32_t n4, int32_t m[4], int32_t l[4]) {
#ifdef __riscv
    uint32_t o1 = n4, o2 = 2 * n4, o3 = 3 * n4, words = n4 / 4;
    int32_t a00, a01, a02, a03, a10, a11, a12, a13, a20, a21, a22, a23, a30, a31, a32, a33;
    __asm__ volatile(
        "li %[a00], 0\n\tli %[a01], 0\n\tli %[a02], 0\n\tli %[a03], 0\n\t"
        "li %[a10], 0\n\tli %[a11], 0\n\tli %[a12], 0\n\tli %[a13], 0\n\t"
        "li %[a20], 0\n\tli %[a21], 0\n\tli %[a22], 0\n\tli %[a23], 0\n\t"
        "li %[a30], 0\n\tli %[a31], 0\n\tli %[a32], 0\n\tli %[a33], 0\n\t"
        "lp.setup x0, %[n], 1f\n\t"
        "p.lw t1, %[o1](%[c])\n\tp.lw t2, %[o2](%[c])\n\tp.lw t3, %[o3](%[c])\n\tp.lw t0, 4(%[c]!)\n\t"
        "p.lw t4, %[o1](%[w])\n\tp.lw t5, %[o2](%[w])\n\t"
        "pv.sdotusp.b %[a10], t0, t4\n\tpv.sdotusp.b %[a11], t1, t4\n\t"
        "pv.sdotusp.b %[a12], t2, t4\n\tpv.sdotusp.b %[a13], t3, t4\n\t"
        "p.lw t4, %[o3](%[w])\n\t"
        "pv.sdotusp.b %[a20], t0, t5\n\tpv.sdotusp.b %[a21], t1, t5\n\t"
        "pv.sdotusp.b %[a22], t2, t5\n\tpv.sdotusp.b %[a23], t3, t5\n\t"
        "p.lw t5, 4(%[w]!)\n\t"
        "pv.sdotusp.b %[a30], t0, t4\n\tpv.sdotusp.b %[a31], t1, t4\n\t"
        "pv.sdotusp.b %[a32], t2, t4\n\tpv.sdotusp.b %[a33], t3, t4\n\t"
        "pv.sdotusp.b %[a00], t0, t5\n\tpv.sdotusp.b %[a01], t1, t5\n\t"
        "pv.sdotusp.b %[a02], t2, t5\n\t1: pv.sdotusp.b %[a03], t3, t5\n\t"
        "p.min t0, %[a00], %[a01]\n\tp.min t1, %[a02], %[a03]\n\tp.max %[a00], %[a00], %[a01]\n\t"
        "p.max %[a02], %[a02], %[a03]\n\tp.min %[a01], t0, t1\n\tp.max %[a00], %[a00], %[a02]\n\t"
        "p.min t0, %[a10], %[a11]\n\tp.min t1, %[a12], %[a13]\n\tp.max %[a10], %[a10], %[a11]\n\t"
        "p.max %[a12], %[a12], %[a13]\n\tp.min %[a11], t0, t1\n\tp.max %[a10], %[a10], %[a12]\n\t"
        "p.min t0, %[a20], %[a21]\n\tp.min t1, %[a22], %[a23]\n\tp.max %[a20], %[a20], %[a21]\n\t"
        "p.max %[a22], %[a22], %[a23]\n\tp.min %[a21], t0, t1\n\tp.max %[a20], %[a20], %[a22]\n\t"
        "p.min t0, %[a30], %[a31]\n\tp.min t1, %[a32], %[a33]\n\tp.max %[a30], %[a30], %[a31]\n\t"
        "p.max %[a32], %[a32], %[a33]\n\tp.min %[a31], t0, t1\n\tp.max %[a30], %[a30], %[a32]\n\t"
        : [c] "+r"(c), [w] "+r"(w), [a00] "=&r"(a00), [a01] "=&r"(a01), [a02] "=&r"(a02), [a03] "=&r"(a03),
          [a10] "=&r"(a10), [a11] "=&r"(a11), [a12] "=&r"(a12), [a13] "=&r"(a13), [a20] "=&r"(a20),
          [a21] "=&r"(a21), [a22] "=&r"(a22), [a23] "=&r"(a23), [a30] "=&r"(a30), [a31] "=&r"(a31),
          [a32] "=&r"(a32), [a33] "=&r"(a33)
        : [o1] "r"(o1), [o2] "r"(o2), [o3] "r"(o3), [n] "r"(words)
        : "t0", "t1", "t2", "t3", "t4", "t5", "memory");
    m[0] = a00, m[1] = a10, m[2] = a20, m[3] = a30;
    l[0] = a01, l[1] = a11, l[2] = a21, l[3] = a31;
#else
    int32_t acc[16];
    dot_4x4(c, w, n4, acc);
    for (uint32_t j = 0; j < 4; j++) {
        int32_t a = acc[4 * j] > acc[4 * j + 1] ? acc[4 * j] : acc[4 * j + 1];
        int32_t b = acc[4 * j + 2] > acc[4 * j + 3] ? acc[4 * j + 2] : acc[4 * j + 3];
        m[j] = a > b ? a : b;
        int32_t d = acc[4 * j] < acc[4 * j + 1] ? acc[4 * j] : acc[4 * j + 1];
        int32_t e = acc[4 * j + 2] < acc[4 * j + 3] ? acc[4 * j + 2] : acc[4 * j + 3];
        l[j] = d < e ? d : e;
    }
#endif
}
#endif

#ifndef FN_XPULPV2
/* A pair's lone last pixel (an odd pixel count) on cores without SIMD: one column against four
 * weight rows, instead of the 4x2 kernel computing it twice. acc[0..3]. */
FN_INLINE void dot_4x1(const uint8_t *p, const int8_t *w, uint32_t stride, uint32_t n4, int32_t acc[8]) {
    const int8_t *w0 = w, *w1 = w + stride, *w2 = w1 + stride, *w3 = w2 + stride;
    const uint8_t *end = p + n4;
    int32_t s0 = 0, s1 = 0, s2 = 0, s3 = 0;
    for (; p < end; p += 4, w0 += 4, w1 += 4, w2 += 4, w3 += 4)
        for (uint32_t b = 0; b < 4; b++) {
            int32_t x = p[b];
            s0 += x * w0[b], s1 += x * w1[b], s2 += x * w2[b], s3 += x * w3[b];
        }
    acc[0] = s0, acc[1] = s1, acc[2] = s2, acc[3] = s3;
}
#endif

FN_INLINE uint32_t conv_taps(const fn_conv_args *a);

/* The im2col buffer: each core's two columns, then (when a weight row is not whole words) the
 * tile's weights with every row padded to whole words, then (FN_RQ_WINDOW) each channel's
 * requantization window. */
FN_INLINE uint32_t packed_weights(const fn_conv_args *a) {
    return a->im2col_weights;
}

FN_INLINE uint32_t window_table(const fn_conv_args *a) {
    return a->im2col_windows;
}

/* One output channel's requantization window [lo_acc, hi_acc]: the accumulators at which the
 * output first reaches its two saturated values. Clamped into it, kappa * acc + lambda -
 * (lo << shift) lies in [0, 2^32) (the plan checked |kappa| <= 2^shift and the output range),
 * so its 32-bit wrap-around value is exact and one logical shift gives the output. Found once
 * per tile by 64-bit division. */
typedef struct {
    int32_t lo_acc, hi_acc;
} fn_window;
typedef char fn_window_is_the_abi_s[sizeof(fn_window) == FN_WINDOW_BYTES ? 1 : -1];

FN_INLINE int32_t clamp_acc(int32_t acc, fn_window w) {
#if defined(FN_XPULPV2) && defined(__riscv)
    __asm__("p.max %0, %0, %1" : "+r"(acc) : "r"(w.lo_acc));
    __asm__("p.min %0, %0, %1" : "+r"(acc) : "r"(w.hi_acc));
    return acc;
#else
    acc = acc < w.lo_acc ? w.lo_acc : acc;
    return acc > w.hi_acc ? w.hi_acc : acc;
#endif
}

FN_INLINE uint8_t window_out(int32_t acc, fn_window w, uint32_t k, uint32_t l, fn_rq32 r) {
    return (uint8_t)((uint32_t)r.lo + ((k * (uint32_t)clamp_acc(acc, w) + l) >> r.shift));
}

static int64_t floor_div(int64_t n, int64_t d) {
    int64_t q = n / d;
    return (n % d != 0 && ((n < 0) != (d < 0))) ? q - 1 : q;
}

/* The plan keeps every window inside int32; saturating only keeps a bad plan defined. */
static int32_t saturate32(int64_t v) {
    return v < INT32_MIN ? INT32_MIN : (v > INT32_MAX ? INT32_MAX : (int32_t)v);
}

/* For kappa > 0 the output is lo up to the largest acc with kappa * acc + lambda < (lo + 1) *
 * 2^shift and hi from the smallest with kappa * acc + lambda >= hi * 2^shift; mirrored for
 * kappa < 0 (the plan has no kappa = 0 in this mode). */
static fn_window window_of(int64_t k, int64_t l, const fn_requant *r) {
    int64_t step = (int64_t)1 << r->shift, top = r->hi * step - l, bottom = (r->lo + 1) * step - l;
    fn_window w;
    if (k > 0)
        w.lo_acc = saturate32(-floor_div(-bottom, k) - 1), w.hi_acc = saturate32(-floor_div(-top, k));
    else
        w.lo_acc = saturate32(floor_div(top, k)), w.hi_acc = saturate32(floor_div(bottom, k) + 1);
    return w;
}

/* What a conv call does before its im2col kernel, split over the cores by output channel: the
 * weight rows padded to whole words when they are not, the requantization windows (FN_RQ_WINDOW). */
static void conv_prepare(void *arg) {
    const fn_conv_args a = *(const fn_conv_args *)arg;
    uint8_t *l1 = fn_memory(FN_L1);
    uint32_t n = conv_taps(&a), n4 = round4(n), lo, hi;
    const uint8_t *src = l1 + a.weights;
    uint8_t *dst = l1 + packed_weights(&a);
    fn_window *table = (fn_window *)(void *)(l1 + window_table(&a));
    const fn_sword *k32 = (const fn_sword *)(const void *)(l1 + a.kappa), *l32 = (const fn_sword *)(const void *)(l1 + a.lambda);
    int windows = (int)a.requant_mode == FN_RQ_WINDOW;
    share(a.out_c, &lo, &hi);
    for (uint32_t co = lo; co < hi; co++) {
        if (n != n4) {
            copy_run(dst + co * n4, src + co * n, n);
            zero_run(dst + co * n4 + n, n4 - n);
        }
        if (windows) table[co] = window_of(k32[co], l32[co], &a.rq);
    }
}


/* A dense convolution (one group) by im2col + 4x2 kernel, split over the cores as the plan says. */
/* What a conv's outputs need for requantization, gathered once per call. */
typedef struct {
    int mode;
    const uint8_t *kappa, *lambda; /* param_bytes each */
    uint32_t param_bytes;
    const fn_window *windows;
    fn_rq32 r32;
    uint32_t lo_shifted; /* lo << shift, modulo 2^32 */
    fn_requant wide;
} conv_rq;

FN_INLINE conv_rq conv_rq_of(const fn_conv_args *a, uint8_t *l1, uint32_t table, int mode) {
    conv_rq q;
    q.mode = mode, q.kappa = l1 + a->kappa, q.lambda = l1 + a->lambda, q.param_bytes = a->param_bytes;
    q.windows = (const fn_window *)(const void *)(l1 + table), q.r32 = rq32_of(&a->rq), q.wide = a->rq;
    q.lo_shifted = (uint32_t)q.r32.lo << (q.r32.shift & 31u);
    return q;
}

/* The outputs of channels co .. co + group - 1 from their accumulators: one pixel's at out[j]
 * from acc[j], and (second != 0) the next pixel's at out[second + j] from acc[4 + j]. One loop
 * per mode, the mode tested once per group. */
static void store_group(const conv_rq *q, uint8_t *out, uint32_t second, uint32_t co, uint32_t group,
                        const int32_t *acc) {
    const fn_sword *k32 = (const fn_sword *)(const void *)q->kappa + co, *l32 = (const fn_sword *)(const void *)q->lambda + co;
    fn_rq32 r = q->r32;
    switch (q->mode) {
    case FN_RQ_NARROW:
        for (uint32_t j = 0; j < group; j++) {
            uint32_t k = (uint32_t)k32[j], l = (uint32_t)l32[j];
            out[j] = (uint8_t)requantize32((int32_t)(k * (uint32_t)acc[j] + l), r);
            if (second) out[second + j] = (uint8_t)requantize32((int32_t)(k * (uint32_t)acc[4 + j] + l), r);
        }
        break;
    case FN_RQ_WINDOW:
        for (uint32_t j = 0; j < group; j++) {
            fn_window w = q->windows[co + j];
            uint32_t k = (uint32_t)k32[j], l = (uint32_t)l32[j] - q->lo_shifted;
            out[j] = window_out(acc[j], w, k, l, r);
            if (second) out[second + j] = window_out(acc[4 + j], w, k, l, r);
        }
        break;
    case FN_RQ_SPLIT:
        for (uint32_t j = 0; j < group; j++) {
            out[j] = (uint8_t)requantize_split(k32[j], acc[j], l32[j], r);
            if (second) out[second + j] = (uint8_t)requantize_split(k32[j], acc[4 + j], l32[j], r);
        }
        break;
    default:
        for (uint32_t j = 0; j < group; j++) {
            uint32_t pb = q->param_bytes, c = co + j;
            int64_t k = read_int(q->kappa + c * pb, pb), l = read_int(q->lambda + c * pb, pb);
            out[j] = (uint8_t)requantize(k * acc[j] + l, &q->wide);
            if (second) out[second + j] = (uint8_t)requantize(k * acc[4 + j] + l, &q->wide);
        }
    }
}

/* Whether channel c's requantization decreases with its accumulator (kappa < 0). */
FN_INLINE int falls(const conv_rq *q, uint32_t c) {
    /* The sign of channel c's kappa: its little-endian two's-complement top byte. */
    return ((const int8_t *)q->kappa)[(c + 1) * q->param_bytes - 1] < 0;
}

/* The pooled accumulator of channel c over `n` candidates. */
FN_INLINE int32_t pool_acc(const conv_rq *q, uint32_t c, const int32_t *v, uint32_t n) {
    int32_t m = v[0];
    if (falls(q, c)) {
        for (uint32_t i = 1; i < n; i++) m = v[i] < m ? v[i] : m;
    } else {
        for (uint32_t i = 1; i < n; i++) m = v[i] > m ? v[i] : m;
    }
    return m;
}

/* Whether the call's 2x2/2 pool is fused on the accumulators (abi::pool_fused_on_accumulators). */
static int fused_pool_fits(const fn_conv_args *a) {
    return a->pool && a->pool_k_h == 2 && a->pool_k_w == 2 && a->pool_s_h == 2 && a->pool_s_w == 2 &&
           conv_taps(a) <= FN_FUSED_POOL_MAX_TAPS;
}

/* Conv pixel (oy, ox)'s column: copied as row runs when its window lies inside the tile. */
FN_INLINE void column_of(const fn_conv_args *a, const window_geometry *g, const uint8_t *x, uint32_t oy, uint32_t ox,
                         uint8_t *col, uint32_t n4) {
    if (inside(g, oy, ox))
        column_inside(col, x + (oy * a->s_h - a->pad_t) * g->in_row + (ox * a->s_w - a->pad_l) * a->in_c, a->k_h, g->row,
                      g->stride, n4);
    else
        im2col(a, x, oy, ox, col, n4);
}

/* Whether an im2col call pads its weight rows or finds windows (conv_prepare's work). */
FN_INLINE int conv_pads_or_windows(const fn_conv_args *a) {
    uint32_t n = conv_taps(a);
    return n != round4(n) || (int)a->requant_mode == FN_RQ_WINDOW;
}

/* A conv call's preparation fork: conv_prepare's weights and windows when it has them, and for
 * a grid split, split over the cores by pixel, every conv pixel's column (one buffer, read by
 * every core of the next fork). */
static void conv_prepare_all(void *arg) {
    const fn_conv_args *a = arg;
    uint32_t n4 = round4(conv_taps(a)), wo = conv_out_w(a), lo, hi;
    if (conv_pads_or_windows(a)) conv_prepare(arg);
    if (a->split != FN_SPLIT_GRID) return;
    uint8_t *l1 = fn_memory(FN_L1), *col = l1 + a->im2col;
    window_geometry g = geometry_of(a);
    share(conv_out_h(a) * wo, &lo, &hi);
    for (uint32_t i = lo; i < hi; i++) column_of(a, &g, l1 + a->in, i / wo, i % wo, col + i * n4, n4);
}

#ifdef FN_XPULPV2
/* clamp(v, lo, hi) in two instructions (p.max, p.min). */
FN_INLINE int32_t clamp32(int32_t v, int32_t lo, int32_t hi) {
#ifdef __riscv
    __asm__("p.max %0, %0, %1" : "+r"(v) : "r"(lo));
    __asm__("p.min %0, %0, %1" : "+r"(v) : "r"(hi));
    return v;
#else
    v = v < lo ? lo : v;
    return v > hi ? hi : v;
#endif
}

FN_INLINE int32_t max32(int32_t a, int32_t b) {
#ifdef __riscv
    __asm__("p.max %0, %0, %1" : "+r"(a) : "r"(b));
    return a;
#else
    return a > b ? a : b;
#endif
}

/* clamp((k * acc + l) >> shift, lo, hi) for shifts of 1 to 31 from the 64-bit value's 32-bit
 * halves: the shifted value's low word, saturated when the high word says it left int32. */
FN_INLINE int32_t split_out(int32_t k, int32_t acc, int32_t l, uint32_t shift, int32_t lo, int32_t hi) {
    uint32_t p_lo = (uint32_t)k * (uint32_t)acc, v_lo = p_lo + (uint32_t)l;
    int32_t v_hi = (int32_t)(((int64_t)k * acc) >> 32) + (l >> 31) + (v_lo < p_lo);
    int32_t top = v_hi >> shift;
    int32_t low = (int32_t)((v_lo >> shift) | ((uint32_t)v_hi << (32u - shift)));
    if (top != (low >> 31)) low = top < 0 ? INT32_MIN : INT32_MAX;
    return clamp32(low, lo, hi);
}

/* Four accumulators of channels co .. co + 3 as outputs o[0..3], per mode: a fixed sequence of
 * a few instructions each, the channels' constants loaded once. */
FN_INLINE void store4(const conv_rq *rq, uint32_t co, const int32_t acc[4], uint8_t *o) {
    fn_rq32 r = rq->r32;
    int32_t lo = r.lo, hi = (int32_t)((uint32_t)r.lo + r.range);
    uint32_t shift = r.shift;
    const fn_sword *k32 = (const fn_sword *)(const void *)rq->kappa + co;
    const fn_sword *l32 = (const fn_sword *)(const void *)rq->lambda + co;
    switch (rq->mode) {
    case FN_RQ_NARROW:
        for (uint32_t j = 0; j < 4; j++)
            o[j] = (uint8_t)clamp32((int32_t)((uint32_t)k32[j] * (uint32_t)acc[j] + (uint32_t)l32[j]) >> shift, lo, hi);
        break;
    case FN_RQ_WINDOW:
        for (uint32_t j = 0; j < 4; j++) {
            fn_window win = rq->windows[co + j];
            uint32_t l = (uint32_t)l32[j] - rq->lo_shifted;
            o[j] = (uint8_t)((uint32_t)lo + (((uint32_t)k32[j] * (uint32_t)clamp32(acc[j], win.lo_acc, win.hi_acc) + l) >> shift));
        }
        break;
    case FN_RQ_SPLIT:
        for (uint32_t j = 0; j < 4; j++) o[j] = (uint8_t)split_out(k32[j], acc[j], l32[j], shift, lo, hi);
        break;
    default:
        store_group(rq, o, 0, co, 4, acc);
    }
}

/* Four channels of a pixel pair on the chip: the 4x2 dot products and their eight outputs in
 * one function of their own (not inlined into the conv loop), so that the accumulators, the
 * channels' constants and the bounds stay in registers; inlined into the loop, the compiler
 * spilled them and branched per output. o1 and o2 are the two pixels' outputs at channel co
 * (o2 a spare word for a lone pixel). */
static __attribute__((noinline)) void group_4x2(const uint8_t *p, const uint8_t *q, const int8_t *w, uint32_t n4,
                                                const conv_rq *rq, uint32_t co, uint8_t *o1, uint8_t *o2) {
    int32_t acc[8];
    dot_4x2(p, q, w, n4, n4, acc);
    store4(rq, co, acc, o1);
    store4(rq, co, acc + 4, o2);
}

/* Channels 0 .. 4 * blocks - 1 of a 2x2-pooled output on the chip, four at a time: the 4x4
 * kernel over the window's four columns (c, c + n4, c + 2 n4, c + 3 n4), each
 * channel's largest accumulator (smallest where kappa < 0: the requantization then falls)
 * requantized once into o. One call per pooled output, not per block: a first layer's blocks
 * are short (25 taps), so a call's set-up would cost as much as its dot products. */
/* pooled_blocks_4x4 for one requantization mode (a constant where it is inlined, so store4's
 * switch folds away): per block, each channel's largest accumulator, or (`falling`: some
 * channel of the call has a negative kappa, its requantization falls) its smallest where its
 * kappa is negative. The check is per call: per block it cost as much as the pooling. */
FN_INLINE void pooled_blocks_mode(const uint8_t *c, const int8_t *w, uint32_t n4, const conv_rq *rq,
                                  uint32_t blocks, int falling, uint8_t *o, int mode) {
    conv_rq q = *rq;
    q.mode = mode;
    if (!falling) {
        for (uint32_t co = 0; co < 4 * blocks; co += 4, w += 4 * n4) {
            int32_t m[4];
            dot_4x4_max(c, w, n4, m);
            store4(&q, co, m, o + co);
        }
        return;
    }
    for (uint32_t co = 0; co < 4 * blocks; co += 4, w += 4 * n4) {
        int32_t m[4], l[4];
        uint32_t fall = falls(&q, co) | falls(&q, co + 1) << 1 | falls(&q, co + 2) << 2 | falls(&q, co + 3) << 3;
        if (!fall) {
            dot_4x4_max(c, w, n4, m);
        } else {
            dot_4x4_maxmin(c, w, n4, m, l);
            for (uint32_t j = 0; j < 4; j++)
                if (fall >> j & 1) m[j] = l[j];
        }
        store4(&q, co, m, o + co);
    }
}

static __attribute__((noinline)) void pooled_blocks_4x4(const uint8_t *c, const int8_t *w, uint32_t n4,
                                                        const conv_rq *rq, uint32_t blocks, int falling,
                                                        uint8_t *o) {
    switch (rq->mode) {
    case FN_RQ_NARROW: pooled_blocks_mode(c, w, n4, rq, blocks, falling, o, FN_RQ_NARROW); break;
    case FN_RQ_WINDOW: pooled_blocks_mode(c, w, n4, rq, blocks, falling, o, FN_RQ_WINDOW); break;
    case FN_RQ_SPLIT: pooled_blocks_mode(c, w, n4, rq, blocks, falling, o, FN_RQ_SPLIT); break;
    default: pooled_blocks_mode(c, w, n4, rq, blocks, falling, o, rq->mode); break;
    }
}

/* A conv with its 2x2/2 max-pool fused, on the chip: each core gathers a pooled output's four
 * columns once, then runs pooled_blocks_4x4 on them. */
static void conv_pool_body(void *arg) {
    const fn_conv_args a = *(const fn_conv_args *)arg;
    uint8_t *l1 = fn_memory(FN_L1);
    const uint8_t *x = l1 + a.in;
    uint32_t n = conv_taps(&a), n4 = round4(n), oc = a.out_c, oc4 = oc & ~3u, lo, hi;
    const int8_t *w = (const int8_t *)(l1 + (n == n4 ? a.weights : packed_weights(&a)));
    uint8_t *c = l1 + a.im2col + fn_core_id() * a.im2col_core_bytes;
    conv_rq rq = conv_rq_of(&a, l1, window_table(&a), (int)a.requant_mode);
    window_geometry g = geometry_of(&a);
    share(a.out_h * a.out_w, &lo, &hi);
    uint32_t py = lo / a.out_w, px = lo % a.out_w;
    int falling = 0;
    for (uint32_t co = 0; co < oc4; co++) falling |= falls(&rq, co);
    for (uint32_t i = lo; i < hi; i++) {
        uint32_t oy = 2 * py, ox = 2 * px;
        uint8_t *out = l1 + a.out + i * oc;
        if (++px == a.out_w) px = 0, py++;
        for (uint32_t j = 0; j < 4; j++) column_of(&a, &g, x, oy + j / 2, ox + j % 2, c + j * n4, n4);
        pooled_blocks_4x4(c, w, n4, &rq, oc4 / 4, falling, out);
        for (uint32_t co = oc4; co < oc; co++) {
            int32_t v[4], m[8];
            for (uint32_t j = 0; j < 4; j++) v[j] = dot(c + j * n4, w + co * n4, n4);
            m[0] = pool_acc(&rq, co, v, 4);
            store_group(&rq, out + co, 0, co, 1, m);
        }
    }
}
#endif

/* Channels c_lo .. c_hi - 1 of the pixel pair whose first column is p (the second follows it
 * when `two`), four at a time; outputs from out (the first pixel's channel 0). */
FN_INLINE void pair_blocks(const conv_rq *rq, const uint8_t *p, int two, const int8_t *w, uint32_t n4, uint8_t *out,
                           uint32_t oc, uint32_t c_lo, uint32_t c_hi) {
    const uint8_t *second = two ? p + n4 : p;
#ifdef FN_XPULPV2
    uint8_t spare[4];
    uint32_t co4 = c_lo + ((c_hi - c_lo) & ~3u);
    for (uint32_t co = c_lo; co < co4; co += 4)
        group_4x2(p, second, w + co * n4, n4, rq, co, out + co, two ? out + oc + co : spare);
    for (uint32_t co = co4; co < c_hi; co += 4) {
#else
    for (uint32_t co = c_lo; co < c_hi; co += 4) {
#endif
        int32_t acc[8];
        uint32_t group = c_hi - co < 4 ? c_hi - co : 4;
        if (group == 4) {
#ifndef FN_XPULPV2
            if (!two) {
                dot_4x1(p, w + co * n4, n4, n4, acc);
            } else
#endif
                dot_4x2(p, second, w + co * n4, n4, n4, acc);
        } else {
            for (uint32_t j = 0; j < group; j++) {
                acc[j] = dot(p, w + (co + j) * n4, n4);
                acc[4 + j] = dot(second, w + (co + j) * n4, n4);
            }
        }
        store_group(rq, out + co, two ? oc : 0, co, group, acc);
    }
}

FN_INLINE void conv_im2col(const fn_conv_args *args, int mode) {
    const fn_conv_args a = *args; /* one read of the L2 arguments */
    uint8_t *l1 = fn_memory(FN_L1);
    const uint8_t *x = l1 + a.in;
    uint32_t n = conv_taps(&a), n4 = round4(n), ho = conv_out_h(&a), wo = conv_out_w(&a), oc = a.out_c, lo, hi;
    const int8_t *w = (const int8_t *)(l1 + (n == n4 ? a.weights : packed_weights(&a)));
    uint8_t *dst = l1 + (a.pool ? a.scratch : a.out);
    uint8_t *p = l1 + a.im2col + fn_core_id() * a.im2col_core_bytes, *q = p + n4;
    conv_rq rq = conv_rq_of(&a, l1, window_table(&a), mode);
    /* This core's pixels [first, last) (row-major) and channels [c_lo, c_hi): a run of pixel
     * pairs, or (FN_SPLIT_CHANNELS) a run of 4-channel blocks of every pixel. */
    uint32_t pixels = ho * wo, first = 0, last = pixels, c_lo = 0, c_hi = oc;
    if (a.split == FN_SPLIT_GRID) {
        /* The columns conv_prepare_all built; pair-major items, so that a core's consecutive
         * items mostly share their columns. */
        uint32_t groups = (oc + FN_COUT_BLOCK - 1) / FN_COUT_BLOCK;
        share((pixels + 1) / 2 * groups, &lo, &hi);
        for (uint32_t item = lo; item < hi; item++) {
            uint32_t i = 2 * (item / groups), co = item % groups * FN_COUT_BLOCK;
            pair_blocks(&rq, l1 + a.im2col + i * n4, i + 1 < pixels, w, n4, dst + i * oc, oc, co,
                        co + FN_COUT_BLOCK < oc ? co + FN_COUT_BLOCK : oc);
        }
        return;
    }
    if (a.split == FN_SPLIT_CHANNELS) {
        share((oc + FN_COUT_BLOCK - 1) / FN_COUT_BLOCK, &c_lo, &c_hi);
        c_lo *= FN_COUT_BLOCK, c_hi = c_hi * FN_COUT_BLOCK < oc ? c_hi * FN_COUT_BLOCK : oc;
        if (c_lo >= c_hi) last = 0;
    } else {
        share((pixels + 1) / 2, &lo, &hi);
        first = 2 * lo, last = 2 * hi < pixels ? 2 * hi : pixels;
    }
    uint32_t oy = wo ? first / wo : 0, ox = wo ? first % wo : 0;
    window_geometry g = geometry_of(&a);
    for (uint32_t i = first; i < last; i += 2) {
        /* The pair's second pixel may start the next row. */
        uint32_t oy2 = oy, ox2 = ox + 1;
        if (ox2 == wo) ox2 = 0, oy2++;
        int two = i + 1 < last;
        if (inside(&g, oy, ox))
            column_inside(p, x + (oy * a.s_h - a.pad_t) * g.in_row + (ox * a.s_w - a.pad_l) * a.in_c, a.k_h, g.row,
                          g.stride, n4);
        else
            im2col(&a, x, oy, ox, p, n4);
        if (two && inside(&g, oy2, ox2))
            column_inside(q, x + (oy2 * a.s_h - a.pad_t) * g.in_row + (ox2 * a.s_w - a.pad_l) * a.in_c, a.k_h, g.row,
                          g.stride, n4);
        else if (two)
            im2col(&a, x, oy2, ox2, q, n4);
        oy = oy2, ox = ox2 + 1;
        if (ox == wo) ox = 0, oy++;
        pair_blocks(&rq, p, two, w, n4, dst + i * oc, oc, c_lo, c_hi);
    }
}

static void conv_im2col_body(void *arg) {
    const fn_conv_args *a = arg;
    conv_im2col(a, (int)a->requant_mode);
}

#ifndef FN_XPULPV2
/* A conv with a fused 2x2/2 max-pool on cores without SIMD (host, rv32imac): each pool window's
 * four conv pixels accumulate together and only the pooled accumulator is requantized — the
 * requantization is monotonic in the accumulator (non-decreasing for kappa >= 0, else
 * non-increasing), so requantizing the window's largest (smallest) accumulator gives the
 * largest output, bit for bit, with a quarter of the requantizations and no scratch tile.
 * One-channel 5x5 and 3x3 windows inside the tile read the input directly, four pixels by four
 * channels a tap (16 accumulators, 8 loads per 16 MACs); other windows go through the im2col
 * columns. */

/* Tap (ky, kx) for the quad of a 5x5, stride-2, one-channel conv, read from the quad's 7x7
 * input patch: conv pixel (0, 0)'s window starts at the patch's corner, (0, 1)'s two bytes on,
 * (1, 0)'s two rows down; four channels' weights 25 apart. The kernel is unrolled whole, so
 * every offset is a constant: 16 accumulators, two pointers and four weights in registers. */
#define FN_QUAD_PIXEL(off, a0, a1, a2, a3)                                                          \
    do {                                                                                            \
        int32_t v = x[off];                                                                         \
        a0 += v * w0, a1 += v * w1, a2 += v * w2, a3 += v * w3;                                     \
        __asm__ volatile("" ::: "memory");                                                         \
    } while (0)
#define FN_QUAD_TAP(ky, kx)                                                                         \
    do {                                                                                            \
        int32_t w0 = w[(ky) * 5 + (kx)], w1 = w[25 + (ky) * 5 + (kx)];                              \
        int32_t w2 = w[50 + (ky) * 5 + (kx)], w3 = w[75 + (ky) * 5 + (kx)];                         \
        FN_QUAD_PIXEL((ky) * 7 + (kx), a00, a10, a20, a30);                                         \
        FN_QUAD_PIXEL((ky) * 7 + (kx) + 2, a01, a11, a21, a31);                                     \
        FN_QUAD_PIXEL((ky) * 7 + (kx) + 14, a02, a12, a22, a32);                                    \
        FN_QUAD_PIXEL((ky) * 7 + (kx) + 16, a03, a13, a23, a33);                                    \
    } while (0)
#define FN_QUAD_ROW(ky)                                                                             \
    do {                                                                                            \
        FN_QUAD_TAP(ky, 0);                                                                         \
        FN_QUAD_TAP(ky, 1);                                                                         \
        FN_QUAD_TAP(ky, 2);                                                                         \
        FN_QUAD_TAP(ky, 3);                                                                         \
        FN_QUAD_TAP(ky, 4);                                                                         \
    } while (0)

/* acc[4 * c + j]: channel c of the quad's pixel j (00, 01, 10, 11). */
static void quad_5x5s2(const uint8_t *x, const int8_t *w, int32_t acc[16]) {
    int32_t a00 = 0, a01 = 0, a02 = 0, a03 = 0, a10 = 0, a11 = 0, a12 = 0, a13 = 0;
    int32_t a20 = 0, a21 = 0, a22 = 0, a23 = 0, a30 = 0, a31 = 0, a32 = 0, a33 = 0;
    FN_QUAD_ROW(0);
    FN_QUAD_ROW(1);
    FN_QUAD_ROW(2);
    FN_QUAD_ROW(3);
    FN_QUAD_ROW(4);
    acc[0] = a00, acc[1] = a01, acc[2] = a02, acc[3] = a03, acc[4] = a10, acc[5] = a11;
    acc[6] = a12, acc[7] = a13, acc[8] = a20, acc[9] = a21, acc[10] = a22, acc[11] = a23;
    acc[12] = a30, acc[13] = a31, acc[14] = a32, acc[15] = a33;
}
#undef FN_QUAD_ROW
#undef FN_QUAD_TAP
#undef FN_QUAD_PIXEL

/* The quad's 7x7 input patch (rows oy*s_h - pad_t .., columns ox*s_w - pad_l ..; the stride
 * is 2) with zeros where it leaves the tile. */
static void quad_patch(const fn_conv_args *a, const uint8_t *x, uint32_t oy, uint32_t ox, int inside, uint8_t patch[49]) {
    int32_t r0 = (int32_t)(oy * 2) - (int32_t)a->pad_t, c0 = (int32_t)(ox * 2) - (int32_t)a->pad_l;
    if (inside) {
        const uint8_t *src = x + (uint32_t)r0 * a->in_w + (uint32_t)c0;
        for (uint32_t r = 0; r < 7; r++, src += a->in_w, patch += 7)
            for (uint32_t c = 0; c < 7; c++) patch[c] = src[c];
        return;
    }
    for (int32_t r = 0; r < 7; r++)
        for (int32_t c = 0; c < 7; c++) {
            int32_t y = r0 + r, z = c0 + c;
            int in = y >= 0 && y < (int32_t)a->in_h && z >= 0 && z < (int32_t)a->in_w;
            patch[r * 7 + c] = in ? x[(uint32_t)y * a->in_w + (uint32_t)z] : 0;
        }
}

static void conv_pool_body(void *arg) {
    const fn_conv_args a = *(const fn_conv_args *)arg;
    int mode = (int)a.requant_mode;
    uint8_t *l1 = fn_memory(FN_L1);
    const uint8_t *x = l1 + a.in;
    uint32_t n = conv_taps(&a), n4 = round4(n), oc = a.out_c, lo, hi;
    const int8_t *w_raw = (const int8_t *)(l1 + a.weights);
    const int8_t *w = (const int8_t *)(l1 + (n == n4 ? a.weights : packed_weights(&a)));
    uint8_t *p = l1 + a.im2col + fn_core_id() * a.im2col_core_bytes, *q = p + n4;
    conv_rq rq = conv_rq_of(&a, l1, window_table(&a), mode);
    window_geometry g = geometry_of(&a);
    /* The one-channel 5x5/2 quad (edges from a 7x7 patch in this core's columns). */
    int direct = a.in_c == 1 && a.k_h == 5 && a.k_w == 5 && a.s_h == 2 && a.s_w == 2 && a.d_h == 1 && a.d_w == 1 &&
                 2 * n4 >= 49;
    share(a.out_h * a.out_w, &lo, &hi);
    for (uint32_t i = lo; i < hi; i++) {
        uint32_t py = i / a.out_w, px = i % a.out_w, oy = 2 * py, ox = 2 * px;
        uint8_t *out = l1 + a.out + i * oc;
        int inside_all = inside(&g, oy, ox) && inside(&g, oy + 1, ox + 1);
        if (direct) quad_patch(&a, x, oy, ox, inside_all, p);
        for (uint32_t co = 0; co < oc; co += 4) {
            uint32_t group = oc - co < 4 ? oc - co : 4;
            int32_t acc[16], pooled[8];
            if (direct && group == 4) {
                quad_5x5s2(p, w_raw + co * n, acc);
            } else {
                /* The four pixels through the columns, two at a time (pixel j in row j / 2). */
                for (uint32_t j = 0; j < 4; j += 2) {
                    uint32_t y = oy + j / 2;
                    if (inside(&g, y, ox))
                        column_inside(p, x + (y * a.s_h - a.pad_t) * g.in_row + (ox * a.s_w - a.pad_l) * a.in_c,
                                      a.k_h, g.row, g.stride, n4);
                    else
                        im2col(&a, x, y, ox, p, n4);
                    if (inside(&g, y, ox + 1))
                        column_inside(q, x + (y * a.s_h - a.pad_t) * g.in_row + ((ox + 1) * a.s_w - a.pad_l) * a.in_c,
                                      a.k_h, g.row, g.stride, n4);
                    else
                        im2col(&a, x, y, ox + 1, q, n4);
                    int32_t pair[8];
                    if (group == 4) {
                        dot_4x2(p, q, w + co * n4, n4, n4, pair);
                    } else {
                        for (uint32_t c = 0; c < group; c++) {
                            pair[c] = dot(p, w + (co + c) * n4, n4);
                            pair[4 + c] = dot(q, w + (co + c) * n4, n4);
                        }
                    }
                    for (uint32_t c = 0; c < group; c++) acc[4 * c + j] = pair[c], acc[4 * c + j + 1] = pair[4 + c];
                }
            }
            for (uint32_t c = 0; c < group; c++) pooled[c] = pool_acc(&rq, co + c, acc + 4 * c, 4);
            store_group(&rq, out + co, 0, co, group, pooled);
        }
    }
}
#endif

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
 * so does the im2col kernel after the cores have prepared its weights and windows. */
void fn_conv(const fn_conv_args *a) {
    if (a->uses_im2col && fused_pool_fits(a)) {
        if (conv_pads_or_windows(a)) fork_team(conv_prepare, a);
        fork_team(conv_pool_body, a);
        return;
    }
    if (a->uses_im2col) {
        if (conv_pads_or_windows(a) || a->split == FN_SPLIT_GRID) fork_team(conv_prepare_all, a);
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
    if (!a.second) {
        for (uint32_t i = lo; i < hi; i++) out[i] = (uint8_t)requantize((int64_t)x[i] * a.mul_a + (int64_t)y[i] * a.mul_b, &a.rq);
        return;
    }
    for (uint32_t i = lo; i < hi; i++) {
        int64_t s = requantize((int64_t)x[i] * a.mul_a + (int64_t)y[i] * a.mul_b, &a.rq);
        out[i] = (uint8_t)requantize(s * a.mul + a.add, &a.rq2);
    }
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
        if (a.n_in <= FN_MAX_EXACT_TERMS)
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

/* Feeds a memory's bytes to `eat`: L1 and L2 in place, L3 (not addressable on the chip) in
 * chunks. */
static uint32_t fold_level(int level, uint32_t offset, uint32_t n, uint32_t acc,
                           uint32_t (*eat)(uint32_t, const uint8_t *, uint32_t)) {
    static uint8_t chunk[256];
    if (level != FN_L3) return eat(acc, fn_memory(level) + offset, n);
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

/* CRC-32 (zlib's: the reflected polynomial) a byte at a time from a 256-entry table, built on
 * the first call (by core 0, which runs the checks). */
static uint32_t crc_bytes(uint32_t crc, const uint8_t *p, uint32_t n) {
    static uint32_t table[256];
    static int built;
    if (!built) {
        for (uint32_t i = 0; i < 256; i++) {
            uint32_t c = i;
            for (int b = 0; b < 8; b++) c = (c >> 1) ^ (0xEDB88320u & (0u - (c & 1u)));
            table[i] = c;
        }
        built = 1;
    }
    for (uint32_t i = 0; i < n; i++) crc = (crc >> 8) ^ table[(crc ^ p[i]) & 0xFFu];
    return crc;
}

uint32_t fn_level_byte_sum(int level, uint32_t offset, uint32_t n) {
    return fold_level(level, offset, n, 0, add_bytes);
}

uint32_t fn_level_crc32(int level, uint32_t offset, uint32_t n) {
    return ~fold_level(level, offset, n, 0xFFFFFFFFu, crc_bytes);
}
