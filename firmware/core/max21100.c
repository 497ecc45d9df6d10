/* MAX21100 configuration codes and output parsing (sources in max21100.h). */
#include "max21100.h"

#include <stddef.h>

#include "twin_params.h"

/* [winer] enumerations, in code order: Gscale (0 = 2000 dps .. 3 = 250 dps),
 * Ascale (0 = 16 g .. 3 = 2 g), Gbw (0 = 2 Hz .. 15 = 400 Hz), Godr (0 = 8 kHz,
 * 1 = 4 kHz, 2 = 2 kHz, ...), Aodr (0 = 2 kHz, 1 = 1 kHz, ...), Abw (0 = odr/48,
 * 1 = /22, 2 = /9, 3 = /3). twin/sensor/imu_config.py holds the same lists. */
static const uint16_t gyro_ranges_dps[4] = {2000, 1000, 500, 250};
static const uint16_t accel_ranges_g[4] = {16, 8, 4, 2};
static const float gyro_bandwidths_hz[16] = {2, 4, 6, 8, 10, 14, 22, 32, 50, 75, 100, 150, 200, 250, 300, 400};
static const uint16_t accel_bw_divisors[4] = {48, 22, 9, 3};
#define ACCEL_ODR_STEPS 7 /* 2000 Hz / 2^n for n = 0..6: 2 kHz down to 31.25 Hz */

void max21100_default_settings(max21100_settings *s)
{
    s->gyro_range_dps = TWIN_IMU_GYRO_RANGE_DPS;
    s->accel_range_g = TWIN_IMU_ACCEL_RANGE_G;
    s->odr_hz = TWIN_IMU_ODR_HZ;
    s->gyro_bandwidth_hz = TWIN_IMU_GYRO_BANDWIDTH_HZ;
    s->accel_bandwidth_divisor = TWIN_IMU_ACCEL_BANDWIDTH_DIVISOR;
}

static int find_u16(const uint16_t *list, int n, uint16_t v)
{
    for (int i = 0; i < n; i++)
        if (list[i] == v)
            return i;
    return -1;
}

bool max21100_config(const max21100_settings *s, max21100_write out[MAX21100_CONFIG_WRITES])
{
    int gfs = find_u16(gyro_ranges_dps, 4, s->gyro_range_dps);
    int afs = find_u16(accel_ranges_g, 4, s->accel_range_g);
    int abw = find_u16(accel_bw_divisors, 4, s->accel_bandwidth_divisor);
    int gbw = -1;
    for (int i = 0; i < 16; i++)
        if (gyro_bandwidths_hz[i] == s->gyro_bandwidth_hz)
            gbw = i;
    int aodr = -1;
    float odr = 2000.0f;
    for (int i = 0; i < ACCEL_ODR_STEPS; i++, odr *= 0.5f) /* halvings are exact in float */
        if (odr == s->odr_hz)
            aodr = i;
    if (gfs < 0 || afs < 0 || abw < 0 || gbw < 0 || aodr < 0)
        return false;
    int godr = aodr + 2; /* the gyro's list starts two steps higher, at 8 kHz */
    const max21100_write seq[MAX21100_CONFIG_WRITES] = {
        {MAX21100_BANK_SELECT, 0x00u}, /* bank 0 holds the configuration */
        /* accel normal + gyro normal (power mode 0x0F in [6:3]), gyro x, y, z on */
        {MAX21100_POWER_CFG, (uint8_t)(0x0Fu << 3 | 0x07u)},
        {MAX21100_GYRO_CFG1, (uint8_t)((unsigned)gbw << 2 | (unsigned)gfs)},
        {MAX21100_GYRO_CFG2, (uint8_t)godr},
        {MAX21100_PWR_ACC_CFG, (uint8_t)((unsigned)afs << 6 | 0x07u)}, /* accel x, y, z on */
        {MAX21100_ACC_CFG1, (uint8_t)((unsigned)abw << 4 | (unsigned)aodr)},
        /* [winer] initbypassMAX21100: bypass the aux I2C master (bit 7; the
         * magnetometers are not used, section III), clear data-ready on status
         * read (bits 3:2 = 10), temperature sensor on (bits 1:0 = 01). */
        {MAX21100_DR_CFG, (uint8_t)(0x80u | 0x08u | 0x01u)},
    };
    for (unsigned i = 0; i < MAX21100_CONFIG_WRITES; i++)
        out[i] = seq[i];
    return true;
}

void max21100_parse_outputs(const uint8_t raw[MAX21100_OUTPUT_BYTES], int16_t gyro[3], int16_t accel[3])
{
    for (int i = 0; i < 3; i++) {
        gyro[i] = (int16_t)(uint16_t)((uint16_t)raw[2 * i] << 8 | raw[2 * i + 1]);
        accel[i] = (int16_t)(uint16_t)((uint16_t)raw[6 + 2 * i] << 8 | raw[6 + 2 * i + 1]);
    }
}
