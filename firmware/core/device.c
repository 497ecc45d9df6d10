/* Command handling, PROTOCOL.md section 7 (read beside twin/hardware/device.py's DeviceCore). */
#include "device.h"

#include <math.h>
#include <string.h>

#include "twin_params.h"

/* 10 kHz, from controller.toml's control period (round(1 / 1e-4)). */
#define CONTROL_RATE_HZ ((uint32_t)(1.0f / TWIN_CONTROL_PERIOD_S + 0.5f))
/* PROFILE_BEGIN's step_period_us: controller.toml's step period in microseconds (10000). */
#define STEP_PERIOD_US ((uint16_t)(TWIN_STEP_PERIOD_S * 1e6f + 0.5f))

static const uint16_t gyro_range_codes[4] = {250, 500, 1000, 2000}; /* status bits 8-9 */
static const uint16_t accel_range_codes[4] = {2, 4, 8, 16};         /* status bits 10-11 */

void device_init(device_core *d, float *table, uint16_t table_capacity)
{
    memset(d, 0, sizeof *d);
    sc_default_params(&d->controller);
    max21100_default_settings(&d->imu);
    d->telemetry_rate_hz = 1000; /* PROTOCOL.md SET_TELEMETRY: power-on 1000 */
    d->table = table;
    d->table_capacity = table_capacity;
}

static uint16_t code_of(const uint16_t *codes, uint16_t v)
{
    for (uint16_t i = 0; i < 4; i++)
        if (codes[i] == v)
            return i;
    return 0;
}

uint16_t device_status(const device_core *d)
{
    uint16_t s = (uint16_t)(code_of(gyro_range_codes, d->imu.gyro_range_dps) << PROTO_ST_GYRO_RANGE_SHIFT |
                            code_of(accel_range_codes, d->imu.accel_range_g) << PROTO_ST_ACCEL_RANGE_SHIFT);
    if (d->running)
        s |= PROTO_ST_RUNNING;
    if (d->table_points)
        s |= PROTO_ST_PROFILE_LOADED;
    if (d->done)
        s |= PROTO_ST_DONE;
    if (d->loop)
        s |= PROTO_ST_LOOP;
    if (d->slip)
        s |= PROTO_ST_SLIP;
    return s;
}

void device_finished(device_core *d)
{
    d->running = false;
    d->done = true;
}

uint32_t device_telemetry_decimation(const device_core *d)
{
    return CONTROL_RATE_HZ / d->telemetry_rate_hz;
}

static void nack(proto_frame *r, const proto_frame *f, uint8_t reason, uint16_t detail)
{
    r->version = PROTO_VERSION;
    r->msg_id = PROTO_NACK;
    r->m.nack.acked_seq = f->seq;
    r->m.nack.acked_msg_id = f->msg_id;
    r->m.nack.reason = reason;
    r->m.nack.detail = detail;
}

static void ack(proto_frame *r, const proto_frame *f)
{
    r->version = PROTO_VERSION;
    r->msg_id = PROTO_ACK;
    r->m.ack.acked_seq = f->seq;
    r->m.ack.acked_msg_id = f->msg_id;
}

static void info(const device_core *d, proto_frame *r, uint16_t acked_seq)
{
    proto_info *o = &r->m.info;
    r->version = PROTO_VERSION;
    r->msg_id = PROTO_INFO;
    o->acked_seq = acked_seq;
    o->protocol_version = PROTO_VERSION;
    o->device_kind = DEVICE_KIND_HARDWARE;
    o->firmware_major = DEVICE_FIRMWARE_MAJOR;
    o->firmware_minor = DEVICE_FIRMWARE_MINOR;
    o->firmware_patch = DEVICE_FIRMWARE_PATCH;
    o->encoder_bits = TWIN_ENCODER_BITS;
    o->control_rate_hz = CONTROL_RATE_HZ;
    o->telemetry_rate_hz = d->telemetry_rate_hz;
    o->telemetry_flags = d->stream_idle ? 1u : 0u;
    o->table_capacity = d->table_capacity;
    o->table_points = d->table_points;
    o->status = device_status(d);
    o->gyro_range_dps = d->imu.gyro_range_dps;
    o->accel_range_g = (uint8_t)d->imu.accel_range_g;
    o->odr_hz = d->imu.odr_hz;
    o->gyro_bandwidth_hz = d->imu.gyro_bandwidth_hz;
    o->accel_bandwidth_divisor = (uint8_t)d->imu.accel_bandwidth_divisor;
    o->time_scale = 1.0f; /* hardware runs in real time */
}

/* Index of the first bad gain point, or -1 (twin/hardware/device.py check_gains). */
static int check_gains(const proto_set_gains *g)
{
    if (g->count < PROTO_MIN_GAIN_POINTS)
        return 0;
    float prev = 0.0f;
    for (int i = 0; i < g->count; i++) {
        float v = g->speeds_rad_s[i], kp = g->kp_per_rad[i], ki = g->ki_per_rad_s[i];
        if (!(isfinite(v) && isfinite(kp) && isfinite(ki)) || v <= prev || kp < 0.0f || ki < 0.0f)
            return i;
        prev = v;
    }
    return -1;
}

/* Index of the first bad threshold, or -1: all finite, v_th >= 0, the others > 0. */
static int check_thresholds(const proto_set_thresholds *t)
{
    const float x[5] = {t->error_threshold_rad, t->velocity_threshold_rad_s, t->mu1, t->mu2, t->command_limit};
    for (int i = 0; i < 5; i++)
        if (!isfinite(x[i]) || x[i] < 0.0f || (x[i] == 0.0f && i != 1))
            return i;
    return -1;
}

/* Index of the first unsupported IMU field, or -1 (twin/hardware/device.py imu_settings). */
static int check_imu(const proto_set_imu *s)
{
    static const float odrs[7] = {2000.0f, 1000.0f, 500.0f, 250.0f, 125.0f, 62.5f, 31.25f};
    static const float bws[16] = {2, 4, 6, 8, 10, 14, 22, 32, 50, 75, 100, 150, 200, 250, 300, 400};
    static const uint8_t divisors[4] = {48, 22, 9, 3};
    bool ok = false;
    for (int i = 0; i < 4; i++)
        ok |= s->gyro_range_dps == gyro_range_codes[i];
    if (!ok)
        return 0;
    ok = false;
    for (int i = 0; i < 4; i++)
        ok |= s->accel_range_g == accel_range_codes[i];
    if (!ok)
        return 1;
    ok = false;
    for (int i = 0; i < 7; i++)
        ok |= s->odr_hz == odrs[i];
    if (!ok)
        return 2;
    ok = false;
    for (int i = 0; i < 16; i++)
        ok |= s->gyro_bandwidth_hz == bws[i];
    if (!ok)
        return 3;
    ok = false;
    for (int i = 0; i < 4; i++)
        ok |= s->accel_bandwidth_divisor == divisors[i];
    if (!ok)
        return 4;
    return -1;
}

static device_action execute(device_core *d, const proto_frame *f, proto_frame *r)
{
    bool busy_if_running = f->msg_id == PROTO_PROFILE_BEGIN || f->msg_id == PROTO_PROFILE_CHUNK ||
                           f->msg_id == PROTO_PROFILE_END || f->msg_id == PROTO_SET_GAINS ||
                           f->msg_id == PROTO_SET_THRESHOLDS || f->msg_id == PROTO_SET_IMU;
    if (f->msg_id == PROTO_GET_INFO) {
        info(d, r, f->seq);
        return DEVICE_ACTION_NONE;
    }
    if (d->running && busy_if_running) {
        nack(r, f, PROTO_NACK_BUSY, 0);
        return DEVICE_ACTION_NONE;
    }
    switch (f->msg_id) {
    case PROTO_START:
        if (d->running) {
            nack(r, f, PROTO_NACK_BUSY, 0);
            return DEVICE_ACTION_NONE;
        }
        if (d->table_points == 0) {
            nack(r, f, PROTO_NACK_NO_PROFILE, 0);
            return DEVICE_ACTION_NONE;
        }
        d->running = true;
        d->loop = f->m.start.loop;
        d->done = false;
        d->slip = false;
        ack(r, f);
        return DEVICE_ACTION_START;
    case PROTO_STOP:
        d->running = false;
        ack(r, f);
        return DEVICE_ACTION_STOP;
    case PROTO_PROFILE_BEGIN: {
        const proto_profile_begin *m = &f->m.profile_begin;
        if (m->n_points < 2u)
            nack(r, f, PROTO_NACK_BAD_VALUE, 0);
        else if (m->n_points > d->table_capacity)
            nack(r, f, PROTO_NACK_TOO_LONG, d->table_capacity);
        else if (m->step_period_us != STEP_PERIOD_US)
            nack(r, f, PROTO_NACK_BAD_VALUE, 1);
        else {
            d->table_points = 0; /* a new upload replaces the table */
            d->upload_open = true;
            d->upload_n = m->n_points;
            d->upload_received = 0;
            for (uint16_t i = 0; i < m->n_points; i++)
                d->table[i] = 0.0f; /* as DeviceCore's [0.0] * n_points */
            ack(r, f);
        }
        return DEVICE_ACTION_NONE;
    }
    case PROTO_PROFILE_CHUNK: {
        const proto_profile_chunk *m = &f->m.profile_chunk;
        if (!d->upload_open) {
            nack(r, f, PROTO_NACK_OUT_OF_ORDER, 0);
            return DEVICE_ACTION_NONE;
        }
        if (m->offset > d->upload_received) { /* a gap: the host must resend from `received` */
            nack(r, f, PROTO_NACK_OUT_OF_ORDER, d->upload_received);
            return DEVICE_ACTION_NONE;
        }
        if ((uint32_t)m->offset + m->count > d->upload_n) {
            nack(r, f, PROTO_NACK_TOO_LONG, d->upload_n);
            return DEVICE_ACTION_NONE;
        }
        for (uint16_t i = 0; i < m->count; i++)
            if (!isfinite(m->angles_rad[i])) {
                nack(r, f, PROTO_NACK_BAD_VALUE, i);
                return DEVICE_ACTION_NONE;
            }
        for (uint16_t i = 0; i < m->count; i++)
            d->table[m->offset + i] = m->angles_rad[i];
        if (m->offset + m->count > d->upload_received)
            d->upload_received = (uint16_t)(m->offset + m->count);
        ack(r, f);
        return DEVICE_ACTION_NONE;
    }
    case PROTO_PROFILE_END: {
        const proto_profile_end *m = &f->m.profile_end;
        if (!d->upload_open)
            nack(r, f, PROTO_NACK_OUT_OF_ORDER, 0);
        else if (m->n_points != d->upload_n)
            nack(r, f, PROTO_NACK_BAD_VALUE, d->upload_n);
        else if (d->upload_received < d->upload_n)
            nack(r, f, PROTO_NACK_OUT_OF_ORDER, d->upload_received);
        else {
            uint16_t crc = proto_table_crc(d->table, d->upload_n);
            if (crc != m->table_crc) {
                nack(r, f, PROTO_NACK_CHECKSUM, crc); /* the upload stays open */
            } else {
                d->table_points = d->upload_n;
                d->upload_open = false;
                d->done = false;
                ack(r, f);
            }
        }
        return DEVICE_ACTION_NONE;
    }
    case PROTO_SET_GAINS: {
        const proto_set_gains *m = &f->m.set_gains;
        int bad = check_gains(m);
        if (bad >= 0) {
            nack(r, f, PROTO_NACK_BAD_VALUE, (uint16_t)bad);
            return DEVICE_ACTION_NONE;
        }
        d->controller.gain_points = m->count;
        for (unsigned i = 0; i < m->count; i++) {
            d->controller.speeds_rad_s[i] = m->speeds_rad_s[i];
            d->controller.kp_per_rad[i] = m->kp_per_rad[i];
            d->controller.ki_per_rad_s[i] = m->ki_per_rad_s[i];
        }
        ack(r, f);
        return DEVICE_ACTION_NONE;
    }
    case PROTO_SET_THRESHOLDS: {
        const proto_set_thresholds *m = &f->m.set_thresholds;
        int bad = check_thresholds(m);
        if (bad >= 0) {
            nack(r, f, PROTO_NACK_BAD_VALUE, (uint16_t)bad);
            return DEVICE_ACTION_NONE;
        }
        d->controller.error_threshold_rad = m->error_threshold_rad;
        d->controller.velocity_threshold_rad_s = m->velocity_threshold_rad_s;
        d->controller.mu1 = m->mu1;
        d->controller.mu2 = m->mu2;
        d->controller.command_limit = m->command_limit;
        ack(r, f);
        return DEVICE_ACTION_NONE;
    }
    case PROTO_SET_IMU: {
        const proto_set_imu *m = &f->m.set_imu;
        int bad = check_imu(m);
        if (bad >= 0) {
            nack(r, f, PROTO_NACK_BAD_VALUE, (uint16_t)bad);
            return DEVICE_ACTION_NONE;
        }
        d->imu.gyro_range_dps = m->gyro_range_dps;
        d->imu.accel_range_g = m->accel_range_g;
        d->imu.odr_hz = m->odr_hz;
        d->imu.gyro_bandwidth_hz = m->gyro_bandwidth_hz;
        d->imu.accel_bandwidth_divisor = m->accel_bandwidth_divisor;
        ack(r, f);
        return DEVICE_ACTION_IMU;
    }
    case PROTO_SET_TELEMETRY: {
        const proto_set_telemetry *m = &f->m.set_telemetry;
        if (m->rate_hz < 1u || m->rate_hz > CONTROL_RATE_HZ || CONTROL_RATE_HZ % m->rate_hz) {
            nack(r, f, PROTO_NACK_BAD_VALUE, 0);
            return DEVICE_ACTION_NONE;
        }
        d->telemetry_rate_hz = m->rate_hz;
        d->stream_idle = m->stream_idle;
        ack(r, f);
        return DEVICE_ACTION_TELEMETRY;
    }
    case PROTO_INJECT_FAULT: /* the virtual device's; hardware cannot inject link faults */
        nack(r, f, PROTO_NACK_NOT_SUPPORTED, 0);
        return DEVICE_ACTION_NONE;
    default: /* a device -> host id sent to the device */
        nack(r, f, PROTO_NACK_UNKNOWN_MESSAGE, 0);
        return DEVICE_ACTION_NONE;
    }
}

device_action device_handle_frame(device_core *d, const uint8_t *enc, size_t n, proto_frame *reply)
{
    proto_frame f;
    memset(reply, 0, sizeof *reply);
    int r = proto_decode_frame(enc, n, &f);
    if (r == PROTO_ERR_COBS || r == PROTO_ERR_TOO_SHORT || r == PROTO_ERR_TOO_LONG || r == PROTO_ERR_CRC)
        return DEVICE_ACTION_NONE; /* its header cannot be trusted: no reply, the host retries */
    if (r != PROTO_OK) { /* good CRC: NACK naming what is wrong (not deduplicated, as DeviceCore) */
        uint8_t reason = r == PROTO_ERR_VERSION ? PROTO_NACK_VERSION
                         : r == PROTO_ERR_UNKNOWN_MESSAGE ? PROTO_NACK_UNKNOWN_MESSAGE
                                                          : PROTO_NACK_BAD_LENGTH;
        int fixed = proto_fixed_length(f.msg_id);
        uint16_t detail = reason == PROTO_NACK_VERSION ? PROTO_VERSION : (fixed > 0 ? (uint16_t)fixed : 0u);
        nack(reply, &f, reason, detail);
        return DEVICE_ACTION_NONE;
    }
    if (d->have_last && f.seq == d->last_seq && f.msg_id == d->last_msg_id) {
        *reply = d->last_reply; /* a retry: the stored reply, not a second execution */
        d->repeats_answered++;
        return DEVICE_ACTION_NONE;
    }
    device_action a = execute(d, &f, reply);
    d->have_last = true;
    d->last_seq = f.seq;
    d->last_msg_id = f.msg_id;
    d->last_reply = *reply;
    d->commands_executed++;
    return a;
}
