/* Runs protocol test vectors through the C protocol (host build).
 *
 * tests/test_firmware.py turns tests/vectors/protocol_vectors.json into one
 * command per line on stdin and compares each output line with the JSON.
 * Values cross as text that loses nothing: bytes in hex ("-" for none),
 * integers in decimal, floats as the 8 hex digits of their binary32 bits
 * ("x3f800000"), arrays comma-separated.
 *
 *   crc HEX                        -> CRC (decimal)
 *   cobs_encode HEX                -> HEX
 *   cobs_decode HEX                -> HEX | error
 *   table_crc F32,F32,...          -> CRC (decimal)
 *   encode MSG_ID SEQ name=value.. -> PACKET_HEX FRAME_HEX | error
 *   decode HEX                     -> ok MSG_ID SEQ name=value.. | error CODE
 *   stream HEX                     -> frame:MSG_ID | error:CODE, space-separated ("-" for none)
 *   device HEX                     -> reply PACKET_HEX action N | none action N
 *       (one device_core kept across lines, table capacity 16384; the reply
 *       is encoded with seq 0 so that it compares with the Python DeviceCore's)
 */
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "cobs.h"
#include "crc16.h"
#include "device.h"
#include "protocol.h"

typedef enum { T_U8, T_U16, T_U32, T_I16, T_F32, T_BOOL, T_F32S } ftype;

typedef struct {
    uint8_t msg_id;
    const char *name;
    ftype type;
    size_t offset;       /* of the field in proto_frame */
    size_t count_offset; /* T_F32S: the u8 count field */
} field;

#define M(member) offsetof(proto_frame, m.member)
/* Every field of section 5, named as in PROTOCOL.md and the vectors. */
static const field fields[] = {
    {PROTO_START, "loop", T_BOOL, M(start.loop), 0},
    {PROTO_PROFILE_BEGIN, "n_points", T_U16, M(profile_begin.n_points), 0},
    {PROTO_PROFILE_BEGIN, "step_period_us", T_U16, M(profile_begin.step_period_us), 0},
    {PROTO_PROFILE_CHUNK, "offset", T_U16, M(profile_chunk.offset), 0},
    {PROTO_PROFILE_CHUNK, "angles_rad", T_F32S, M(profile_chunk.angles_rad), M(profile_chunk.count)},
    {PROTO_PROFILE_END, "n_points", T_U16, M(profile_end.n_points), 0},
    {PROTO_PROFILE_END, "table_crc", T_U16, M(profile_end.table_crc), 0},
    {PROTO_SET_GAINS, "speeds_rad_s", T_F32S, M(set_gains.speeds_rad_s), M(set_gains.count)},
    {PROTO_SET_GAINS, "kp_per_rad", T_F32S, M(set_gains.kp_per_rad), M(set_gains.count)},
    {PROTO_SET_GAINS, "ki_per_rad_s", T_F32S, M(set_gains.ki_per_rad_s), M(set_gains.count)},
    {PROTO_SET_THRESHOLDS, "error_threshold_rad", T_F32, M(set_thresholds.error_threshold_rad), 0},
    {PROTO_SET_THRESHOLDS, "velocity_threshold_rad_s", T_F32, M(set_thresholds.velocity_threshold_rad_s), 0},
    {PROTO_SET_THRESHOLDS, "mu1", T_F32, M(set_thresholds.mu1), 0},
    {PROTO_SET_THRESHOLDS, "mu2", T_F32, M(set_thresholds.mu2), 0},
    {PROTO_SET_THRESHOLDS, "command_limit", T_F32, M(set_thresholds.command_limit), 0},
    {PROTO_SET_IMU, "gyro_range_dps", T_U16, M(set_imu.gyro_range_dps), 0},
    {PROTO_SET_IMU, "accel_range_g", T_U8, M(set_imu.accel_range_g), 0},
    {PROTO_SET_IMU, "odr_hz", T_F32, M(set_imu.odr_hz), 0},
    {PROTO_SET_IMU, "gyro_bandwidth_hz", T_F32, M(set_imu.gyro_bandwidth_hz), 0},
    {PROTO_SET_IMU, "accel_bandwidth_divisor", T_U8, M(set_imu.accel_bandwidth_divisor), 0},
    {PROTO_SET_TELEMETRY, "rate_hz", T_U16, M(set_telemetry.rate_hz), 0},
    {PROTO_SET_TELEMETRY, "stream_idle", T_BOOL, M(set_telemetry.stream_idle), 0},
    {PROTO_INJECT_FAULT, "kind", T_U8, M(inject_fault.kind), 0},
    {PROTO_INJECT_FAULT, "count", T_U16, M(inject_fault.count), 0},
    {PROTO_INJECT_FAULT, "value", T_F32, M(inject_fault.value), 0},
    {PROTO_ACK, "acked_seq", T_U16, M(ack.acked_seq), 0},
    {PROTO_ACK, "acked_msg_id", T_U8, M(ack.acked_msg_id), 0},
    {PROTO_NACK, "acked_seq", T_U16, M(nack.acked_seq), 0},
    {PROTO_NACK, "acked_msg_id", T_U8, M(nack.acked_msg_id), 0},
    {PROTO_NACK, "reason", T_U8, M(nack.reason), 0},
    {PROTO_NACK, "detail", T_U16, M(nack.detail), 0},
    {PROTO_TELEMETRY, "tick", T_U32, M(telemetry.tick), 0},
    {PROTO_TELEMETRY, "step_index", T_U16, M(telemetry.step_index), 0},
    {PROTO_TELEMETRY, "encoder_count", T_U16, M(telemetry.encoder_count), 0},
    {PROTO_TELEMETRY, "command", T_F32, M(telemetry.command), 0},
    {PROTO_TELEMETRY, "gyro_x_count", T_I16, M(telemetry.gyro_count[0]), 0},
    {PROTO_TELEMETRY, "gyro_y_count", T_I16, M(telemetry.gyro_count[1]), 0},
    {PROTO_TELEMETRY, "gyro_z_count", T_I16, M(telemetry.gyro_count[2]), 0},
    {PROTO_TELEMETRY, "accel_x_count", T_I16, M(telemetry.accel_count[0]), 0},
    {PROTO_TELEMETRY, "accel_y_count", T_I16, M(telemetry.accel_count[1]), 0},
    {PROTO_TELEMETRY, "accel_z_count", T_I16, M(telemetry.accel_count[2]), 0},
    {PROTO_TELEMETRY, "status", T_U16, M(telemetry.status), 0},
    {PROTO_INFO, "acked_seq", T_U16, M(info.acked_seq), 0},
    {PROTO_INFO, "protocol_version", T_U8, M(info.protocol_version), 0},
    {PROTO_INFO, "device_kind", T_U8, M(info.device_kind), 0},
    {PROTO_INFO, "firmware_major", T_U8, M(info.firmware_major), 0},
    {PROTO_INFO, "firmware_minor", T_U8, M(info.firmware_minor), 0},
    {PROTO_INFO, "firmware_patch", T_U8, M(info.firmware_patch), 0},
    {PROTO_INFO, "encoder_bits", T_U8, M(info.encoder_bits), 0},
    {PROTO_INFO, "control_rate_hz", T_U32, M(info.control_rate_hz), 0},
    {PROTO_INFO, "telemetry_rate_hz", T_U16, M(info.telemetry_rate_hz), 0},
    {PROTO_INFO, "telemetry_flags", T_U8, M(info.telemetry_flags), 0},
    {PROTO_INFO, "table_capacity", T_U16, M(info.table_capacity), 0},
    {PROTO_INFO, "table_points", T_U16, M(info.table_points), 0},
    {PROTO_INFO, "status", T_U16, M(info.status), 0},
    {PROTO_INFO, "gyro_range_dps", T_U16, M(info.gyro_range_dps), 0},
    {PROTO_INFO, "accel_range_g", T_U8, M(info.accel_range_g), 0},
    {PROTO_INFO, "odr_hz", T_F32, M(info.odr_hz), 0},
    {PROTO_INFO, "gyro_bandwidth_hz", T_F32, M(info.gyro_bandwidth_hz), 0},
    {PROTO_INFO, "accel_bandwidth_divisor", T_U8, M(info.accel_bandwidth_divisor), 0},
    {PROTO_INFO, "time_scale", T_F32, M(info.time_scale), 0},
};
#define N_FIELDS (sizeof fields / sizeof fields[0])

static size_t from_hex(const char *s, uint8_t *out, size_t cap)
{
    if (strcmp(s, "-") == 0)
        return 0;
    size_t n = strlen(s) / 2;
    if (n > cap) {
        fprintf(stderr, "protocol_vectors: hex input too long\n");
        exit(2);
    }
    for (size_t i = 0; i < n; i++) {
        unsigned v;
        if (sscanf(s + 2 * i, "%2x", &v) != 1) {
            fprintf(stderr, "protocol_vectors: bad hex '%s'\n", s);
            exit(2);
        }
        out[i] = (uint8_t)v;
    }
    return n;
}

static void print_hex(const uint8_t *p, size_t n)
{
    if (n == 0)
        fputs("-", stdout);
    for (size_t i = 0; i < n; i++)
        printf("%02x", p[i]);
}

static float f32_of(const char *s)
{
    uint32_t u = (uint32_t)strtoul(s + 1, NULL, 16); /* "xHHHHHHHH" */
    float v;
    memcpy(&v, &u, 4);
    return v;
}

static void print_f32(float v)
{
    uint32_t u;
    memcpy(&u, &v, 4);
    printf("x%08x", (unsigned)u);
}

static void set_field(proto_frame *f, const field *d, char *value)
{
    uint8_t *base = (uint8_t *)f;
    switch (d->type) {
    case T_U8: *(uint8_t *)(base + d->offset) = (uint8_t)strtoul(value, NULL, 10); break;
    case T_U16: *(uint16_t *)(base + d->offset) = (uint16_t)strtoul(value, NULL, 10); break;
    case T_U32: *(uint32_t *)(base + d->offset) = (uint32_t)strtoul(value, NULL, 10); break;
    case T_I16: *(int16_t *)(base + d->offset) = (int16_t)strtol(value, NULL, 10); break;
    case T_BOOL: *(bool *)(base + d->offset) = strtol(value, NULL, 10) != 0; break;
    case T_F32: *(float *)(base + d->offset) = f32_of(value); break;
    case T_F32S: {
        float *a = (float *)(base + d->offset);
        uint8_t n = 0;
        for (char *tok = strtok(value, ","); tok; tok = strtok(NULL, ","))
            a[n++] = f32_of(tok);
        *(uint8_t *)(base + d->count_offset) = n;
        break;
    }
    }
}

static void print_field(const proto_frame *f, const field *d)
{
    const uint8_t *base = (const uint8_t *)f;
    printf(" %s=", d->name);
    switch (d->type) {
    case T_U8: printf("%u", (unsigned)*(const uint8_t *)(base + d->offset)); break;
    case T_U16: printf("%u", (unsigned)*(const uint16_t *)(base + d->offset)); break;
    case T_U32: printf("%lu", (unsigned long)*(const uint32_t *)(base + d->offset)); break;
    case T_I16: printf("%d", (int)*(const int16_t *)(base + d->offset)); break;
    case T_BOOL: printf("%d", *(const bool *)(base + d->offset) ? 1 : 0); break;
    case T_F32: print_f32(*(const float *)(base + d->offset)); break;
    case T_F32S: {
        uint8_t n = *(const uint8_t *)(base + d->count_offset);
        for (uint8_t i = 0; i < n; i++) {
            if (i)
                putchar(',');
            print_f32(((const float *)(base + d->offset))[i]);
        }
        break;
    }
    }
}

int main(void)
{
    static char line[1 << 16];
    static float table[16384];
    static device_core dev;
    device_init(&dev, table, 16384);
    while (fgets(line, sizeof line, stdin)) {
        line[strcspn(line, "\r\n")] = '\0';
        char *cmd = strtok(line, " ");
        if (!cmd)
            continue;
        char *arg = strtok(NULL, " ");
        uint8_t in[1024], out[2048];
        if (strcmp(cmd, "crc") == 0) {
            size_t n = from_hex(arg, in, sizeof in);
            printf("%u\n", (unsigned)crc16(in, n));
        } else if (strcmp(cmd, "cobs_encode") == 0) {
            size_t n = from_hex(arg, in, sizeof in);
            print_hex(out, cobs_encode(in, n, out));
            putchar('\n');
        } else if (strcmp(cmd, "cobs_decode") == 0) {
            size_t n = from_hex(arg, in, sizeof in), m;
            if (cobs_decode(in, n, out, &m))
                print_hex(out, m);
            else
                fputs("error", stdout);
            putchar('\n');
        } else if (strcmp(cmd, "table_crc") == 0) {
            float a[256];
            size_t n = 0;
            if (arg && strcmp(arg, "-") != 0)
                for (char *tok = strtok(arg, ","); tok && n < 256; tok = strtok(NULL, ","))
                    a[n++] = f32_of(tok);
            printf("%u\n", (unsigned)proto_table_crc(a, n));
        } else if (strcmp(cmd, "encode") == 0) {
            proto_frame f;
            memset(&f, 0, sizeof f);
            f.version = PROTO_VERSION;
            f.msg_id = (uint8_t)strtoul(arg, NULL, 10);
            f.seq = (uint16_t)strtoul(strtok(NULL, " "), NULL, 10);
            char *kv[64];
            int nkv = 0;
            for (char *tok = strtok(NULL, " "); tok && nkv < 64; tok = strtok(NULL, " "))
                kv[nkv++] = tok;
            for (int k = 0; k < nkv; k++) {
                char *eq = strchr(kv[k], '=');
                if (!eq)
                    continue;
                *eq = '\0';
                for (size_t i = 0; i < N_FIELDS; i++)
                    if (fields[i].msg_id == f.msg_id && strcmp(fields[i].name, kv[k]) == 0)
                        set_field(&f, &fields[i], eq + 1);
            }
            uint8_t pkt[PROTO_MAX_PACKET], frame[PROTO_MAX_FRAME];
            size_t np = proto_encode_packet(&f, pkt), nf = proto_encode_frame(&f, frame);
            if (np == 0 || nf == 0) {
                puts("error");
                continue;
            }
            print_hex(pkt, np);
            putchar(' ');
            print_hex(frame, nf);
            putchar('\n');
        } else if (strcmp(cmd, "decode") == 0) {
            size_t n = from_hex(arg, in, sizeof in);
            proto_frame f;
            memset(&f, 0, sizeof f);
            int r = proto_decode_frame(in, n, &f);
            if (r != PROTO_OK) {
                printf("error %d\n", r);
                continue;
            }
            printf("ok %u %u", (unsigned)f.msg_id, (unsigned)f.seq);
            for (size_t i = 0; i < N_FIELDS; i++)
                if (fields[i].msg_id == f.msg_id)
                    print_field(&f, &fields[i]);
            putchar('\n');
        } else if (strcmp(cmd, "stream") == 0) {
            size_t n = from_hex(arg, in, sizeof in);
            proto_stream s;
            proto_stream_init(&s);
            int events = 0;
            for (size_t i = 0; i < n; i++) {
                proto_frame f;
                int r = proto_stream_push(&s, in[i], &f);
                if (r == PROTO_NONE)
                    continue;
                printf("%s", events++ ? " " : "");
                if (r == PROTO_OK)
                    printf("frame:%u", (unsigned)f.msg_id);
                else
                    printf("error:%d", r);
            }
            puts(events ? "" : "-");
        } else if (strcmp(cmd, "device") == 0) {
            size_t n = from_hex(arg, in, sizeof in);
            proto_frame reply;
            device_action a = device_handle_frame(&dev, in, n, &reply);
            if (reply.msg_id == 0) {
                printf("none action %d\n", (int)a);
                continue;
            }
            reply.seq = 0;
            uint8_t pkt[PROTO_MAX_PACKET];
            fputs("reply ", stdout);
            print_hex(pkt, proto_encode_packet(&reply, pkt));
            printf(" action %d\n", (int)a);
        } else {
            fprintf(stderr, "protocol_vectors: unknown command '%s'\n", cmd);
            return 2;
        }
    }
    return 0;
}
