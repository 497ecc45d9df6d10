/* MAX21100 6-axis IMU: register map, configuration codes, output parsing (portable).
 *
 * No MAX21100 datasheet was found (docs/hardware.md). The register addresses, the bit
 * fields and the enumerations below follow the open driver that
 * assets/params/imu.toml also cites as [winer] (kriswiner/MAX21100,
 * MAX21100_LIS3MDL_MS5637_t3.ino, 2014: register map, initbypassMAX21100(),
 * readGyroData/readAccelData), cross-checked against the AutoQuad driver [aq]
 * for the output order. Assumptions, to be checked on the board:
 *   - I2C 7-bit address 0x58 with the ADO pin low, 0x59 with it high [winer].
 *   - The twelve output registers GYRO_X_H (0x24) .. ACC_Z_L (0x2F) are
 *     contiguous and big-endian (high byte first) [winer], so one 12-byte burst
 *     read gives gx, gy, gz, ax, ay, az.
 *   - WHO_AM_I (0x20) reads 0xB2 [winer, docs/hardware.md].
 */
#ifndef MAX21100_H
#define MAX21100_H

#include <stdbool.h>
#include <stdint.h>

#define MAX21100_I2C_ADDR_ADO0 0x58u
#define MAX21100_I2C_ADDR_ADO1 0x59u
#define MAX21100_WHO_AM_I_VALUE 0xB2u

/* Common bank (any bank selected). */
#define MAX21100_WHO_AM_I 0x20u
#define MAX21100_BANK_SELECT 0x22u
#define MAX21100_SYSTEM_STATUS 0x23u
#define MAX21100_GYRO_X_H 0x24u /* first of the 12 output bytes */
#define MAX21100_OUTPUT_BYTES 12u
/* Bank 0. */
#define MAX21100_POWER_CFG 0x00u   /* [6:3] power mode, [2:0] gyro x/y/z enable */
#define MAX21100_GYRO_CFG1 0x01u   /* [7:6] self-test, [5:2] bandwidth code, [1:0] range code */
#define MAX21100_GYRO_CFG2 0x02u   /* [3:0] gyro ODR code */
#define MAX21100_PWR_ACC_CFG 0x04u /* [7:6] accel range code, [5:3] self-test, [2:0] x/y/z enable */
#define MAX21100_ACC_CFG1 0x05u    /* [5:4] accel bandwidth code, [3:0] accel ODR code */
#define MAX21100_DR_CFG 0x13u      /* data-ready and temperature configuration */

/* One register write of the configuration sequence. */
typedef struct {
    uint8_t reg;
    uint8_t value;
} max21100_write;

#define MAX21100_CONFIG_WRITES 7u

/* Settings as in assets/params/imu.toml; the register codes are derived from them. */
typedef struct {
    uint16_t gyro_range_dps;       /* 250, 500, 1000, 2000 */
    uint16_t accel_range_g;        /* 2, 4, 8, 16 */
    float odr_hz;                  /* both sensors: 2000 / 2^n, n = 0..6 */
    float gyro_bandwidth_hz;       /* one of the 16 steps, 2 .. 400 Hz */
    uint16_t accel_bandwidth_divisor; /* accel bandwidth = odr / 48, 22, 9 or 3 */
} max21100_settings;

/* The settings of the generated header (imu.toml). */
void max21100_default_settings(max21100_settings *s);

/* The register writes (in order) that configure the chip for s; false, with
 * nothing written to out, when a setting is not one the chip offers. */
bool max21100_config(const max21100_settings *s, max21100_write out[MAX21100_CONFIG_WRITES]);

/* The six outputs from the 12-byte burst: gyro[3] then accel[3], int16 counts
 * exactly as the registers hold them (the run folder's raw.csv). */
void max21100_parse_outputs(const uint8_t raw[MAX21100_OUTPUT_BYTES], int16_t gyro[3], int16_t accel[3]);

#endif /* MAX21100_H */
