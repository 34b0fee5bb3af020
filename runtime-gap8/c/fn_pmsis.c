/* PMSIS platform layer (GAP8 cluster): L1 and L2 are arrays in their sections, L3 an area of
 * HyperRAM. A transfer between L2 and L1 is a cluster-DMA command, one between L3 and L2 a
 * cluster RAM request (the HyperRAM's uDMA reaches L2 only); a kernel is forked on the cluster
 * team. network_run must be called from cluster core 0 (network_gap8.c sends it as a task).
 *
 * A transfer of the plan is a 3-D strided copy; both engines move 1-D or 2-D blocks whose
 * near side (L1 for the DMA, L2 for the RAM) is contiguous. A transfer becomes one command
 * per block when its rows are contiguous on the near side, otherwise one per row; all but the
 * last command are waited for at once, the last one when the plan waits for the transfer. */
#include <string.h>

#include "fn_runtime.h"
#include "bsp/ram.h"

/* The cluster L1 area the plan uses, allocated when the cluster is open (network_gap8.c); word
 * aligned, as the kernels' word loads need. */
static uint8_t *l1_area;
static uint32_t l1_bytes;

void fn_pmsis_use_l1(void *base, uint32_t bytes) {
    l1_area = base;
    l1_bytes = bytes;
}

/* One slot per transfer in flight (the plan needs at most FN_MAX_IN_FLIGHT); commands move at
 * most fn_max_command_bytes (DMA) or fn_ram_max_command_bytes (HyperRAM), the plan's. */
enum engine { ENGINE_DMA, ENGINE_RAM_READ, ENGINE_RAM_WRITE };

/* A command's engine and where its SDK request lives. */
typedef struct {
    int engine;
    pi_cl_dma_cmd_t *dma;
    pi_cl_ram_req_t *ram;
} request;

/* The slots the master core reads and writes at every transfer live in L1: a cluster core's
 * L2 access waits behind the DMA's own L2 traffic, hundreds of cycles while a transfer runs.
 * The HyperRAM requests (larger, and L3 is slow anyway) stay in L2. */
static PI_L1 struct {
    uint32_t id, busy;
    int engine;
    pi_cl_dma_cmd_t dma;
} slots[FN_MAX_IN_FLIGHT];
static pi_cl_ram_req_t slot_ram[FN_MAX_IN_FLIGHT];

/* Storage for a request waited for at once (on the master's stack, in L1). */
typedef struct {
    pi_cl_dma_cmd_t dma;
    pi_cl_ram_req_t ram;
} request_storage;

static request local_request(int engine, request_storage *storage) {
    request r = {engine, &storage->dma, &storage->ram};
    return r;
}

static request slot_request(uint32_t at) {
    request r = {slots[at].engine, &slots[at].dma, &slot_ram[at]};
    return r;
}

static struct pi_device *ram;
static uint32_t ram_base;

void fn_pmsis_use_ram(struct pi_device *device, uint32_t base) {
    ram = device;
    ram_base = base;
}

static void fail(const char *what) {
    printf("fn_pmsis: %s\n", what);
    pmsis_exit(2);
}

uint8_t *fn_memory(int level) {
    if (level == FN_L3) fail("L3 is not addressable");
    if (level == FN_L1 && !l1_area) fail("no L1 area (network_run_async allocates it)");
    return level == FN_L1 ? l1_area : fn_l2;
}

/* Pointer-wide, so the host shim works on 64-bit too; on the chip this is the SDK's uint32_t. */
static uintptr_t address(const uint8_t *p) {
    return (uintptr_t)p;
}

/* One command: `rows` rows of `len` bytes, `far_stride` apart on the far side, back to back near
 * (a single row when len is a piece of a longer row). */
static void issue(request *r, uintptr_t far, uint32_t far_stride, uintptr_t near, uint32_t len, uint32_t rows,
                  pi_cl_dma_dir_e dir) {
    int flat = rows == 1 || far_stride == len;
    void *p = (void *)(uintptr_t)near;
    if (r->engine == ENGINE_DMA) {
        if (flat)
            pi_cl_dma_cmd(far, near, len * rows, dir, r->dma);
        else
            pi_cl_dma_cmd_2d(far, near, len * rows, far_stride, len, dir, r->dma);
    } else if (r->engine == ENGINE_RAM_READ) {
        if (flat)
            pi_cl_ram_read(ram, (uint32_t)far, p, len * rows, r->ram);
        else
            pi_cl_ram_read_2d(ram, (uint32_t)far, p, len * rows, far_stride, len, r->ram);
    } else {
        if (flat)
            pi_cl_ram_write(ram, (uint32_t)far, p, len * rows, r->ram);
        else
            pi_cl_ram_write_2d(ram, (uint32_t)far, p, len * rows, far_stride, len, r->ram);
    }
}

static void finish(request *r) {
    if (r->engine == ENGINE_DMA)
        pi_cl_dma_cmd_wait(r->dma);
    else if (r->engine == ENGINE_RAM_READ)
        pi_cl_ram_read_wait(r->ram);
    else
        pi_cl_ram_write_wait(r->ram);
}

static request free_slot(uint32_t id, int engine) {
    uint32_t at = 0;
    while (at < FN_MAX_IN_FLIGHT && slots[at].busy) at++;
    if (at == FN_MAX_IN_FLIGHT) fail("more transfers in flight than the plan has");
    slots[at].busy = 1;
    slots[at].id = id;
    slots[at].engine = engine;
    return slot_request(at);
}

/* Copies the cores make themselves (L2 to L2, L1 to L1): the plans have none today. */
static void copy_by_core(uint8_t *d, const uint8_t *s, const fn_copy3d *c) {
    for (uint32_t j = 0; j < c->n2; j++)
        for (uint32_t i = 0; i < c->n1; i++)
            memcpy(d + j * c->dst_stride2 + i * c->dst_stride1, s + j * c->src_stride2 + i * c->src_stride1, c->len);
}

void fn_dma_start(uint32_t id, int src_level, uint32_t src, int dst_level, uint32_t dst, const fn_copy3d *shape) {
    /* The shape lives in L2: read once, not at every command (the issue calls may alias it). */
    const fn_copy3d copy = *shape, *c = &copy;
    if (c->len == 0 || c->n1 == 0 || c->n2 == 0) return;
    if (src_level == dst_level && src_level != FN_L3) {
        copy_by_core(fn_memory(dst_level) + dst, fn_memory(src_level) + src, c);
        return;
    }
    int with_l3 = src_level == FN_L3 || dst_level == FN_L3;
    if (with_l3 && (src_level == FN_L1 || dst_level == FN_L1 || src_level == dst_level))
        fail("the plan moves data between L3 and L1 or within L3; the HyperRAM reaches L2 only");
    if (with_l3 && !ram) fail("the plan uses L3 but no HyperRAM was given (fn_pmsis_use_ram)");
    /* far: the strided side (L2 for the DMA, L3 for the RAM); near: the contiguous side. */
    int near_is_dst = with_l3 ? dst_level == FN_L2 : dst_level == FN_L1;
    int engine = !with_l3 ? ENGINE_DMA : (near_is_dst ? ENGINE_RAM_READ : ENGINE_RAM_WRITE);
    pi_cl_dma_dir_e dir = near_is_dst ? PI_CL_DMA_DIR_EXT2LOC : PI_CL_DMA_DIR_LOC2EXT;
    uint32_t far_off = near_is_dst ? src : dst, near_off = near_is_dst ? dst : src;
    uintptr_t far = with_l3 ? ram_base + far_off : address(fn_l2 + far_off);
    uintptr_t near = address(fn_memory(near_is_dst ? dst_level : src_level) + near_off);
    uint32_t far1 = near_is_dst ? c->src_stride1 : c->dst_stride1, far2 = near_is_dst ? c->src_stride2 : c->dst_stride2;
    uint32_t near1 = near_is_dst ? c->dst_stride1 : c->src_stride1, near2 = near_is_dst ? c->dst_stride2 : c->src_stride2;
    /* Rows per command: a whole block when its rows are contiguous near and fit one command. */
    uint32_t most = with_l3 ? fn_ram_max_command_bytes : fn_max_command_bytes;
    uint32_t rows = (near1 == c->len && c->len * c->n1 <= most) ? c->n1 : 1;
    /* A row longer than one command moves goes as pieces (rows is then 1). */
    uint32_t piece = c->len < most ? c->len : most;
    request_storage storage;
    request now = local_request(engine, &storage);
    for (uint32_t j = 0; j < c->n2; j++)
        for (uint32_t i = 0; i < c->n1; i += rows)
            for (uint32_t p = 0; p < c->len; p += piece) {
                uintptr_t f = far + j * far2 + i * far1 + p, n = near + j * near2 + i * near1 + p;
                uint32_t len = c->len - p < piece ? c->len - p : piece;
                if (j + 1 == c->n2 && i + rows >= c->n1 && p + piece >= c->len) {
                    request slot = free_slot(id, engine);
                    issue(&slot, f, far1, n, len, rows, dir);
                } else {
                    issue(&now, f, far1, n, len, rows, dir);
                    finish(&now);
                }
            }
}

void fn_dma_wait(uint32_t id) {
    for (uint32_t i = 0; i < FN_MAX_IN_FLIGHT; i++)
        if (slots[i].busy && slots[i].id == id) {
            request r = slot_request(i);
            finish(&r);
            slots[i].busy = 0;
        }
}

/* A blocking copy between HyperRAM and a buffer, through the same requests as transfers. */
static void ram_copy(int engine, uint32_t offset, uint8_t *buf, uint32_t bytes) {
    if (!ram) fail("the plan uses L3 but no HyperRAM was given (fn_pmsis_use_ram)");
    request_storage storage;
    request r = local_request(engine, &storage);
    for (uint32_t at = 0; at < bytes; at += fn_ram_max_command_bytes) {
        uint32_t len = bytes - at < fn_ram_max_command_bytes ? bytes - at : fn_ram_max_command_bytes;
        issue(&r, ram_base + offset + at, len, address(buf + at), len, 1, PI_CL_DMA_DIR_EXT2LOC);
        finish(&r);
    }
}

/* A copy between two L2 buffers as cluster-DMA round trips through the L1 area: a core reaches
 * L2 at several cycles a byte, the DMA at several bytes a cycle. Only for network_run's frame
 * and result, when no layer holds L1; byte-wise when there is no L1 area. */
static void l2_copy(uint8_t *dst, const uint8_t *src, uint32_t bytes) {
    uint32_t room = l1_bytes < fn_max_command_bytes ? l1_bytes : fn_max_command_bytes;
    if (!l1_area || room < 4) {
        memcpy(dst, src, bytes);
        return;
    }
    request_storage storage;
    request r = local_request(ENGINE_DMA, &storage);
    for (uint32_t at = 0; at < bytes; at += room) {
        uint32_t len = bytes - at < room ? bytes - at : room;
        issue(&r, address(src + at), len, address(l1_area), len, 1, PI_CL_DMA_DIR_EXT2LOC);
        finish(&r);
        issue(&r, address(dst + at), len, address(l1_area), len, 1, PI_CL_DMA_DIR_LOC2EXT);
        finish(&r);
    }
}

void fn_store(int level, uint32_t offset, const void *src, uint32_t bytes) {
    if (level == FN_L3)
        ram_copy(ENGINE_RAM_WRITE, offset, (uint8_t *)(uintptr_t)src, bytes);
    else if (level == FN_L2)
        l2_copy(fn_l2 + offset, src, bytes);
    else
        memcpy(fn_memory(level) + offset, src, bytes);
}

void fn_load(int level, uint32_t offset, void *dst, uint32_t bytes) {
    if (level == FN_L3)
        ram_copy(ENGINE_RAM_READ, offset, dst, bytes);
    else if (level == FN_L2)
        l2_copy(dst, fn_l2 + offset, bytes);
    else
        memcpy(dst, fn_memory(level) + offset, bytes);
}

void fn_parallel(uint32_t cores, void (*body)(void *), void *arg) {
    pi_cl_team_fork((int)cores, body, arg);
}

uint32_t fn_core_id(void) {
    return (uint32_t)pi_core_id();
}

/* The cluster core's cycle counter, started by the caller (network_gap8.c) with pi_perf_start. */
uint32_t fn_cycles(void) {
    return (uint32_t)pi_perf_read(PI_PERF_CYCLES);
}
