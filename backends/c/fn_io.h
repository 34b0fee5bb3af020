/* Frame input and result output shared by the host and GAP8 mains. */
#ifndef FN_IO_H
#define FN_IO_H

#include <stddef.h>
#include <stdint.h>

#include "network.h"

/* A binary PGM (P5, comments allowed) or raw bytes; the first NETWORK_INPUT_BYTES pixels go
 * to `input`. Non-zero (and a message) when the frame is too small. */
int fn_parse_frame(const uint8_t *buf, size_t n, uint8_t *input);

/* The output and the per-layer checksums as `frontnet-compile run --format json` prints them. */
void fn_print_result(const uint8_t *output);

#endif
