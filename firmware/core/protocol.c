/* Protocol version 1: payload layouts, packets and frames (firmware/PROTOCOL.md). */
#include "protocol.h"

#include <string.h>

#include "cobs.h"
#include "crc16.h"

/* ---- little-endian fields (section 1: packed, unaligned, little-endian) ------------ */
static void put_u16(uint8_t *p, uint16_t v)
{
    p[0] = (uint8_t)v;
    p[1] = (uint8_t)(v >> 8);
}

static void put_u32(uint8_t *p, uint32_t v)
{
    p[0] = (uint8_t)v;
    p[1] = (uint8_t)(v >> 8);
    p[2] = (uint8_t)(v >> 16);
    p[3] = (uint8_t)(v >> 24);
}

static void put_f32(uint8_t *p, float v)
{
    uint32_t u;
    memcpy(&u, &v, 4); /* the IEEE 754 binary32 bits, whatever the host's endianness */
    put_u32(p, u);
}

static uint16_t get_u16(const uint8_t *p)
{
    return (uint16_t)(p[0] | (uint16_t)p[1] << 8);
}

static uint32_t get_u32(const uint8_t *p)
{
    return (uint32_t)p[0] | (uint32_t)p[1] << 8 | (uint32_t)p[2] << 16 | (uint32_t)p[3] << 24;
}

static float get_f32(const uint8_t *p)
{
    uint32_t u = get_u32(p);
    float v;
    memcpy(&v, &u, 4);
    return v;
}

/* Section 4's payload sizes. */
int proto_fixed_length(uint8_t msg_id)
{
    switch (msg_id) {
    case PROTO_GET_INFO: return 0;
    case PROTO_START: return 1;
    case PROTO_STOP: return 0;
    case PROTO_PROFILE_BEGIN: return 4;
    case PROTO_PROFILE_END: return 4;
    case PROTO_SET_THRESHOLDS: return 20;
    case PROTO_SET_IMU: return 12;
    case PROTO_SET_TELEMETRY: return 3;
    case PROTO_INJECT_FAULT: return 7;
    case PROTO_ACK: return 3;
    case PROTO_NACK: return 6;
    case PROTO_TELEMETRY: return 26;
    case PROTO_INFO: return 37;
    case PROTO_PROFILE_CHUNK:
    case PROTO_SET_GAINS: return -1;
    default: return -2;
    }
}

/* ---- encode -------------------------------------------------------------------------- */
static size_t encode_payload(const proto_frame *f, uint8_t *p)
{
    switch (f->msg_id) {
    case PROTO_GET_INFO:
    case PROTO_STOP:
        return 0;
    case PROTO_START:
        p[0] = f->m.start.loop ? 1u : 0u; /* flags bit 0 */
        return 1;
    case PROTO_PROFILE_BEGIN:
        put_u16(p, f->m.profile_begin.n_points);
        put_u16(p + 2, f->m.profile_begin.step_period_us);
        return 4;
    case PROTO_PROFILE_CHUNK: {
        const proto_profile_chunk *c = &f->m.profile_chunk;
        if (c->count < 1u || c->count > PROTO_MAX_CHUNK_POINTS)
            return (size_t)-1;
        put_u16(p, c->offset);
        p[2] = c->count;
        for (unsigned i = 0; i < c->count; i++)
            put_f32(p + 3 + 4 * i, c->angles_rad[i]);
        return 3u + 4u * c->count;
    }
    case PROTO_PROFILE_END:
        put_u16(p, f->m.profile_end.n_points);
        put_u16(p + 2, f->m.profile_end.table_crc);
        return 4;
    case PROTO_SET_GAINS: {
        const proto_set_gains *g = &f->m.set_gains;
        if (g->count < 1u || g->count > PROTO_MAX_GAIN_POINTS)
            return (size_t)-1;
        p[0] = g->count;
        for (unsigned i = 0; i < g->count; i++) { /* interleaved (speed, Kp, Ki) per point */
            put_f32(p + 1 + 12 * i, g->speeds_rad_s[i]);
            put_f32(p + 5 + 12 * i, g->kp_per_rad[i]);
            put_f32(p + 9 + 12 * i, g->ki_per_rad_s[i]);
        }
        return 1u + 12u * g->count;
    }
    case PROTO_SET_THRESHOLDS: {
        const proto_set_thresholds *t = &f->m.set_thresholds;
        put_f32(p, t->error_threshold_rad);
        put_f32(p + 4, t->velocity_threshold_rad_s);
        put_f32(p + 8, t->mu1);
        put_f32(p + 12, t->mu2);
        put_f32(p + 16, t->command_limit);
        return 20;
    }
    case PROTO_SET_IMU: {
        const proto_set_imu *s = &f->m.set_imu;
        put_u16(p, s->gyro_range_dps);
        p[2] = s->accel_range_g;
        put_f32(p + 3, s->odr_hz);
        put_f32(p + 7, s->gyro_bandwidth_hz);
        p[11] = s->accel_bandwidth_divisor;
        return 12;
    }
    case PROTO_SET_TELEMETRY:
        put_u16(p, f->m.set_telemetry.rate_hz);
        p[2] = f->m.set_telemetry.stream_idle ? 1u : 0u;
        return 3;
    case PROTO_INJECT_FAULT:
        p[0] = f->m.inject_fault.kind;
        put_u16(p + 1, f->m.inject_fault.count);
        put_f32(p + 3, f->m.inject_fault.value);
        return 7;
    case PROTO_ACK:
        put_u16(p, f->m.ack.acked_seq);
        p[2] = f->m.ack.acked_msg_id;
        return 3;
    case PROTO_NACK:
        put_u16(p, f->m.nack.acked_seq);
        p[2] = f->m.nack.acked_msg_id;
        p[3] = f->m.nack.reason;
        put_u16(p + 4, f->m.nack.detail);
        return 6;
    case PROTO_TELEMETRY: {
        const proto_telemetry *t = &f->m.telemetry;
        put_u32(p, t->tick);
        put_u16(p + 4, t->step_index);
        put_u16(p + 6, t->encoder_count);
        put_f32(p + 8, t->command);
        for (int i = 0; i < 3; i++) {
            put_u16(p + 12 + 2 * i, (uint16_t)t->gyro_count[i]);
            put_u16(p + 18 + 2 * i, (uint16_t)t->accel_count[i]);
        }
        put_u16(p + 24, t->status);
        return 26;
    }
    case PROTO_INFO: {
        const proto_info *n = &f->m.info;
        put_u16(p, n->acked_seq);
        p[2] = n->protocol_version;
        p[3] = n->device_kind;
        p[4] = n->firmware_major;
        p[5] = n->firmware_minor;
        p[6] = n->firmware_patch;
        p[7] = n->encoder_bits;
        put_u32(p + 8, n->control_rate_hz);
        put_u16(p + 12, n->telemetry_rate_hz);
        p[14] = n->telemetry_flags;
        put_u16(p + 15, n->table_capacity);
        put_u16(p + 17, n->table_points);
        put_u16(p + 19, n->status);
        put_u16(p + 21, n->gyro_range_dps);
        p[23] = n->accel_range_g;
        put_f32(p + 24, n->odr_hz);
        put_f32(p + 28, n->gyro_bandwidth_hz);
        p[32] = n->accel_bandwidth_divisor;
        put_f32(p + 33, n->time_scale);
        return 37;
    }
    default:
        return (size_t)-1;
    }
}

size_t proto_encode_packet(const proto_frame *f, uint8_t pkt[PROTO_MAX_PACKET])
{
    size_t n = encode_payload(f, pkt + PROTO_HEADER_BYTES);
    if (n == (size_t)-1)
        return 0;
    pkt[0] = f->version;
    pkt[1] = f->msg_id;
    put_u16(pkt + 2, f->seq);
    size_t body = PROTO_HEADER_BYTES + n;
    put_u16(pkt + body, crc16(pkt, body)); /* CRC of header and payload, little-endian */
    return body + PROTO_CRC_BYTES;
}

size_t proto_encode_frame(const proto_frame *f, uint8_t out[PROTO_MAX_FRAME])
{
    uint8_t pkt[PROTO_MAX_PACKET];
    size_t n = proto_encode_packet(f, pkt);
    if (n == 0)
        return 0;
    size_t e = cobs_encode(pkt, n, out); /* <= 255 for a packet <= 254 bytes */
    out[e] = 0x00;
    return e + 1;
}

/* ---- decode --------------------------------------------------------------------------------- */
static int decode_payload(proto_frame *f, const uint8_t *p, size_t n)
{
    int fixed = proto_fixed_length(f->msg_id);
    if (fixed == -2)
        return PROTO_ERR_UNKNOWN_MESSAGE; /* check 7 */
    if (fixed >= 0 && n != (size_t)fixed)
        return PROTO_ERR_LENGTH; /* check 8 */
    switch (f->msg_id) {
    case PROTO_GET_INFO:
    case PROTO_STOP:
        break;
    case PROTO_START:
        f->m.start.loop = (p[0] & 1u) != 0; /* reserved bits ignored */
        break;
    case PROTO_PROFILE_BEGIN:
        f->m.profile_begin.n_points = get_u16(p);
        f->m.profile_begin.step_period_us = get_u16(p + 2);
        break;
    case PROTO_PROFILE_CHUNK: {
        if (n < 3)
            return PROTO_ERR_LENGTH;
        proto_profile_chunk *c = &f->m.profile_chunk;
        uint8_t count = p[2];
        if (count < 1u || count > PROTO_MAX_CHUNK_POINTS || n != 3u + 4u * count)
            return PROTO_ERR_LENGTH;
        c->offset = get_u16(p);
        c->count = count;
        for (unsigned i = 0; i < count; i++)
            c->angles_rad[i] = get_f32(p + 3 + 4 * i);
        break;
    }
    case PROTO_PROFILE_END:
        f->m.profile_end.n_points = get_u16(p);
        f->m.profile_end.table_crc = get_u16(p + 2);
        break;
    case PROTO_SET_GAINS: {
        proto_set_gains *g = &f->m.set_gains;
        uint8_t count = n ? p[0] : 0u;
        if (count < 1u || count > PROTO_MAX_GAIN_POINTS || n != 1u + 12u * count)
            return PROTO_ERR_LENGTH;
        g->count = count;
        for (unsigned i = 0; i < count; i++) {
            g->speeds_rad_s[i] = get_f32(p + 1 + 12 * i);
            g->kp_per_rad[i] = get_f32(p + 5 + 12 * i);
            g->ki_per_rad_s[i] = get_f32(p + 9 + 12 * i);
        }
        break;
    }
    case PROTO_SET_THRESHOLDS: {
        proto_set_thresholds *t = &f->m.set_thresholds;
        t->error_threshold_rad = get_f32(p);
        t->velocity_threshold_rad_s = get_f32(p + 4);
        t->mu1 = get_f32(p + 8);
        t->mu2 = get_f32(p + 12);
        t->command_limit = get_f32(p + 16);
        break;
    }
    case PROTO_SET_IMU: {
        proto_set_imu *s = &f->m.set_imu;
        s->gyro_range_dps = get_u16(p);
        s->accel_range_g = p[2];
        s->odr_hz = get_f32(p + 3);
        s->gyro_bandwidth_hz = get_f32(p + 7);
        s->accel_bandwidth_divisor = p[11];
        break;
    }
    case PROTO_SET_TELEMETRY:
        f->m.set_telemetry.rate_hz = get_u16(p);
        f->m.set_telemetry.stream_idle = (p[2] & 1u) != 0;
        break;
    case PROTO_INJECT_FAULT:
        f->m.inject_fault.kind = p[0];
        f->m.inject_fault.count = get_u16(p + 1);
        f->m.inject_fault.value = get_f32(p + 3);
        break;
    case PROTO_ACK:
        f->m.ack.acked_seq = get_u16(p);
        f->m.ack.acked_msg_id = p[2];
        break;
    case PROTO_NACK:
        f->m.nack.acked_seq = get_u16(p);
        f->m.nack.acked_msg_id = p[2];
        f->m.nack.reason = p[3];
        f->m.nack.detail = get_u16(p + 4);
        break;
    case PROTO_TELEMETRY: {
        proto_telemetry *t = &f->m.telemetry;
        t->tick = get_u32(p);
        t->step_index = get_u16(p + 4);
        t->encoder_count = get_u16(p + 6);
        t->command = get_f32(p + 8);
        for (int i = 0; i < 3; i++) {
            t->gyro_count[i] = (int16_t)get_u16(p + 12 + 2 * i);
            t->accel_count[i] = (int16_t)get_u16(p + 18 + 2 * i);
        }
        t->status = get_u16(p + 24);
        break;
    }
    case PROTO_INFO: {
        proto_info *o = &f->m.info;
        o->acked_seq = get_u16(p);
        o->protocol_version = p[2];
        o->device_kind = p[3];
        o->firmware_major = p[4];
        o->firmware_minor = p[5];
        o->firmware_patch = p[6];
        o->encoder_bits = p[7];
        o->control_rate_hz = get_u32(p + 8);
        o->telemetry_rate_hz = get_u16(p + 12);
        o->telemetry_flags = p[14];
        o->table_capacity = get_u16(p + 15);
        o->table_points = get_u16(p + 17);
        o->status = get_u16(p + 19);
        o->gyro_range_dps = get_u16(p + 21);
        o->accel_range_g = p[23];
        o->odr_hz = get_f32(p + 24);
        o->gyro_bandwidth_hz = get_f32(p + 28);
        o->accel_bandwidth_divisor = p[32];
        o->time_scale = get_f32(p + 33);
        break;
    }
    default:
        return PROTO_ERR_UNKNOWN_MESSAGE;
    }
    return PROTO_OK;
}

int proto_decode_frame(const uint8_t *enc, size_t n, proto_frame *f)
{
    uint8_t pkt[PROTO_MAX_ENCODED];
    size_t len;
    if (n > PROTO_MAX_ENCODED)
        return PROTO_ERR_TOO_LONG; /* check 1 */
    if (!cobs_decode(enc, n, pkt, &len))
        return PROTO_ERR_COBS; /* check 2 */
    if (len < PROTO_MIN_PACKET)
        return PROTO_ERR_TOO_SHORT; /* check 3 */
    if (len > PROTO_MAX_PACKET)
        return PROTO_ERR_TOO_LONG; /* check 4 */
    uint16_t received = get_u16(pkt + len - 2);
    if (crc16(pkt, len - 2) != received)
        return PROTO_ERR_CRC; /* check 5: compared, not run over itself */
    f->version = pkt[0];
    f->msg_id = pkt[1];
    f->seq = get_u16(pkt + 2);
    if (f->version != PROTO_VERSION)
        return PROTO_ERR_VERSION; /* check 6 */
    return decode_payload(f, pkt + PROTO_HEADER_BYTES, len - PROTO_HEADER_BYTES - PROTO_CRC_BYTES); /* 7, 8 */
}

uint16_t proto_table_crc(const float *angles_rad, size_t n)
{
    uint16_t crc = CRC16_INIT;
    for (size_t i = 0; i < n; i++) {
        uint8_t b[4];
        put_f32(b, angles_rad[i]);
        crc = crc16_update(crc, b, 4);
    }
    return crc;
}

/* ---- stream ------------------------------------------------------------------------------------ */
void proto_stream_init(proto_stream *s)
{
    s->len = 0;
    s->discarding = false;
}

int proto_stream_push(proto_stream *s, uint8_t byte, proto_frame *f)
{
    if (byte == 0x00) {
        if (s->discarding) {
            s->discarding = false; /* resynchronised: the next frame starts here */
            s->len = 0;
            return PROTO_NONE;
        }
        if (s->len == 0)
            return PROTO_NONE; /* an empty frame is skipped silently */
        int r = proto_decode_frame(s->buf, s->len, f);
        s->len = 0;
        return r;
    }
    if (s->discarding)
        return PROTO_NONE;
    if (s->len == PROTO_MAX_ENCODED) {
        s->discarding = true; /* one error, then nothing until the next terminator */
        s->len = 0;
        return PROTO_ERR_TOO_LONG;
    }
    s->buf[s->len++] = byte;
    return PROTO_NONE;
}
