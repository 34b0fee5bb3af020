/* Frame input and result output of main.c. */
#include <stdio.h>
#include <string.h>

#include "fn_io.h"

/* A decimal header field of a PGM after whitespace and comments; -1 when there is none. */
static long pgm_field(const uint8_t *buf, size_t n, size_t *at) {
    for (;;) {
        while (*at < n && (buf[*at] == ' ' || buf[*at] == '\t' || buf[*at] == '\r' || buf[*at] == '\n')) (*at)++;
        if (*at < n && buf[*at] == '#') {
            while (*at < n && buf[*at] != '\n') (*at)++;
            continue;
        }
        break;
    }
    if (*at >= n || buf[*at] < '0' || buf[*at] > '9') return -1;
    long v = 0;
    while (*at < n && buf[*at] >= '0' && buf[*at] <= '9' && v < 100000000L) v = v * 10 + (buf[(*at)++] - '0');
    return v;
}

int fn_parse_frame(const uint8_t *buf, size_t n, uint8_t *input) {
    if (n >= 2 && buf[0] == 'P' && buf[1] == '5') {
        size_t at = 2;
        long w = pgm_field(buf, n, &at), h = pgm_field(buf, n, &at), maxval = pgm_field(buf, n, &at);
        if (w <= 0 || h <= 0 || maxval <= 0 || maxval > 255 || at >= n) {
            printf("error: not a binary 8-bit PGM (P5 width height maxval<=255, then the pixels)\n");
            return 1;
        }
        at++; /* the single whitespace after maxval */
        if ((unsigned long)w * (unsigned long)h != NETWORK_INPUT_BYTES || n - at < NETWORK_INPUT_BYTES) {
            printf("error: the PGM is %ldx%ld with %lu pixel bytes, the network needs %u pixels\n", w, h,
                   (unsigned long)(n - at), NETWORK_INPUT_BYTES);
            return 1;
        }
        memcpy(input, buf + at, NETWORK_INPUT_BYTES);
        return 0;
    }
    /* Anything else must be the raw frame itself (uint8, HWC), byte for byte. */
    if (n != NETWORK_INPUT_BYTES) {
        printf("error: not a P5 PGM, and %lu bytes are not a raw frame of %u bytes (uint8, HWC)\n", (unsigned long)n,
               NETWORK_INPUT_BYTES);
        return 1;
    }
    memcpy(input, buf, NETWORK_INPUT_BYTES);
    return 0;
}

/* A name as a JSON string: quotes, backslashes and control characters escaped (names are the
 * model's data, whatever they hold). */
static void fn_print_json_string(const char *s) {
    putchar('"');
    for (; *s; s++) {
        unsigned char c = (unsigned char)*s;
        if (c == '"' || c == '\\') printf("\\%c", c);
        else if (c < 0x20) printf("\\u%04x", c);
        else putchar(c);
    }
    putchar('"');
}

void fn_print_result(const uint8_t *output, uint32_t cluster_cycles) {
    float values[NETWORK_VALUE_COUNT];
    network_dequantize(output, values);
    printf("{\n  \"model\": ");
    fn_print_json_string(NETWORK_MODEL);
    printf(",\n  \"output_int\": [");
    for (unsigned i = 0; i < NETWORK_OUTPUT_COUNT; i++) {
#if NETWORK_OUTPUT_INT32
        int32_t v = (int32_t)((uint32_t)output[4 * i] | (uint32_t)output[4 * i + 1] << 8 | (uint32_t)output[4 * i + 2] << 16 | (uint32_t)output[4 * i + 3] << 24);
#else
        int32_t v = output[i];
#endif
        printf("%s%ld", i ? ", " : "", (long)v);
    }
    printf("],\n  \"output\": [");
    for (unsigned i = 0; i < NETWORK_VALUE_COUNT; i++) printf("%s%.9g", i ? ", " : "", (double)values[i]);
#ifdef NETWORK_OUTPUTS
    /* Each of the model's outputs by name. */
    printf("],\n  \"outputs\": {");
    for (unsigned o = 0; o < NETWORK_OUTPUTS; o++) {
        printf("%s\n    ", o ? "," : "");
        fn_print_json_string(network_output_names[o]);
        printf(": [");
        for (unsigned j = 0; j < network_output_counts[o]; j++)
            printf("%s%.9g", j ? ", " : "", (double)values[network_output_offsets[o] + j]);
        printf("]");
    }
    printf("\n  },\n  \"layers\": [");
#else
    printf("],\n  \"layers\": [");
#endif
    for (unsigned i = 0; i < NETWORK_LAYERS; i++) {
        const uint32_t *s = network_layer_shape(i);
        printf("%s\n    {\"name\": ", i ? "," : "");
        fn_print_json_string(network_layer_name(i));
        printf(", \"shape\": [");
        for (uint32_t d = 0; d < s[0]; d++) printf("%s%u", d ? ", " : "", (unsigned)s[1 + d]);
        printf("], \"byte_sum\": %u, \"crc32\": %lu, \"cycles\": %lu}", (unsigned)network_layer_byte_sum(i),
               (unsigned long)network_layer_crc32(i), (unsigned long)network_layer_cycles(i));
    }
    printf("\n  ],\n  \"cluster_cycles\": %lu,\n  \"network_cycles\": %lu\n}\n", (unsigned long)cluster_cycles,
           (unsigned long)(cluster_cycles - network_check_cycles()));
}

void fn_print_crc_header(void) {
    printf("/* Per-layer CRC-32s of one frame, from the host build (network_host FRAME --crc-header). */\n");
    printf("static const unsigned long fn_expected_crc32[%u] = {", NETWORK_LAYERS);
    for (unsigned i = 0; i < NETWORK_LAYERS; i++) printf("%s0x%08lxUL", i ? ", " : "", (unsigned long)network_layer_crc32(i));
    printf("};\n");
}

#ifdef FN_EXPECTED_CRC
#include "expected_crc.h"

unsigned fn_check_crcs(void) {
    unsigned bad = 0;
    for (unsigned i = 0; i < NETWORK_LAYERS; i++)
        if (network_layer_crc32(i) != fn_expected_crc32[i]) {
            printf("crc32 mismatch: layer %u (%s): 0x%08lx, the host computed 0x%08lx\n", i, network_layer_name(i),
                   (unsigned long)network_layer_crc32(i), fn_expected_crc32[i]);
            bad++;
        }
    if (!bad) printf("crc32 check: all %u layers match the host\n", NETWORK_LAYERS);
    return bad;
}
#endif
