/* The AI-deck application (`frontnet-compile ... --app aideck`): the onboard loop of the
 * paper's demonstrator. The HM01B0 camera delivers AIDECK_CAMERA_WIDTH x HEIGHT grey frames
 * (half mode: 2x2 binning of its 324x324 array); each frame is cropped to the network's field of
 * view, run on the cluster while the camera fills the other buffer, dequantized, and the pose is
 * sent to the Crazyflie's STM32 over the UART. Settings in aideck.h (generated from the
 * command line). The same sources build with the GAP SDK (Makefile.aideck) and against the
 * PMSIS shim on the host and under QEMU (`make aideck-host`, `make aideck-qemu`), where the
 * camera reads PGM files and the UART writes a file.
 *
 * The message, little endian (AIDECK_UART_V2):
 *   90 19 08 32 | u32 timestamp (us, pi_time_get_us when the frame arrived) | f32 x, y, z (m), phi (rad)
 * and with AIDECK_UART_V2 0 the older form: 90 19 08 31 | f32 x, y, z, phi. */
#include <string.h>
#include "pmsis.h"
#include "bsp/camera/himax.h"
#include "network_gap8.h"
#include "aideck.h"

#ifndef FN_PMSIS_SHIM_H
/* The SDK's PulpOS build defines it but its pmsis headers leave the declaration commented out. */
int pi_pmu_voltage_set(pi_pmu_domain_e domain, uint32_t voltage);
#endif

#if NETWORK_VALUE_COUNT != 4
#error "the pose message carries the network's 4 outputs: x, y, z, phi"
#endif

/* HM01B0 registers (datasheet): readout and binning, and the QVGA window. Half mode reads every
 * other row and column with 2x2 binning over the full 324x324 window: 162x162. */
#define HIMAX_READOUT_X 0x0383u
#define HIMAX_READOUT_Y 0x0387u
#define HIMAX_BINNING_MODE 0x0390u
#define HIMAX_QVGA_WIN_EN 0x3010u
#define HIMAX_HALF_READOUT 0x03u
#define HIMAX_FULL_WINDOW 0x00u

#define FRAME_BYTES (AIDECK_CAMERA_WIDTH * AIDECK_CAMERA_HEIGHT)
#if AIDECK_FRAMES
#define MORE_FRAMES(n) ((n) < AIDECK_FRAMES)
#else
#define MORE_FRAMES(n) 1
#endif

static PI_L2 uint8_t frames[2][FRAME_BYTES];
static PI_L2 uint8_t input[NETWORK_INPUT_BYTES];
static PI_L2 uint8_t output[NETWORK_OUTPUT_BYTES];

static void fail(const char *what) {
    printf("aideck: %s\n", what);
    pmsis_exit(1);
}

/* The network's input from a camera frame: the AIDECK_INPUT_WIDTH*SCALE x HEIGHT*SCALE window
 * at (AIDECK_CROP_X, AIDECK_CROP_Y), each SCALE x SCALE block averaged (rounding down). */
static void crop(const uint8_t *frame, uint8_t *out) {
    for (uint32_t y = 0; y < AIDECK_INPUT_HEIGHT; y++)
        for (uint32_t x = 0; x < AIDECK_INPUT_WIDTH; x++) {
            uint32_t sum = 0;
            for (uint32_t dy = 0; dy < AIDECK_SCALE; dy++)
                for (uint32_t dx = 0; dx < AIDECK_SCALE; dx++) {
                    uint32_t row = AIDECK_CROP_Y + y * AIDECK_SCALE + dy;
                    uint32_t col = AIDECK_CROP_X + x * AIDECK_SCALE + dx;
                    sum += frame[row * AIDECK_CAMERA_WIDTH + col];
                }
            out[y * AIDECK_INPUT_WIDTH + x] = (uint8_t)(sum / (AIDECK_SCALE * AIDECK_SCALE));
        }
}

static void put_u32(uint8_t *at, uint32_t v) {
    for (int i = 0; i < 4; i++) at[i] = (uint8_t)(v >> (8 * i));
}

static void put_f32(uint8_t *at, float v) {
    uint32_t bits;
    memcpy(&bits, &v, 4);
    put_u32(at, bits);
}

static void send_pose(struct pi_device *uart, uint32_t timestamp_us, const float pose[4]) {
    uint8_t message[24] = {0x90, 0x19, 0x08, AIDECK_UART_V2 ? 0x32 : 0x31};
    uint32_t at = 4;
#if AIDECK_UART_V2
    put_u32(message + at, timestamp_us);
    at += 4;
#else
    (void)timestamp_us;
#endif
    for (int i = 0; i < 4; i++, at += 4) put_f32(message + at, pose[i]);
    if (pi_uart_write(uart, message, at)) fail("cannot write to the UART");
}

static void open_camera(struct pi_device *camera) {
    static struct pi_himax_conf conf;
    pi_himax_conf_init(&conf);
    pi_open_from_conf(camera, &conf);
    if (pi_camera_open(camera)) fail("cannot open the HM01B0 camera");
    uint8_t half = HIMAX_HALF_READOUT, window = HIMAX_FULL_WINDOW;
    if (pi_camera_reg_set(camera, HIMAX_READOUT_X, &half) || pi_camera_reg_set(camera, HIMAX_READOUT_Y, &half) ||
        pi_camera_reg_set(camera, HIMAX_BINNING_MODE, &half) || pi_camera_reg_set(camera, HIMAX_QVGA_WIN_EN, &window))
        fail("cannot set the camera's half mode");
}

static void start(void) {
    /* Voltage first when raising the clocks: the frequencies need it. */
    if (pi_pmu_voltage_set(PI_PMU_DOMAIN_FC, AIDECK_VDD_MV)) fail("cannot set the supply voltage");
    if (pi_freq_set(PI_FREQ_DOMAIN_FC, AIDECK_FC_HZ) || pi_freq_set(PI_FREQ_DOMAIN_CL, AIDECK_CL_HZ))
        fail("cannot set the clocks");
#if NETWORK_L3_USED
    static struct pi_device ram;
    if (network_open_l3(&ram)) pmsis_exit(1);
#endif
    static struct pi_device cluster, camera, uart;
    static struct pi_cluster_conf cluster_conf;
    pi_cluster_conf_init(&cluster_conf);
    cluster_conf.id = 0;
    pi_open_from_conf(&cluster, &cluster_conf);
    if (pi_cluster_open(&cluster)) fail("cannot open the cluster");
    static struct pi_uart_conf uart_conf;
    pi_uart_conf_init(&uart_conf);
    uart_conf.baudrate_bps = AIDECK_UART_BAUD;
    uart_conf.enable_tx = 1;
    uart_conf.enable_rx = 0;
    pi_open_from_conf(&uart, &uart_conf);
    if (pi_uart_open(&uart)) fail("cannot open the UART");
    open_camera(&camera);

    /* Double buffering: the camera fills one frame while the cluster runs the other. */
    static pi_task_t captured[2];
    pi_camera_control(&camera, PI_CAMERA_CMD_START, 0);
    pi_camera_capture_async(&camera, frames[0], FRAME_BYTES, pi_task_block(&captured[0]));
    static network_job job;
    static struct pi_cluster_task task;
    static pi_task_t done;
    for (uint32_t n = 0; MORE_FRAMES(n); n++) {
        int cur = (int)(n & 1u);
        pi_task_wait_on(&captured[cur]);
        uint32_t timestamp = pi_time_get_us();
        crop(frames[cur], input);
        /* The next frame lands in the other buffer while this one runs. */
        pi_camera_capture_async(&camera, frames[!cur], FRAME_BYTES, pi_task_block(&captured[!cur]));
        job.input = input, job.output = output, job.init = n == 0, job.cycles = 0;
        if (network_run_async(&cluster, &job, &task, pi_task_block(&done))) fail("cannot send the frame to the cluster");
        pi_task_wait_on(&done);
        float pose[4];
        network_dequantize(output, pose);
        send_pose(&uart, timestamp, pose);
#if AIDECK_LOG_CYCLES
        printf("aideck: frame %lu took %lu cluster cycles\n", (unsigned long)n, (unsigned long)job.cycles);
#endif
    }
    pi_camera_control(&camera, PI_CAMERA_CMD_STOP, 0);
    pi_camera_close(&camera);
    pi_uart_close(&uart);
    pi_cluster_close(&cluster);
#if NETWORK_L3_USED
    network_close_l3(&ram);
#endif
    pmsis_exit(0);
}

int main(void) {
    return pmsis_kickoff((void *)start);
}
