/* Unit tests of the protocol (COBS, CRC, messages, stream) and of the device's
 * command handling, host build: part of `make -C firmware test`.
 *
 * The byte-exact cross-check against the Python side is the vectors file,
 * run by tests/test_firmware.py through host/protocol_vectors.c; these tests
 * hold the examples PROTOCOL.md itself gives and the section-7 behaviours.
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "cobs.h"
#include "crc16.h"
#include "device.h"
#include "protocol.h"

static int failures, checks;

#define CHECK(cond)                                                                \
    do {                                                                           \
        checks++;                                                                  \
        if (!(cond)) {                                                             \
            failures++;                                                            \
            fprintf(stderr, "%s:%d: CHECK failed: %s\n", __FILE__, __LINE__, #cond); \
        }                                                                          \
    } while (0)

static bool cobs_is(const uint8_t *raw, size_t n, const uint8_t *enc, size_t m)
{
    uint8_t out[600], back[600];
    size_t e = cobs_encode(raw, n, out), d = 0;
    return e == m && memcmp(out, enc, m) == 0 && cobs_decode(out, e, back, &d) && d == n && memcmp(back, raw, n) == 0;
}

static void test_cobs_examples(void)
{
    /* PROTOCOL.md section 2's examples. */
    CHECK(cobs_is((const uint8_t[]){0x00}, 1, (const uint8_t[]){0x01, 0x01}, 2));
    CHECK(cobs_is((const uint8_t[]){0x11, 0x22, 0x00, 0x33}, 4, (const uint8_t[]){0x03, 0x11, 0x22, 0x02, 0x33}, 5));
    CHECK(cobs_is((const uint8_t[]){0x11, 0x00, 0x00, 0x00}, 4, (const uint8_t[]){0x02, 0x11, 0x01, 0x01, 0x01}, 5));
    CHECK(cobs_is(NULL, 0, (const uint8_t[]){0x01}, 1));
    uint8_t raw[254], enc[255];
    for (int i = 0; i < 254; i++)
        raw[i] = (uint8_t)(i + 1);
    enc[0] = 0xFF;
    memcpy(enc + 1, raw, 254);
    CHECK(cobs_is(raw, 254, enc, 255)); /* canonical: no trailing 0x01 */
    uint8_t with_01[256], back[256];
    memcpy(with_01, enc, 255);
    with_01[255] = 0x01;
    size_t d = 0;
    CHECK(cobs_decode(with_01, 256, back, &d) && d == 254); /* also accepted */
    CHECK(!cobs_decode((const uint8_t[]){0x05, 0x01, 0x02}, 3, back, &d)); /* block past the end */
    CHECK(!cobs_decode((const uint8_t[]){0x02, 0x00}, 2, back, &d));       /* 0x00 inside */
    CHECK(!cobs_decode(NULL, 0, back, &d));
}

static void test_crc(void)
{
    CHECK(crc16((const uint8_t *)"123456789", 9) == 0x29B1u);
    const float table[3] = {0.0f, 0.25f, -0.5f};
    CHECK(proto_table_crc(table, 3) == 0xC5ABu); /* PROTOCOL.md PROFILE_END's check vector */
}

static size_t hex_bytes(const char *hex, uint8_t *out)
{
    size_t n = 0;
    unsigned v;
    for (; hex[0] && hex[1]; hex += 2) {
        if (*hex == ' ') {
            hex--;
            continue;
        }
        sscanf(hex, "%2x", &v);
        out[n++] = (uint8_t)v;
    }
    return n;
}

static void test_document_example(void)
{
    /* PROTOCOL.md section 10: TELEMETRY seq 0xFFFF. */
    proto_frame f;
    memset(&f, 0, sizeof f);
    f.version = PROTO_VERSION;
    f.msg_id = PROTO_TELEMETRY;
    f.seq = 0xFFFF;
    f.m.telemetry = (proto_telemetry){123456, 17, 8191, -0.5f, {1, -2, 300}, {-32768, 32767, 16384}, 0x0013};
    uint8_t frame[PROTO_MAX_FRAME], expect[64];
    size_t n = proto_encode_frame(&f, frame);
    size_t m = hex_bytes("080182ffff40e201021103ff1f010103bf0105feff2c010480ff7f034013035b8d00", expect);
    CHECK(n == m && memcmp(frame, expect, m) == 0);
    proto_frame g;
    CHECK(proto_decode_frame(frame, n - 1, &g) == PROTO_OK);
    CHECK(g.msg_id == PROTO_TELEMETRY && g.seq == 0xFFFF && g.m.telemetry.tick == 123456u &&
          g.m.telemetry.command == -0.5f && g.m.telemetry.accel_count[0] == -32768 && g.m.telemetry.status == 0x13);
    /* START (not looping), seq 1. */
    memset(&f, 0, sizeof f);
    f.version = PROTO_VERSION;
    f.msg_id = PROTO_START;
    f.seq = 1;
    n = proto_encode_frame(&f, frame);
    m = hex_bytes("040102010103056100", expect);
    CHECK(n == m && memcmp(frame, expect, m) == 0);
}

static void test_decode_checks_in_order(void)
{
    proto_frame f;
    uint8_t junk[300];
    memset(junk, 0x01, sizeof junk);
    CHECK(proto_decode_frame(junk, 256, &f) == PROTO_ERR_TOO_LONG);         /* 1 before 2 */
    CHECK(proto_decode_frame((const uint8_t[]){0x05, 0x01}, 2, &f) == PROTO_ERR_COBS);
    CHECK(proto_decode_frame((const uint8_t[]){0x03, 0x01, 0x03}, 3, &f) == PROTO_ERR_TOO_SHORT);
    uint8_t frame[PROTO_MAX_FRAME];
    proto_frame s;
    memset(&s, 0, sizeof s);
    s.version = PROTO_VERSION;
    s.msg_id = PROTO_STOP;
    size_t n = proto_encode_frame(&s, frame);
    frame[n - 3] ^= 0x40; /* a CRC byte */
    CHECK(proto_decode_frame(frame, n - 1, &f) == PROTO_ERR_CRC);
    s.version = 2;
    n = proto_encode_frame(&s, frame);
    CHECK(proto_decode_frame(frame, n - 1, &f) == PROTO_ERR_VERSION && f.msg_id == PROTO_STOP);
}

static void test_stream_resynchronises(void)
{
    proto_stream st;
    proto_stream_init(&st);
    proto_frame f;
    int events[8], ne = 0;
    uint8_t good[PROTO_MAX_FRAME];
    proto_frame a;
    memset(&a, 0, sizeof a);
    a.version = PROTO_VERSION;
    a.msg_id = PROTO_ACK;
    size_t n = proto_encode_frame(&a, good);
    /* 300 bytes of garbage without a terminator, an empty frame, then a good frame. */
    for (int i = 0; i < 300; i++) {
        int r = proto_stream_push(&st, 0x55, &f);
        if (r != PROTO_NONE && ne < 8)
            events[ne++] = r;
    }
    uint8_t tail[2 + PROTO_MAX_FRAME] = {0x00, 0x00};
    memcpy(tail + 2, good, n);
    for (size_t i = 0; i < n + 2; i++) {
        int r = proto_stream_push(&st, tail[i], &f);
        if (r != PROTO_NONE && ne < 8)
            events[ne++] = r;
    }
    CHECK(ne == 2 && events[0] == PROTO_ERR_TOO_LONG && events[1] == PROTO_OK && f.msg_id == PROTO_ACK);
}

/* ---- device ------------------------------------------------------------------------ */
static float table[64];

static device_action send(device_core *d, proto_frame *cmd, proto_frame *reply)
{
    uint8_t frame[PROTO_MAX_FRAME];
    cmd->version = cmd->version ? cmd->version : PROTO_VERSION;
    size_t n = proto_encode_frame(cmd, frame);
    return device_handle_frame(d, frame, n - 1, reply);
}

static proto_frame command(uint8_t msg_id, uint16_t seq)
{
    proto_frame f;
    memset(&f, 0, sizeof f);
    f.version = PROTO_VERSION;
    f.msg_id = msg_id;
    f.seq = seq;
    return f;
}

static bool is_nack(const proto_frame *r, uint8_t reason, uint16_t detail)
{
    return r->msg_id == PROTO_NACK && r->m.nack.reason == reason && r->m.nack.detail == detail;
}

static void test_device_upload_and_run(void)
{
    device_core d;
    device_init(&d, table, 64);
    proto_frame c = command(PROTO_START, 1), r;
    CHECK(send(&d, &c, &r) == DEVICE_ACTION_NONE && is_nack(&r, PROTO_NACK_NO_PROFILE, 0));
    c = command(PROTO_PROFILE_BEGIN, 2);
    c.m.profile_begin = (proto_profile_begin){65, 10000};
    send(&d, &c, &r);
    CHECK(is_nack(&r, PROTO_NACK_TOO_LONG, 64));
    c.seq = 3;
    c.m.profile_begin = (proto_profile_begin){3, 20000};
    send(&d, &c, &r);
    CHECK(is_nack(&r, PROTO_NACK_BAD_VALUE, 1));
    c.seq = 4;
    c.m.profile_begin = (proto_profile_begin){3, 10000};
    send(&d, &c, &r);
    CHECK(r.msg_id == PROTO_ACK && r.m.ack.acked_seq == 4 && r.m.ack.acked_msg_id == PROTO_PROFILE_BEGIN);
    c = command(PROTO_PROFILE_CHUNK, 5);
    c.m.profile_chunk.offset = 1; /* a gap: nothing received yet */
    c.m.profile_chunk.count = 1;
    send(&d, &c, &r);
    CHECK(is_nack(&r, PROTO_NACK_OUT_OF_ORDER, 0));
    c.seq = 6;
    c.m.profile_chunk.offset = 0;
    c.m.profile_chunk.count = 3;
    c.m.profile_chunk.angles_rad[0] = 0.0f;
    c.m.profile_chunk.angles_rad[1] = 0.25f;
    c.m.profile_chunk.angles_rad[2] = -0.5f;
    send(&d, &c, &r);
    CHECK(r.msg_id == PROTO_ACK);
    c = command(PROTO_PROFILE_END, 7);
    c.m.profile_end = (proto_profile_end){3, 0x1234};
    send(&d, &c, &r);
    CHECK(is_nack(&r, PROTO_NACK_CHECKSUM, 0xC5AB)); /* detail: the device's CRC */
    c.seq = 8;
    c.m.profile_end.table_crc = 0xC5AB;
    send(&d, &c, &r);
    CHECK(r.msg_id == PROTO_ACK && d.table_points == 3 && (device_status(&d) & PROTO_ST_PROFILE_LOADED));
    c = command(PROTO_START, 9);
    c.m.start.loop = true;
    CHECK(send(&d, &c, &r) == DEVICE_ACTION_START && r.msg_id == PROTO_ACK && d.running && d.loop);
    /* A retry (same seq and msg_id) gets the stored ACK and is not executed again. */
    CHECK(send(&d, &c, &r) == DEVICE_ACTION_NONE && r.msg_id == PROTO_ACK && d.repeats_answered == 1);
    c = command(PROTO_SET_GAINS, 10);
    c.m.set_gains.count = 2;
    send(&d, &c, &r);
    CHECK(is_nack(&r, PROTO_NACK_BUSY, 0));
    c = command(PROTO_STOP, 11);
    CHECK(send(&d, &c, &r) == DEVICE_ACTION_STOP && r.msg_id == PROTO_ACK && !d.running);
}

static void test_device_settings(void)
{
    device_core d;
    device_init(&d, table, 64);
    proto_frame c = command(PROTO_SET_GAINS, 1), r;
    c.m.set_gains.count = 3;
    const float s[3] = {0.05f, 1.0f, 0.9f}, kp[3] = {10, 20, 30}, ki[3] = {100, 200, 300};
    for (int i = 0; i < 3; i++) {
        c.m.set_gains.speeds_rad_s[i] = s[i];
        c.m.set_gains.kp_per_rad[i] = kp[i];
        c.m.set_gains.ki_per_rad_s[i] = ki[i];
    }
    send(&d, &c, &r);
    CHECK(is_nack(&r, PROTO_NACK_BAD_VALUE, 2)); /* not increasing at point 2 */
    c.seq = 2;
    c.m.set_gains.speeds_rad_s[2] = 15.0f;
    send(&d, &c, &r);
    CHECK(r.msg_id == PROTO_ACK && d.controller.gain_points == 3 && d.controller.speeds_rad_s[2] == 15.0f);
    CHECK(sc_check_params(&d.controller) == NULL);
    c = command(PROTO_SET_THRESHOLDS, 3);
    c.m.set_thresholds = (proto_set_thresholds){0.001f, 0.0f, 1.0f, NAN, 2.0f};
    send(&d, &c, &r);
    CHECK(is_nack(&r, PROTO_NACK_BAD_VALUE, 3));
    c = command(PROTO_SET_IMU, 4);
    c.m.set_imu = (proto_set_imu){500, 4, 62.5f, 14.0f, 9};
    CHECK(send(&d, &c, &r) == DEVICE_ACTION_IMU && r.msg_id == PROTO_ACK);
    CHECK(((device_status(&d) >> PROTO_ST_GYRO_RANGE_SHIFT) & 3u) == 1u &&
          ((device_status(&d) >> PROTO_ST_ACCEL_RANGE_SHIFT) & 3u) == 1u);
    c.seq = 5;
    c.m.set_imu.odr_hz = 4000.0f;
    send(&d, &c, &r);
    CHECK(is_nack(&r, PROTO_NACK_BAD_VALUE, 2));
    c = command(PROTO_SET_TELEMETRY, 6);
    c.m.set_telemetry = (proto_set_telemetry){300, false};
    send(&d, &c, &r);
    CHECK(is_nack(&r, PROTO_NACK_BAD_VALUE, 0)); /* 300 does not divide 10000 */
    c.seq = 7;
    c.m.set_telemetry = (proto_set_telemetry){500, true};
    CHECK(send(&d, &c, &r) == DEVICE_ACTION_TELEMETRY && device_telemetry_decimation(&d) == 20u);
    c = command(PROTO_INJECT_FAULT, 8);
    send(&d, &c, &r);
    CHECK(is_nack(&r, PROTO_NACK_NOT_SUPPORTED, 0));
    c = command(PROTO_GET_INFO, 9);
    send(&d, &c, &r);
    CHECK(r.msg_id == PROTO_INFO && r.m.info.acked_seq == 9 && r.m.info.table_capacity == 64 &&
          r.m.info.control_rate_hz == 10000u && r.m.info.telemetry_rate_hz == 500 && r.m.info.telemetry_flags == 1);
}

static void test_device_refusals_without_execution(void)
{
    device_core d;
    device_init(&d, table, 64);
    proto_frame c = command(PROTO_STOP, 1), r;
    uint8_t frame[PROTO_MAX_FRAME];
    size_t n = proto_encode_frame(&c, frame);
    frame[2] ^= 0x10; /* corrupt: no reply at all */
    device_handle_frame(&d, frame, n - 1, &r);
    CHECK(r.msg_id == 0);
    c.version = 2;
    send(&d, &c, &r);
    CHECK(is_nack(&r, PROTO_NACK_VERSION, 1));
    c = command(PROTO_TELEMETRY, 2); /* a device -> host message sent to the device */
    send(&d, &c, &r);
    CHECK(is_nack(&r, PROTO_NACK_UNKNOWN_MESSAGE, 0));
    /* STOP with a payload byte: BAD_LENGTH, detail the expected length 0. */
    uint8_t pkt[8] = {PROTO_VERSION, PROTO_STOP, 3, 0, 0xAA};
    uint16_t crc = crc16(pkt, 5);
    pkt[5] = (uint8_t)crc;
    pkt[6] = (uint8_t)(crc >> 8);
    uint8_t enc[16];
    size_t e = cobs_encode(pkt, 7, enc);
    device_handle_frame(&d, enc, e, &r);
    CHECK(is_nack(&r, PROTO_NACK_BAD_LENGTH, 0) && r.m.nack.acked_seq == 3);
    CHECK(d.commands_executed == 1); /* only the TELEMETRY one was executed (and refused) */
}

int main(void)
{
    test_cobs_examples();
    test_crc();
    test_document_example();
    test_decode_checks_in_order();
    test_stream_resynchronises();
    test_device_upload_and_run();
    test_device_settings();
    test_device_refusals_without_execution();
    printf("test_protocol: %d checks, %d failures\n", checks, failures);
    return failures ? 1 : 0;
}
