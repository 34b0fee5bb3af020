/* NOT the GAP SDK. A shim of exactly the PMSIS calls the emitted code makes, so the very sources
 * built for GAP8 (network.c, fn_pmsis.c, main.c, ...) also build with the host C compiler
 * (`make host`) and for bare-metal 32-bit RISC-V under QEMU (`make qemu`). It follows the
 * documented semantics, stricter where it can be: a DMA command's or RAM request's data lands
 * only when it is waited for, and the cluster's cores run one after the other (or as threads).
 * The flash's read-only file system reads the files from PI_SHIM_FLASH_DIR (the folder, set by
 * the Makefile), or on bare metal from the image. It models no timing: the cycle counter reads the
 * instructions retired on RV32 (see pi_perf_read), 0 on the host.
 * Addresses are pointer-wide (the SDK's are uint32_t: the same width on the chip), so the shim
 * also runs on a 64-bit host. Its state (commands in flight, the RAM, the running core) lives
 * in pmsis_shim.c, shared by all files. */
#ifndef FN_PMSIS_SHIM_H
#define FN_PMSIS_SHIM_H

#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define PI_L1
#define PI_L2

struct pi_device { void *config; };

/* Clocks, supply voltage and time. The shim keeps a virtual clock in microseconds: it advances
 * only as the camera delivers frames (bsp/camera/himax.h) and, on RV32, by a cluster task's
 * instructions retired at the cluster clock set here -- so a run's timeline is repeatable. */
typedef enum { PI_FREQ_DOMAIN_FC = 0, PI_FREQ_DOMAIN_CL = 1, PI_FREQ_DOMAIN_PERIPH = 2 } pi_freq_domain_e;
typedef enum { PI_PMU_DOMAIN_FC = 0, PI_PMU_DOMAIN_CL = 1 } pi_pmu_domain_e;
extern uint64_t pi_shim_time_us;
extern uint32_t pi_shim_freq_hz[3];
extern uint32_t pi_shim_voltage_mv;
static inline int32_t pi_freq_set(pi_freq_domain_e domain, uint32_t freq) {
    if ((unsigned)domain > 2 || freq == 0) return -1;
    pi_shim_freq_hz[domain] = freq;
    return 0;
}
static inline uint32_t pi_freq_get(pi_freq_domain_e domain) { return (unsigned)domain > 2 ? 0 : pi_shim_freq_hz[domain]; }
/* The voltage is kept, not checked: the compiler picks it from the target file's operating points. */
static inline int pi_pmu_voltage_set(pi_pmu_domain_e domain, uint32_t voltage) {
    if (domain != PI_PMU_DOMAIN_FC || voltage == 0) return -1;
    pi_shim_voltage_mv = voltage;
    return 0;
}
static inline unsigned int pi_time_get_us(void) { return (unsigned int)pi_shim_time_us; }
/* Writes one line of the run's timeline (the virtual clock and what happened) to stderr. */
static inline void pi_shim_event(const char *what, int frame) {
    fprintf(stderr, "timeline %10lu us: %s %d\n", (unsigned long)pi_shim_time_us, what, frame);
}


/* What a 2-D command does: `size` bytes in rows of `length`, `stride` apart on the far side and
 * back to back on the near side, copied far → near when `to_near`, else near → far. */
static inline void pi_shim_copy_rows(uint8_t *far, uint8_t *near, uint32_t size, uint32_t stride, uint32_t length,
                                      int to_near) {
    for (uint32_t row = 0; row < size / length; row++) {
        if (to_near)
            memcpy(near + row * length, far + row * stride, length);
        else
            memcpy(far + row * stride, near + row * length, length);
    }
}

/* Cluster DMA. ext: the L2 side, strided in 2-D commands; loc: the L1 side, contiguous. */
typedef enum { PI_CL_DMA_DIR_LOC2EXT = 0, PI_CL_DMA_DIR_EXT2LOC = 1 } pi_cl_dma_dir_e;

typedef struct {
    uintptr_t ext, loc;
    uint32_t size, stride, length, dir;
} pi_cl_dma_cmd_t;

/* Commands started and not yet waited for (the SDK needs no initialisation of a command, so
 * the shim keeps this list itself rather than trusting a field of it). */
#define PI_SHIM_MAX_PENDING 64
extern pi_cl_dma_cmd_t *pi_shim_pending[PI_SHIM_MAX_PENDING];

static inline int pi_shim_find(const pi_cl_dma_cmd_t *cmd) {
    for (int i = 0; i < PI_SHIM_MAX_PENDING; i++)
        if (pi_shim_pending[i] == cmd) return i;
    return -1;
}

static inline void pi_cl_dma_cmd_2d(uintptr_t ext, uintptr_t loc, uint32_t size, uint32_t stride, uint32_t length,
                                    pi_cl_dma_dir_e dir, pi_cl_dma_cmd_t *cmd) {
    if (pi_shim_find(cmd) >= 0) { printf("pmsis shim: a DMA command reused before it was waited for\n"); exit(3); }
    if (length == 0 || size % length != 0) { printf("pmsis shim: 2-D size %u is not a multiple of length %u\n", (unsigned)size, (unsigned)length); exit(3); }
    int free_at = pi_shim_find(NULL);
    if (free_at < 0) { printf("pmsis shim: more than %d DMA commands in flight\n", PI_SHIM_MAX_PENDING); exit(3); }
    cmd->ext = ext, cmd->loc = loc, cmd->size = size, cmd->stride = stride, cmd->length = length, cmd->dir = (uint32_t)dir;
    pi_shim_pending[free_at] = cmd;
}

static inline void pi_cl_dma_cmd(uintptr_t ext, uintptr_t loc, uint32_t size, pi_cl_dma_dir_e dir, pi_cl_dma_cmd_t *cmd) {
    pi_cl_dma_cmd_2d(ext, loc, size, size, size, dir, cmd);
}

/* The data moves now: a kernel that read a buffer before waiting for it would see stale bytes. */
static inline void pi_cl_dma_cmd_wait(pi_cl_dma_cmd_t *cmd) {
    int at = pi_shim_find(cmd);
    if (at < 0) return;
    pi_shim_copy_rows((uint8_t *)(uintptr_t)cmd->ext, (uint8_t *)(uintptr_t)cmd->loc, cmd->size, cmd->stride, cmd->length,
                       cmd->dir == PI_CL_DMA_DIR_EXT2LOC);
    pi_shim_pending[at] = NULL;
}

/* HyperRAM: an array here; requests from the cluster land when waited for, like DMA commands.
 * In 2-D requests the stride applies on the RAM side, the L2 side is contiguous. */
#ifndef PI_SHIM_RAM_BYTES
#define PI_SHIM_RAM_BYTES (8u << 20) /* the AI-deck's HyperRAM */
#endif
extern uint8_t pi_shim_ram[PI_SHIM_RAM_BYTES];
extern uint32_t pi_shim_ram_top;

struct pi_hyperram_conf { int unused; };
typedef struct {
    uintptr_t addr;
    uint32_t ram_addr, size, stride, length, write, pending;
} pi_cl_ram_req_t;

static inline void pi_hyperram_conf_init(struct pi_hyperram_conf *conf) { conf->unused = 0; }
static inline int pi_ram_open(struct pi_device *device) { (void)device; return 0; }

static inline int pi_ram_alloc(struct pi_device *device, uint32_t *addr, uint32_t size) {
    (void)device;
    if (size > PI_SHIM_RAM_BYTES - pi_shim_ram_top) return -1;
    *addr = pi_shim_ram_top;
    pi_shim_ram_top += (size + 3u) & ~3u;
    return 0;
}

/* A bump allocator: only the last chunk can be freed (all the emitted code does). */
static inline int32_t pi_ram_free(struct pi_device *device, uint32_t addr, uint32_t size) {
    (void)device;
    if (addr + ((size + 3u) & ~3u) != pi_shim_ram_top) { printf("pmsis shim: RAM freed out of order\n"); exit(3); }
    pi_shim_ram_top = addr;
    return 0;
}
static inline void pi_ram_close(struct pi_device *device) { (void)device; }

static inline void pi_shim_ram_request(uint32_t ram_addr, void *addr, uint32_t size, uint32_t stride, uint32_t length,
                                        uint32_t write, pi_cl_ram_req_t *req) {
    uint32_t rows = length ? size / length : 0;
    if (length == 0 || size % length != 0 || ram_addr + (rows - 1) * stride + length > pi_shim_ram_top) {
        printf("pmsis shim: RAM request outside the allocated RAM or with a bad 2-D shape (address %u, size %u, stride %u, length %u)\n", (unsigned)ram_addr, (unsigned)size, (unsigned)stride, (unsigned)length);
        exit(3);
    }
    req->ram_addr = ram_addr, req->addr = (uintptr_t)addr, req->size = size, req->stride = stride;
    req->length = length, req->write = write, req->pending = 1;
}

static inline void pi_shim_ram_wait(pi_cl_ram_req_t *req) {
    if (!req->pending) { printf("pmsis shim: a RAM request waited for twice or never started\n"); exit(3); }
    pi_shim_copy_rows(pi_shim_ram + req->ram_addr, (uint8_t *)(uintptr_t)req->addr, req->size, req->stride, req->length,
                       !req->write);
    req->pending = 0;
}

static inline void pi_cl_ram_read(struct pi_device *device, uint32_t ram_addr, void *addr, uint32_t size, pi_cl_ram_req_t *req) {
    (void)device;
    pi_shim_ram_request(ram_addr, addr, size, size, size, 0, req);
}
static inline void pi_cl_ram_write(struct pi_device *device, uint32_t ram_addr, void *addr, uint32_t size, pi_cl_ram_req_t *req) {
    (void)device;
    pi_shim_ram_request(ram_addr, addr, size, size, size, 1, req);
}
static inline void pi_cl_ram_read_2d(struct pi_device *device, uint32_t ram_addr, void *addr, uint32_t size, uint32_t stride,
                                     uint32_t length, pi_cl_ram_req_t *req) {
    (void)device;
    pi_shim_ram_request(ram_addr, addr, size, stride, length, 0, req);
}
static inline void pi_cl_ram_write_2d(struct pi_device *device, uint32_t ram_addr, void *addr, uint32_t size, uint32_t stride,
                                      uint32_t length, pi_cl_ram_req_t *req) {
    (void)device;
    pi_shim_ram_request(ram_addr, addr, size, stride, length, 1, req);
}
static inline void pi_cl_ram_read_wait(pi_cl_ram_req_t *req) { pi_shim_ram_wait(req); }
static inline void pi_cl_ram_write_wait(pi_cl_ram_req_t *req) { pi_shim_ram_wait(req); }

/* The fabric controller's blocking RAM copies (the data moves at once). */
static inline void pi_ram_write(struct pi_device *device, uint32_t ram_addr, void *data, uint32_t size) {
    pi_cl_ram_req_t req;
    pi_cl_ram_write(device, ram_addr, data, size, &req);
    pi_shim_ram_wait(&req);
}
static inline void pi_ram_read(struct pi_device *device, uint32_t ram_addr, void *data, uint32_t size) {
    pi_cl_ram_req_t req;
    pi_cl_ram_read(device, ram_addr, data, size, &req);
    pi_shim_ram_wait(&req);
}

/* HyperFlash and its read-only file system (readfs): a file of the flash image is a file of
 * PI_SHIM_FLASH_DIR, read with stdio; with PI_SHIM_EMBEDDED_FLASH (bare metal, no files) an
 * entry of pi_shim_flash_files, made by `fn_embed --flash` (flash_data.c). */
#ifndef PI_SHIM_FLASH_DIR
#define PI_SHIM_FLASH_DIR "."
#endif
typedef struct {
    const char *name;
    const unsigned char *data;
    unsigned long size;
} pi_shim_flash_file;
struct pi_hyperflash_conf { int unused; };
static inline void pi_hyperflash_conf_init(struct pi_hyperflash_conf *conf) { conf->unused = 0; }
static inline int32_t pi_flash_open(struct pi_device *device) { (void)device; return 0; }
static inline void pi_flash_close(struct pi_device *device) { (void)device; }

typedef enum { PI_FS_READ_ONLY = 0, PI_FS_HOST = 1 } pi_fs_type_e;
struct pi_fs_conf { pi_fs_type_e type; struct pi_device *flash; };
struct pi_readfs_conf { struct pi_fs_conf fs; };
typedef struct {
    int open;
    FILE *file;                       /* from PI_SHIM_FLASH_DIR */
    const pi_shim_flash_file *image;  /* or embedded */
    unsigned long at;
} pi_fs_file_t;
#define PI_FS_FLAGS_READ 0

static inline void pi_readfs_conf_init(struct pi_readfs_conf *conf) {
    conf->fs.type = PI_FS_READ_ONLY;
    conf->fs.flash = NULL;
}

static inline int32_t pi_fs_mount(struct pi_device *device) {
    const struct pi_fs_conf *conf = device->config;
    if (!conf || !conf->flash) { printf("pmsis shim: a file system mounted without its flash device\n"); exit(3); }
    return 0;
}
static inline void pi_fs_unmount(struct pi_device *device) { (void)device; }

/* One file open at a time is all the emitted code needs. */
extern pi_fs_file_t pi_shim_open_file;

#ifdef PI_SHIM_EMBEDDED_FLASH
extern const pi_shim_flash_file pi_shim_flash_files[];
extern const unsigned pi_shim_flash_count;
#endif

static inline pi_fs_file_t *pi_fs_open(struct pi_device *device, const char *name, int flags) {
    (void)device;
    pi_fs_file_t *f = &pi_shim_open_file;
    if (flags != PI_FS_FLAGS_READ || f->open) return NULL;
    f->file = NULL, f->image = NULL, f->at = 0;
#ifdef PI_SHIM_EMBEDDED_FLASH
    for (unsigned i = 0; i < pi_shim_flash_count; i++)
        if (strcmp(pi_shim_flash_files[i].name, name) == 0) f->image = &pi_shim_flash_files[i];
    f->open = f->image != NULL;
#else
    char path[512];
    snprintf(path, sizeof path, "%s/%s", PI_SHIM_FLASH_DIR, name);
    f->file = fopen(path, "rb");
    f->open = f->file != NULL;
#endif
    return f->open ? f : NULL;
}

static inline int32_t pi_fs_read(pi_fs_file_t *file, void *buffer, uint32_t size) {
    if (file->file) return (int32_t)fread(buffer, 1, size, file->file);
    unsigned long left = file->image->size - file->at, n = size < left ? size : left;
    memcpy(buffer, file->image->data + file->at, n);
    file->at += n;
    return (int32_t)n;
}

static inline void pi_fs_close(pi_fs_file_t *file) {
    if (file->file) fclose(file->file);
    file->open = 0, file->file = NULL, file->image = NULL;
}

/* The GAP8 toolchain's XpulpV2 builtins the kernels use under FN_XPULPV2, emulated with the
 * GCC/Clang vector extension so that path builds and runs off-chip too. sdotusp4: acc + sum
 * a[i] * b[i], a unsigned, b signed. */
#ifdef FN_XPULPV2
typedef unsigned char pi_shim_v4u __attribute__((vector_size(4)));
typedef signed char pi_shim_v4s __attribute__((vector_size(4)));
static inline int pi_shim_sdotusp4(pi_shim_v4u a, pi_shim_v4s b, int acc) {
    return acc + a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3];
}
#define __builtin_pulp_sdotusp4(a, b, acc) pi_shim_sdotusp4((a), (b), (acc))
/* The lane-wise unsigned maximum of two byte vectors (pv.maxu.b). */
static inline pi_shim_v4u pi_shim_maxu4(pi_shim_v4u a, pi_shim_v4u b) {
    return (pi_shim_v4u){a[0] > b[0] ? a[0] : b[0], a[1] > b[1] ? a[1] : b[1], a[2] > b[2] ? a[2] : b[2],
                         a[3] > b[3] ? a[3] : b[3]};
}
#define __builtin_pulp_maxu4(a, b) pi_shim_maxu4((a), (b))
/* p.clipur: x clipped to [0, hi] (hi >= 0). */
static inline int pi_shim_clipu_r(int x, int hi) {
    return x < 0 ? 0 : (x > hi ? hi : x);
}
#define __builtin_pulp_clipu_r(x, hi) pi_shim_clipu_r((x), (hi))
#endif

/* The cluster team: its cores run one after the other, or with PI_SHIM_THREADS (host only,
 * link with -pthread) as threads at once, so a kernel that reads what another core has not
 * finished writing shows up (the more surely under -fsanitize=thread). */
#define PI_SHIM_MAX_CORES 8

#ifdef PI_SHIM_THREADS
#include <pthread.h>
extern __thread uint32_t pi_shim_core;

typedef struct {
    void (*entry)(void *);
    void *arg;
    uint32_t id;
} pi_shim_worker;

static inline void *pi_shim_run_core(void *worker) {
    pi_shim_worker *w = worker;
    pi_shim_core = w->id;
    w->entry(w->arg);
    return NULL;
}
#else
extern uint32_t pi_shim_core;
#endif

static inline int pi_core_id(void) {
    return (int)pi_shim_core;
}

static inline void pi_cl_team_fork(int nb_cores, void (*entry)(void *), void *arg) {
    if (nb_cores < 1 || nb_cores > PI_SHIM_MAX_CORES) { printf("pmsis shim: a fork on %d cores\n", nb_cores); exit(3); }
#ifdef PI_SHIM_THREADS
    pthread_t threads[PI_SHIM_MAX_CORES];
    pi_shim_worker workers[PI_SHIM_MAX_CORES];
    for (int i = 1; i < nb_cores; i++) {
        workers[i].entry = entry, workers[i].arg = arg, workers[i].id = (uint32_t)i;
        if (pthread_create(&threads[i], NULL, pi_shim_run_core, &workers[i])) { printf("pmsis shim: no thread\n"); exit(3); }
    }
    entry(arg); /* core 0 is the caller, as on the chip */
    for (int i = 1; i < nb_cores; i++) pthread_join(threads[i], NULL);
#else
    for (pi_shim_core = 0; pi_shim_core < (uint32_t)nb_cores; pi_shim_core++) entry(arg);
    pi_shim_core = 0;
#endif
}

/* Cluster device and tasks, run to completion when sent. */
struct pi_cluster_conf { int id; };
struct pi_cluster_task {
    void (*entry)(void *);
    void *arg;
    void *stacks;
    uint32_t stack_size, slave_stack_size; /* the master core's, each worker's; 0: the SDK's defaults */
};

static inline void pi_cluster_conf_init(struct pi_cluster_conf *conf) { conf->id = 0; }
static inline void pi_open_from_conf(struct pi_device *device, void *conf) { device->config = conf; }
static inline int pi_cluster_open(struct pi_device *device) { (void)device; return 0; }
static inline void pi_cluster_close(struct pi_device *device) { (void)device; }

/* The cluster's L1 heap: the C heap, so the sanitizers see an area's exact bounds; 4-byte
 * aligned as the SDK's is. */
static inline void *pi_cl_l1_malloc(struct pi_device *device, uint32_t size) {
    (void)device;
    return malloc(size ? size : 4u);
}

static inline struct pi_cluster_task *pi_cluster_task(struct pi_cluster_task *task, void (*entry)(void *), void *arg) {
    task->entry = entry, task->arg = arg;
    task->stacks = NULL, task->stack_size = 0, task->slave_stack_size = 0;
    return task;
}

/* The workers' stack size (and caller-allocated stacks, or NULL for the runtime's), as the SDK's. */
static inline struct pi_cluster_task *pi_cluster_task_stacks(struct pi_cluster_task *task, void *stacks, int stack_size) {
    task->stacks = stacks, task->slave_stack_size = (uint32_t)stack_size;
    return task;
}

/* Fabric-controller tasks: the asynchronous send runs the cluster task, then pushes `done`. */
/* `capture`: a camera capture this task ends (its frame lands when the task is waited for). */
typedef struct { int blocked, pushed, capture; } pi_task_t;

static inline pi_task_t *pi_task_block(pi_task_t *task) {
    task->blocked = 1, task->pushed = 0, task->capture = 0;
    return task;
}

void pi_shim_camera_land(pi_task_t *task);
static inline void pi_task_wait_on(pi_task_t *task) {
    if (task->blocked && task->capture) pi_shim_camera_land(task);
    if (!task->blocked || !task->pushed) { printf("pmsis shim: waited on a task that was never pushed\n"); exit(3); }
}

/* A task must say its stacks (the shim insists, so the emitted code cannot forget them). */
static inline void pi_shim_check_stacks(const struct pi_cluster_task *task) {
    if (!task->stack_size || !task->slave_stack_size) {
        printf("pmsis shim: a cluster task sent without its stack sizes\n");
        exit(3);
    }
}

static inline unsigned int pi_perf_read(int event);
/* Runs a cluster task; under PI_SHIM_TIMELINE it is logged and, on RV32, the virtual clock
 * advances by its instructions retired at the cluster clock. */
static inline void pi_shim_run_task(struct pi_cluster_task *task) {
    pi_shim_check_stacks(task);
#ifdef PI_SHIM_TIMELINE
    static int tasks;
    pi_shim_event("cluster: task started, frame", tasks);
    unsigned int before = pi_perf_read(0);
    task->entry(task->arg);
    uint32_t mhz = pi_shim_freq_hz[PI_FREQ_DOMAIN_CL] / 1000000u;
    if (mhz) pi_shim_time_us += (pi_perf_read(0) - before) / mhz; /* no clock set: no time */
    pi_shim_event("cluster: task done, frame", tasks++);
#else
    task->entry(task->arg);
#endif
}

static inline int pi_cluster_send_task_to_cl_async(struct pi_device *device, struct pi_cluster_task *task, pi_task_t *done) {
    (void)device;
    pi_shim_run_task(task);
    done->pushed = 1;
    return 0;
}

static inline int pi_cluster_send_task_to_cl(struct pi_device *device, struct pi_cluster_task *task) {
    (void)device;
    pi_shim_run_task(task);
    return 0;
}

/* Performance counters: on 32-bit RISC-V the instructions retired (`make qemu` runs QEMU with
 * -icount, so the count is exact and repeatable) -- a measure of the code's work, not GAP8
 * cycles (no SIMD, no hardware loops, one core running every core's share); 0 on the host. */
#define PI_PERF_CYCLES 0
static inline void pi_perf_conf(unsigned events) { (void)events; }
static inline void pi_perf_reset(void) {}
static inline void pi_perf_start(void) {}
static inline void pi_perf_stop(void) {}
static inline unsigned int pi_perf_read(int event) {
    (void)event;
#if defined(__riscv) && __riscv_xlen == 32
    unsigned int n;
    /* rv32imac names no CSR extension (the multilib has none): enable Zicsr for this one read. */
    __asm__ volatile(".option push\n.option arch, +zicsr\ncsrr %0, minstret\n.option pop" : "=r"(n));
    return n;
#else
    return 0;
#endif
}

/* UART. On the host the bytes go to the file PI_SHIM_UART_FILE names (default uart.bin); on bare
 * metal to the console, one `uart <hex>` line per write (`fn_embed --uart-bytes` turns a log
 * back into the byte stream). */
struct pi_uart_conf {
    uint32_t baudrate_bps;
    uint8_t stop_bit_count, parity_mode, word_size, enable_rx, enable_tx, uart_id;
};
static inline void pi_uart_conf_init(struct pi_uart_conf *conf) {
    conf->baudrate_bps = 115200, conf->stop_bit_count = 1, conf->parity_mode = 0, conf->word_size = 8;
    conf->enable_rx = 0, conf->enable_tx = 1, conf->uart_id = 0;
}
extern FILE *pi_shim_uart;
int pi_uart_open(struct pi_device *device);
int pi_uart_write(struct pi_device *device, void *buffer, uint32_t size);
void pi_uart_close(struct pi_device *device);

/* Start-up and exit. */
static inline int pmsis_kickoff(void *entry) {
    ((void (*)(void))entry)();
    return 0;
}

static inline void pmsis_exit(int status) {
    exit(status);
}

#endif
