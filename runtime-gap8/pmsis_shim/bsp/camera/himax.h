/* Shim of the GAP SDK's HM01B0 ("himax") camera: see ../../pmsis.h. The frames come from files
 * instead of the sensor: on the host the PGM files listed (space-separated) in the environment
 * variable PI_SHIM_CAMERA_FRAMES, on bare metal the flash image's `camera_frame_<i>.pgm`
 * (`fn_embed --flash`). Each must be a binary PGM of the camera's frame (the application's
 * AIDECK_CAMERA_WIDTH x HEIGHT). A capture lands in its buffer only when its task is waited for,
 * one frame period after the later of its request and the previous capture's end
 * (PI_SHIM_CAMERA_FPS in the environment, default 30 frames per second; bare metal: 30). Waiting
 * for a capture after the last frame ends the program with status 0: the recording is over.
 * Registers written are kept and read back; the sensor's modes are not modelled. */
#ifndef FN_PMSIS_SHIM_HIMAX_H
#define FN_PMSIS_SHIM_HIMAX_H
#include "pmsis.h"

typedef enum { PI_CAMERA_CMD_ON, PI_CAMERA_CMD_OFF, PI_CAMERA_CMD_START, PI_CAMERA_CMD_STOP } pi_camera_cmd_e;
typedef enum { PI_CAMERA_VGA, PI_CAMERA_QVGA, PI_CAMERA_QQVGA } pi_camera_format_e;

struct pi_camera_conf { int itf; };
struct pi_himax_conf {
    struct pi_camera_conf camera;
    int cpi_itf, i2c_itf;
    char skip_pads_config;
    pi_camera_format_e format;
};

static inline void pi_himax_conf_init(struct pi_himax_conf *conf) {
    conf->camera.itf = 0, conf->cpi_itf = 0, conf->i2c_itf = 0, conf->skip_pads_config = 0;
    conf->format = PI_CAMERA_QVGA;
}

int pi_camera_open(struct pi_device *device);
void pi_camera_close(struct pi_device *device);
void pi_camera_control(struct pi_device *device, pi_camera_cmd_e cmd, void *arg);
void pi_camera_capture_async(struct pi_device *device, void *buffer, uint32_t size, pi_task_t *task);
int32_t pi_camera_reg_set(struct pi_device *device, uint32_t addr, uint8_t *value);
int32_t pi_camera_reg_get(struct pi_device *device, uint32_t addr, uint8_t *value);
#endif
