/* AS5048A 14-bit magnetic encoder: SPI frames and the angle the controller sees.
 *
 * Portable (no SPI access): the board layer (board/encoder_spi.c) clocks the
 * frames built and checked here. Source: ams AS5048A/AS5048B datasheet, SPI
 * interface section:
 *   - 16-bit frames, SPI mode 1 (CPOL 0, CPHA 1), MSB first, up to 10 MHz.
 *   - Command frame: bit 15 PAR (even parity over bits 15..0), bit 14 R/W
 *     (1 = read), bits 13..0 register address.
 *   - Read data frame: bit 15 PAR (even parity), bit 14 EF (error flag: the
 *     previous command had a framing or parity error), bits 13..0 data.
 *   - The answer to a command comes in the NEXT frame.
 *   - Registers: 0x0000 NOP, 0x0001 Clear Error Flag (reading it clears EF),
 *     0x3FFD diagnostics + AGC, 0x3FFE magnitude, 0x3FFF angle (14 bits).
 */
#ifndef AS5048A_H
#define AS5048A_H

#include <stdbool.h>
#include <stdint.h>

#define AS5048A_REG_NOP 0x0000u
#define AS5048A_REG_CLEAR_ERROR_FLAG 0x0001u
#define AS5048A_REG_DIAG_AGC 0x3FFDu
#define AS5048A_REG_MAGNITUDE 0x3FFEu
#define AS5048A_REG_ANGLE 0x3FFFu

#define AS5048A_COUNTS 16384u /* 2^14 counts per revolution (datasheet: 14-bit) */

typedef enum {
    AS5048A_OK = 0,
    AS5048A_PARITY_ERROR = 1, /* the received frame's parity is odd: bit error on the line */
    AS5048A_ERROR_FLAG = 2,   /* EF set: the chip saw a bad command; send Clear Error Flag */
} as5048a_status;

/* Read command for a register, with its parity bit: ANGLE gives 0xFFFF, NOP 0xC000. */
uint16_t as5048a_read_command(uint16_t address);

/* Even parity over all 16 bits (what the PAR bit makes true). */
bool as5048a_parity_ok(uint16_t frame);

/* Check a received frame; on AS5048A_OK, *data is its 14-bit payload. */
as5048a_status as5048a_parse(uint16_t frame, uint16_t *data);

/* The angle the controller sees for a count, in float32, as twin.encoder.Encoder.read:
 * the count as a signed angle in [-pi, pi), (count - 2^14 if count >= 2^13 else count) * step. */
float as5048a_angle_rad(uint16_t count);

#endif /* AS5048A_H */
