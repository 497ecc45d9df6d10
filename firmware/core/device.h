/* The device side of the protocol: commands in, one reply each, actions out.
 *
 * firmware/PROTOCOL.md section 7 ("Device behaviour"), in the same shape as the
 * Python virtual device's twin/hardware/device.py DeviceCore: device_handle_frame() is
 * DeviceCore.handle_frame(), with the same checks in the same order, the same
 * NACK reasons and details, and the same deduplication of retries. What a
 * command sets in motion (start or stop the controller, reconfigure the IMU or
 * the telemetry) comes back as an action for the main loop to carry out; the
 * 10 kHz interrupt never runs this code. Portable, host-tested
 * (host/test_protocol.c; tests/test_firmware.py compares it with DeviceCore).
 */
#ifndef DEVICE_H
#define DEVICE_H

#include <stdbool.h>
#include <stdint.h>

#include "max21100.h"
#include "protocol.h"
#include "sequence_controller.h"

#define DEVICE_FIRMWARE_MAJOR 0u
#define DEVICE_FIRMWARE_MINOR 1u
#define DEVICE_FIRMWARE_PATCH 0u
#define DEVICE_KIND_HARDWARE 0u /* INFO device_kind (1 is the virtual device) */

typedef enum {
    DEVICE_ACTION_NONE = 0,
    DEVICE_ACTION_START,     /* run the loaded table from step 0 (loop in device.loop) */
    DEVICE_ACTION_STOP,      /* controller off, command 0 */
    DEVICE_ACTION_IMU,       /* write device.imu to the MAX21100 */
    DEVICE_ACTION_TELEMETRY, /* new telemetry rate / flags */
} device_action;

typedef struct {
    /* Settings: power-on values from the generated header (assets/params). */
    ControllerParams controller;
    max21100_settings imu;
    uint16_t telemetry_rate_hz;
    bool stream_idle;
    /* The table: the caller's buffer; table_points = 0 when none is loaded. */
    float *table;
    uint16_t table_capacity;
    uint16_t table_points;
    /* An upload in progress (PROFILE_BEGIN .. PROFILE_END), into the same buffer. */
    bool upload_open;
    uint16_t upload_n;
    uint16_t upload_received;
    /* Run state as the command handler sees it. */
    bool running, loop, done, slip;
    /* Deduplication: the last command executed and its reply. */
    bool have_last;
    uint16_t last_seq;
    uint8_t last_msg_id;
    proto_frame last_reply;
    uint32_t commands_executed, repeats_answered;
} device_core;

void device_init(device_core *d, float *table, uint16_t table_capacity);

/* The ST_* flags that describe the state (the caller ORs in the per-frame ones). */
uint16_t device_status(const device_core *d);

/* The controller ran off the end of the table (not looping). */
void device_finished(device_core *d);

/* Control cycles per telemetry frame. */
uint32_t device_telemetry_decimation(const device_core *d);

/* One received frame (terminator removed). *reply gets the reply (msg_id 0 when
 * there is none: a frame that fails COBS, length or CRC checks gets no reply);
 * its seq is left for the sender to fill. Returns the action to carry out. */
device_action device_handle_frame(device_core *d, const uint8_t *enc, size_t n, proto_frame *reply);

#endif /* DEVICE_H */
