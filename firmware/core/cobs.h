/* Consistent Overhead Byte Stuffing (Cheshire and Baker, 1999), the canonical
 * form of firmware/PROTOCOL.md section 2: blocks of a code byte c (1..255) and
 * c - 1 data bytes; c < 0xFF implies a 0x00 after its data except after the
 * last block; a final run of exactly 254 non-zero bytes ends with its 0xFF
 * block (no trailing 0x01), which the decoder also accepts. */
#ifndef COBS_H
#define COBS_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

/* Worst-case encoded size of n bytes: one code byte per 254 and one to start. */
#define COBS_MAX_ENCODED(n) ((n) + (n) / 254u + 1u)

/* Encode n bytes into dst (room for COBS_MAX_ENCODED(n)); returns the encoded
 * length. No terminator is written. */
size_t cobs_encode(const uint8_t *src, size_t n, uint8_t *dst);

/* Decode n encoded bytes (no terminator) into dst (room for n bytes: the output
 * is never longer than the input). False for empty input, a 0x00 byte, or a
 * block running past the end. */
bool cobs_decode(const uint8_t *src, size_t n, uint8_t *dst, size_t *out_n);

#endif /* COBS_H */
