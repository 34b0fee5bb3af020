/* Frame input and result output of main.c. */
#ifndef FN_IO_H
#define FN_IO_H

#include <stddef.h>
#include <stdint.h>

#include "network.h"

/* A binary 8-bit PGM (P5, comments allowed) of exactly the network's pixels, or exactly
 * NETWORK_INPUT_BYTES raw bytes (uint8, HWC), into `input`. Non-zero (and a message naming what
 * was expected) for anything else: a wrong size, a text file, a DORY input.txt. */
int fn_parse_frame(const uint8_t *buf, size_t n, uint8_t *input);

/* The output and the per-layer checksums as `frontnet-compile run --format json` prints them,
 * with each layer's cycles, the whole run's and the network's alone (the run's less the
 * checksums'; 0 where the platform has no counter). */
void fn_print_result(const uint8_t *output, uint32_t cluster_cycles);

/* The layers' CRC-32s after a run, as a C header (expected_crc.h) for a build on the chip. */
void fn_print_crc_header(void);

#ifdef FN_EXPECTED_CRC
/* Compares the layers' CRC-32s with expected_crc.h, prints the mismatches; how many there were. */
unsigned fn_check_crcs(void);
#endif

#endif
