/* The PMSIS shim's state, one copy for the whole program, and its devices that keep state
 * (camera, UART): see pmsis.h. */
#include "pmsis.h"
#include "bsp/camera/himax.h"

pi_cl_dma_cmd_t *pi_shim_pending[PI_SHIM_MAX_PENDING];
uint8_t pi_shim_ram[PI_SHIM_RAM_BYTES];
uint32_t pi_shim_ram_top;
#ifdef PI_SHIM_THREADS
__thread uint32_t pi_shim_core; /* each thread is one core */
#else
uint32_t pi_shim_core;
#endif
pi_fs_file_t pi_shim_open_file;
uint64_t pi_shim_time_us;
uint32_t pi_shim_freq_hz[3]; /* 0 until pi_freq_set */
uint32_t pi_shim_voltage_mv;

/* ---- UART ------------------------------------------------------------------------------- */
FILE *pi_shim_uart;

int pi_uart_open(struct pi_device *device) {
    const struct pi_uart_conf *conf = (const struct pi_uart_conf *)device->config;
    if (!conf || !conf->enable_tx || conf->baudrate_bps == 0) return -1;
#ifndef PI_SHIM_EMBEDDED_FLASH
    const char *path = getenv("PI_SHIM_UART_FILE");
    pi_shim_uart = fopen(path && *path ? path : "uart.bin", "wb");
    if (!pi_shim_uart) return -1;
#endif
    return 0;
}

int pi_uart_write(struct pi_device *device, void *buffer, uint32_t size) {
    (void)device;
    const uint8_t *bytes = (const uint8_t *)buffer;
#ifdef PI_SHIM_EMBEDDED_FLASH
    printf("uart ");
    for (uint32_t i = 0; i < size; i++) printf("%02x", bytes[i]);
    printf("\n");
    return 0;
#else
    if (!pi_shim_uart) return -1;
    int ok = fwrite(bytes, 1, size, pi_shim_uart) == size;
    fflush(pi_shim_uart);
    return ok ? 0 : -1;
#endif
}

void pi_uart_close(struct pi_device *device) {
    (void)device;
    if (pi_shim_uart) fclose(pi_shim_uart);
    pi_shim_uart = NULL;
}

/* ---- camera ----------------------------------------------------------------------------- */
#define PI_SHIM_CAMERA_REGS 0x4000u
static uint8_t camera_regs[PI_SHIM_CAMERA_REGS];
static int camera_open, camera_started;
static int frames_delivered;
static uint64_t last_capture_end;
static struct {
    uint8_t *buffer;
    uint32_t size;
    uint64_t requested;
    pi_task_t *task;
} pending_capture;

static uint64_t frame_period_us(void) {
    unsigned fps = 30;
#ifndef PI_SHIM_EMBEDDED_FLASH
    const char *env = getenv("PI_SHIM_CAMERA_FPS");
    if (env && atoi(env) > 0) fps = (unsigned)atoi(env);
#endif
    return 1000000u / fps;
}

int pi_camera_open(struct pi_device *device) {
    (void)device;
    camera_open = 1;
    return 0;
}

void pi_camera_close(struct pi_device *device) {
    (void)device;
    camera_open = 0;
}

void pi_camera_control(struct pi_device *device, pi_camera_cmd_e cmd, void *arg) {
    (void)device, (void)arg;
    if (cmd == PI_CAMERA_CMD_START) camera_started = 1;
    if (cmd == PI_CAMERA_CMD_STOP) camera_started = 0;
}

int32_t pi_camera_reg_set(struct pi_device *device, uint32_t addr, uint8_t *value) {
    (void)device;
    if (!camera_open || addr >= PI_SHIM_CAMERA_REGS) return -1;
    camera_regs[addr] = *value;
    return 0;
}

int32_t pi_camera_reg_get(struct pi_device *device, uint32_t addr, uint8_t *value) {
    (void)device;
    if (!camera_open || addr >= PI_SHIM_CAMERA_REGS) return -1;
    *value = camera_regs[addr];
    return 0;
}

void pi_camera_capture_async(struct pi_device *device, void *buffer, uint32_t size, pi_task_t *task) {
    (void)device;
    if (!camera_open || pending_capture.task) {
        printf("pmsis shim: a capture on a closed camera or while another is queued\n");
        exit(3);
    }
    pending_capture.buffer = (uint8_t *)buffer, pending_capture.size = size;
    pending_capture.requested = pi_shim_time_us, pending_capture.task = task;
    task->capture = 1;
    pi_shim_event("camera: capture queued, frame", frames_delivered);
}

/* The bytes of frame `index` (a whole PGM file), or NULL after the last. `*bytes` its size;
 * `scratch` holds it when read from a file. */
static const uint8_t *frame_file(int index, uint8_t *scratch, uint32_t cap, uint32_t *bytes) {
#ifdef PI_SHIM_EMBEDDED_FLASH
    (void)scratch, (void)cap;
    char name[40];
    snprintf(name, sizeof name, "camera_frame_%d.pgm", index);
    for (unsigned i = 0; i < pi_shim_flash_count; i++)
        if (strcmp(pi_shim_flash_files[i].name, name) == 0) {
            *bytes = (uint32_t)pi_shim_flash_files[i].size;
            return pi_shim_flash_files[i].data;
        }
    return NULL;
#else
    const char *list = getenv("PI_SHIM_CAMERA_FRAMES");
    if (!list) return NULL;
    char path[512];
    for (int i = 0;; i++) {
        while (*list == ' ') list++;
        size_t n = strcspn(list, " ");
        if (n == 0) return NULL;
        if (i == index) {
            if (n >= sizeof path) return NULL;
            memcpy(path, list, n);
            path[n] = 0;
            FILE *f = fopen(path, "rb");
            if (!f) {
                printf("pmsis shim: cannot open camera frame %s\n", path);
                exit(3);
            }
            *bytes = (uint32_t)fread(scratch, 1, cap, f);
            fclose(f);
            return scratch;
        }
        list += n;
    }
#endif
}

/* The next number of a PGM header from `*at`: whitespace and `#` comment lines before it are
 * skipped (as the Netpbm format allows, and as frontnet-compile run reads them); -1 if none. */
static long pgm_number(const uint8_t *file, uint32_t bytes, uint32_t *at) {
    while (*at < bytes) {
        uint8_t c = file[*at];
        if (c == '#') {
            while (*at < bytes && file[*at] != '\n') ++*at;
        } else if (c == ' ' || c == '\t' || c == '\r' || c == '\n') {
            ++*at;
        } else {
            break;
        }
    }
    long value = -1;
    for (; *at < bytes && file[*at] >= '0' && file[*at] <= '9' && value < 1000000L; ++*at)
        value = (value < 0 ? 0 : value * 10) + (file[*at] - '0');
    return value;
}

/* A binary PGM's pixels, which must be exactly `size` bytes; exits naming the frame otherwise.
 * Any file `frontnet-compile run` reads as a PGM works: comments, maxval up to 255. */
static const uint8_t *pgm_pixels(const uint8_t *file, uint32_t bytes, uint32_t size, int index) {
    uint32_t at = 2;
    long w = -1, h = -1, maxval = -1;
    if (bytes >= 2 && file[0] == 'P' && file[1] == '5') {
        w = pgm_number(file, bytes, &at);
        h = pgm_number(file, bytes, &at);
        maxval = pgm_number(file, bytes, &at);
    }
    if (w <= 0 || h <= 0 || maxval <= 0 || maxval > 255 || at >= bytes) {
        printf("pmsis shim: camera frame %d is not a binary 8-bit PGM (P5 width height maxval<=255)\n", index);
        exit(3);
    }
    at++; /* the one whitespace byte after maxval */
    if ((unsigned long)w * (unsigned long)h != size || bytes - at < size) {
        printf("pmsis shim: camera frame %d is a %ldx%ld PGM (or short); the camera delivers frames of %u pixels\n",
               index, w, h, (unsigned)size);
        exit(3);
    }
    return file + at;
}

void pi_shim_camera_land(pi_task_t *task) {
    if (task != pending_capture.task) return;
    if (!camera_started) {
        printf("pmsis shim: waited for a capture with the camera stopped\n");
        exit(3);
    }
    static uint8_t scratch[1u << 18];
    uint32_t bytes = 0;
    const uint8_t *file = frame_file(frames_delivered, scratch, sizeof scratch, &bytes);
    if (!file) {
        pi_shim_event("camera: end of the recording after frames:", frames_delivered);
        if (pi_shim_uart) fclose(pi_shim_uart);
        exit(0);
    }
    const uint8_t *pixels = pgm_pixels(file, bytes, pending_capture.size, frames_delivered);
    uint64_t start = pending_capture.requested > last_capture_end ? pending_capture.requested : last_capture_end;
    last_capture_end = start + frame_period_us();
    if (pi_shim_time_us < last_capture_end) pi_shim_time_us = last_capture_end;
    memcpy(pending_capture.buffer, pixels, pending_capture.size);
    fprintf(stderr, "timeline %10lu us: camera: frame captured, frame %d (exposed %lu..%lu us)\n",
            (unsigned long)pi_shim_time_us, frames_delivered++, (unsigned long)start, (unsigned long)last_capture_end);
    pending_capture.task = NULL;
    task->capture = 0, task->pushed = 1;
}
