/* CRC-16/CCITT-FALSE (firmware/PROTOCOL.md section 2): polynomial 0x1021, initial
 * value 0xFFFF, no reflection, no final XOR; "123456789" -> 0x29B1. */
#ifndef CRC16_H
#define CRC16_H

#include <stddef.h>
#include <stdint.h>

#define CRC16_INIT 0xFFFFu

/* Continue a CRC over n more bytes (start with CRC16_INIT). */
uint16_t crc16_update(uint16_t crc, const uint8_t *p, size_t n);

/* The CRC of n bytes. */
uint16_t crc16(const uint8_t *p, size_t n);

#endif /* CRC16_H */
