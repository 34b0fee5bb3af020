/* The PMSIS shim's state, one copy for the whole program: see pmsis.h. */
#include "pmsis.h"

pi_cl_dma_cmd_t *pi_shim_pending[PI_SHIM_MAX_PENDING];
uint8_t pi_shim_ram[PI_SHIM_RAM_BYTES];
uint32_t pi_shim_ram_top;
#ifdef PI_SHIM_THREADS
__thread uint32_t pi_shim_core; /* each thread is one core */
#else
uint32_t pi_shim_core;
#endif
pi_fs_file_t pi_shim_open_file;
