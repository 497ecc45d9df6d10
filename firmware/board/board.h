/* The control unit of the paper (section III, Fig. 3): STM32F405 at 168 MHz,
 * AS5048A on SPI, MAX21100 on I2C, one L6234 bridge driven by PWM, USB.
 *
 * The paper gives no schematic, so the pin map below is an ASSUMPTION, chosen
 * for the LQFP64 package from the alternate-function table of the STM32F405
 * datasheet (DS8626, Table 9) so that no two functions share a pin; change it
 * here to match the real board:
 *
 *   AS5048A   SPI1: PA5 SCK, PA6 MISO, PA7 MOSI (AF5); PA4 CSn (GPIO)
 *   MAX21100  I2C1: PB6 SCL, PB7 SDA (AF4), open drain, 4.7 kohm pull-ups on the board
 *   L6234     TIM8 CH1..CH3 on PC6, PC7, PC8 (AF3) -> IN1..IN3; EN1..EN3 on PC10..PC12 (GPIO)
 *   USB       OTG_FS: PA11 DM, PA12 DP (AF10); VBUS sensing off (PA9 free)
 *   crystal   8 MHz HSE (assumption: the common value; BOARD_HSE_HZ)
 */
#ifndef BOARD_H
#define BOARD_H

#include <stdbool.h>
#include <stdint.h>

#include "as5048a.h"
#include "max21100.h"

/* ---- clocks (RM0090 section 6.3.2 and Table 10) ---------------------------------- */
#define BOARD_HSE_HZ 8000000u        /* assumption: 8 MHz crystal */
#define BOARD_SYSCLK_HZ 168000000u   /* paper section III: 168 MHz */
#define BOARD_PLL_M (BOARD_HSE_HZ / 2000000u) /* 2 MHz VCO input, RM0090's recommended value (less jitter) */
#define BOARD_PLL_N 168u             /* VCO 336 MHz */
#define BOARD_PLL_P 2u               /* SYSCLK = 336 / 2 = 168 MHz */
#define BOARD_PLL_Q 7u               /* USB 48 MHz = 336 / 7, exact as full speed needs */
#define BOARD_APB1_HZ (BOARD_SYSCLK_HZ / 4u) /* 42 MHz, the APB1 maximum */
#define BOARD_APB2_HZ (BOARD_SYSCLK_HZ / 2u) /* 84 MHz, the APB2 maximum */
#define BOARD_TIM_APB1_HZ (2u * BOARD_APB1_HZ) /* timers run at twice a divided APB clock: 84 MHz */
#define BOARD_TIM_APB2_HZ (2u * BOARD_APB2_HZ) /* 168 MHz */
#define BOARD_FLASH_WAIT_STATES 5u   /* RM0090 Table 10: 150 < HCLK <= 168 MHz at 2.7-3.6 V */
_Static_assert(BOARD_HSE_HZ / BOARD_PLL_M * BOARD_PLL_N / BOARD_PLL_P == BOARD_SYSCLK_HZ, "PLL gives 168 MHz");
_Static_assert(BOARD_HSE_HZ / BOARD_PLL_M * BOARD_PLL_N / BOARD_PLL_Q == 48000000u, "PLL gives USB 48 MHz");

/* ---- rates ------------------------------------------------------------------------- */
/* The L6234 PWM: 20 kHz, above hearing and two PWM periods per control cycle
 * (assumption; the L6234 switches up to 150 kHz). Centre-aligned: the counter
 * runs up and down, so the period is 2 * ARR timer ticks. */
#define BOARD_PWM_HZ 20000u
#define BOARD_PWM_ARR (BOARD_TIM_APB2_HZ / (2u * BOARD_PWM_HZ)) /* 4200 ticks = duty resolution 1/4200 */

/* Rotor alignment at power-on (main.c align_rotor). Assumptions: 20 % of the
 * supply (a 1.2 V phase amplitude at 12 V, about 0.1 A in the 12.6 ohm winding:
 * enough to pull the unloaded rotor round, little heat), held 300 ms per
 * position (the rotor settles on the field's spring in tens of ms). */
#define ALIGN_DRIVE_FRACTION 0.2f
#define ALIGN_HOLD_MS 300u

/* Interrupt priorities (0 = most urgent): the control cycle pre-empts USB. */
#define BOARD_CONTROL_IRQ_PRIORITY 0u
#define BOARD_USB_IRQ_PRIORITY 2u

/* The MAX21100's I2C address: ADO low (assumption; 0x59 with ADO high). */
#define BOARD_MAX21100_ADDR MAX21100_I2C_ADDR_ADO0
#define BOARD_I2C_HZ 400000u /* fast mode */

/* ---- clock.c --------------------------------------------------------------------------- */
void clock_init(void);            /* HSE + PLL to 168 MHz, flash wait states, bus prescalers */
void board_cycle_counter_init(void);
uint32_t board_cycles(void);      /* DWT CYCCNT: core clock cycles */
void board_delay_us(uint32_t us);

/* ---- encoder_spi.c ------------------------------------------------------------------------ */
void encoder_init(void);
/* Read the angle register: two 16-bit frames (READ ANGLE, then NOP to clock out
 * the answer). On AS5048A_OK *count is the new 14-bit angle. */
as5048a_status encoder_read(uint16_t *count);

/* ---- imu_i2c.c ------------------------------------------------------------------------------ */
void imu_init_bus(void);
/* Check WHO_AM_I and write the configuration; false when the chip does not answer. */
bool imu_configure(const max21100_settings *s);
/* Burst-read the six outputs (12 bytes from GYRO_X_H); false on a bus error or timeout. */
bool imu_read(int16_t gyro[3], int16_t accel[3]);

/* ---- pwm_l6234.c ------------------------------------------------------------------------------ */
void pwm_init(void);
void pwm_set(const float duty[3]); /* duties in [0, 1], applied at the next PWM period */
void pwm_enable(bool on);          /* L6234 EN1..EN3: off = all outputs high impedance */
void board_motor_off(void);        /* for fault handlers: bridge off, touching only GPIO */

#endif /* BOARD_H */
