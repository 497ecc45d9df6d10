/* The host <-> device serial protocol, version 1: messages, packets, frames.
 *
 * Implemented from firmware/PROTOCOL.md (the reference for both sides; the
 * section numbers below are its). The Python side is twin/hardware/protocol.py; both
 * reproduce tests/vectors/protocol_vectors.json byte for byte
 * (tests/test_firmware.py runs the vectors through this file's host build).
 *
 * Portable: byte-by-byte little-endian access, no alignment assumptions, no
 * allocation.
 */
#ifndef PROTOCOL_H
#define PROTOCOL_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#define PROTO_VERSION 1u
#define PROTO_HEADER_BYTES 4u       /* version, msg_id, seq */
#define PROTO_CRC_BYTES 2u
#define PROTO_MAX_PAYLOAD 248u
#define PROTO_MIN_PACKET 6u
#define PROTO_MAX_PACKET 254u       /* header + 248 + CRC */
#define PROTO_MAX_ENCODED 255u      /* COBS of 254 bytes */
#define PROTO_MAX_FRAME 256u        /* encoded + the 0x00 terminator */
#define PROTO_MAX_CHUNK_POINTS 60u  /* 3 + 60 * 4 = 243 payload bytes */
#define PROTO_MAX_GAIN_POINTS 20u   /* paper section V: 20 points */
#define PROTO_MIN_GAIN_POINTS 2u

/* Section 4: message ids. Host -> device 0x01..0x7F, device -> host 0x80..0xFF. */
enum {
    PROTO_GET_INFO = 0x01,
    PROTO_START = 0x02,
    PROTO_STOP = 0x03,
    PROTO_PROFILE_BEGIN = 0x04,
    PROTO_PROFILE_CHUNK = 0x05,
    PROTO_PROFILE_END = 0x06,
    PROTO_SET_GAINS = 0x07,
    PROTO_SET_THRESHOLDS = 0x08,
    PROTO_SET_IMU = 0x09,
    PROTO_SET_TELEMETRY = 0x0A,
    PROTO_INJECT_FAULT = 0x30,
    PROTO_ACK = 0x80,
    PROTO_NACK = 0x81,
    PROTO_TELEMETRY = 0x82,
    PROTO_INFO = 0x83,
};

/* Section 2.1: decoding results, in the order the checks run. */
enum {
    PROTO_NONE = -1, /* stream decoder: no frame completed by this byte */
    PROTO_OK = 0,
    PROTO_ERR_COBS = 1,
    PROTO_ERR_TOO_SHORT = 2,
    PROTO_ERR_TOO_LONG = 3,
    PROTO_ERR_CRC = 4,
    PROTO_ERR_VERSION = 5,
    PROTO_ERR_UNKNOWN_MESSAGE = 6,
    PROTO_ERR_LENGTH = 7,
};

/* Section 6: NACK reasons. */
enum {
    PROTO_NACK_UNKNOWN_MESSAGE = 1,
    PROTO_NACK_BAD_LENGTH = 2,
    PROTO_NACK_BAD_VALUE = 3,
    PROTO_NACK_BUSY = 4,
    PROTO_NACK_NO_PROFILE = 5,
    PROTO_NACK_OUT_OF_ORDER = 6,
    PROTO_NACK_TOO_LONG = 7,
    PROTO_NACK_CHECKSUM = 8,
    PROTO_NACK_VERSION = 9,
    PROTO_NACK_NOT_SUPPORTED = 10,
};

/* Section 5, TELEMETRY status flags. */
#define PROTO_ST_RUNNING (1u << 0)
#define PROTO_ST_PROFILE_LOADED (1u << 1)
#define PROTO_ST_DONE (1u << 2)
#define PROTO_ST_SATURATED (1u << 3)
#define PROTO_ST_IMU_FRESH (1u << 4)
#define PROTO_ST_SLIP (1u << 5)
#define PROTO_ST_LOOP (1u << 6)
#define PROTO_ST_IMU_ERROR (1u << 7)
#define PROTO_ST_GYRO_RANGE_SHIFT 8   /* 0..3 = 250 / 500 / 1000 / 2000 dps */
#define PROTO_ST_ACCEL_RANGE_SHIFT 10 /* 0..3 = 2 / 4 / 8 / 16 g */
#define PROTO_ST_ENCODER_ERROR (1u << 12)
#define PROTO_ST_TX_OVERFLOW (1u << 13)
#define PROTO_ST_PER_FRAME (PROTO_ST_SATURATED | PROTO_ST_IMU_FRESH | PROTO_ST_TX_OVERFLOW)

/* ---- payloads (section 5), field names as in PROTOCOL.md ---------------------- */
typedef struct { bool loop; } proto_start;
typedef struct { uint16_t n_points, step_period_us; } proto_profile_begin;
typedef struct {
    uint16_t offset;
    uint8_t count; /* 1..60 */
    float angles_rad[PROTO_MAX_CHUNK_POINTS];
} proto_profile_chunk;
typedef struct { uint16_t n_points, table_crc; } proto_profile_end;
typedef struct {
    uint8_t count; /* 1..20 on the wire */
    float speeds_rad_s[PROTO_MAX_GAIN_POINTS];
    float kp_per_rad[PROTO_MAX_GAIN_POINTS];
    float ki_per_rad_s[PROTO_MAX_GAIN_POINTS];
} proto_set_gains;
typedef struct {
    float error_threshold_rad, velocity_threshold_rad_s, mu1, mu2, command_limit;
} proto_set_thresholds;
typedef struct {
    uint16_t gyro_range_dps;
    uint8_t accel_range_g;
    float odr_hz, gyro_bandwidth_hz;
    uint8_t accel_bandwidth_divisor;
} proto_set_imu;
typedef struct { uint16_t rate_hz; bool stream_idle; } proto_set_telemetry;
typedef struct { uint8_t kind; uint16_t count; float value; } proto_inject_fault;
typedef struct { uint16_t acked_seq; uint8_t acked_msg_id; } proto_ack;
typedef struct { uint16_t acked_seq; uint8_t acked_msg_id, reason; uint16_t detail; } proto_nack;
typedef struct {
    uint32_t tick;
    uint16_t step_index, encoder_count;
    float command;
    int16_t gyro_count[3];  /* gyro_x_count, gyro_y_count, gyro_z_count */
    int16_t accel_count[3]; /* accel_x_count, accel_y_count, accel_z_count */
    uint16_t status;
} proto_telemetry;
typedef struct {
    uint16_t acked_seq;
    uint8_t protocol_version, device_kind, firmware_major, firmware_minor, firmware_patch, encoder_bits;
    uint32_t control_rate_hz;
    uint16_t telemetry_rate_hz;
    uint8_t telemetry_flags;
    uint16_t table_capacity, table_points, status, gyro_range_dps;
    uint8_t accel_range_g;
    float odr_hz, gyro_bandwidth_hz;
    uint8_t accel_bandwidth_divisor;
    float time_scale;
} proto_info;

/* A frame's header and its message (which union member is msg_id's). */
typedef struct {
    uint8_t version, msg_id;
    uint16_t seq;
    union {
        proto_start start;
        proto_profile_begin profile_begin;
        proto_profile_chunk profile_chunk;
        proto_profile_end profile_end;
        proto_set_gains set_gains;
        proto_set_thresholds set_thresholds;
        proto_set_imu set_imu;
        proto_set_telemetry set_telemetry;
        proto_inject_fault inject_fault;
        proto_ack ack;
        proto_nack nack;
        proto_telemetry telemetry;
        proto_info info;
    } m;
} proto_frame;

/* The payload length of a fixed-size message, -1 for the counted ones
 * (PROFILE_CHUNK, SET_GAINS) and -2 for an id not in section 4. */
int proto_fixed_length(uint8_t msg_id);

/* Header, payload and CRC into pkt; returns its length, or 0 when the message
 * cannot be encoded (unknown id, a count out of range). */
size_t proto_encode_packet(const proto_frame *f, uint8_t pkt[PROTO_MAX_PACKET]);

/* COBS(packet) and the 0x00 terminator into out; returns the frame length, or 0. */
size_t proto_encode_frame(const proto_frame *f, uint8_t out[PROTO_MAX_FRAME]);

/* Decode one frame as split off the stream (terminator excluded). Returns PROTO_OK
 * or the first failing check's PROTO_ERR_* (section 2.1). From check 6 on (the CRC
 * is good) f->version, f->msg_id and f->seq hold the packet's header even on an
 * error, so the device can NACK it. */
int proto_decode_frame(const uint8_t *enc, size_t n, proto_frame *f);

/* The CRC that PROFILE_END carries: over the table as n consecutive f32 little-endian values. */
uint16_t proto_table_crc(const float *angles_rad, size_t n);

/* Stream decoder (section 2.1, resynchronisation): bytes in, frames or errors out. */
typedef struct {
    uint8_t buf[PROTO_MAX_ENCODED];
    size_t len;
    bool discarding; /* after too_long: drop bytes up to the next 0x00 */
} proto_stream;

void proto_stream_init(proto_stream *s);

/* Feed one byte: PROTO_NONE while a frame is incomplete (and for empty frames),
 * else the frame's decoding result (PROTO_OK with *f filled, or an error). More
 * than 255 bytes without a terminator give one PROTO_ERR_TOO_LONG, then bytes
 * are dropped up to the next 0x00. */
int proto_stream_push(proto_stream *s, uint8_t byte, proto_frame *f);

#endif /* PROTOCOL_H */
