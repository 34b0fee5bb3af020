/* The PMSIS stand-in's state, one copy for the whole program: see pmsis.h. */
#include "pmsis.h"

pi_cl_dma_cmd_t *pi_check_pending[PI_CHECK_MAX_PENDING];
uint8_t pi_check_ram[PI_CHECK_RAM_BYTES];
uint32_t pi_check_ram_top;
uint32_t pi_check_core;
