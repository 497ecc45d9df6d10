/* The MAX21100 on I2C1, polled (register map and codes in core/max21100.c).
 *
 * Called from the main loop, never from the 10 kHz interrupt: a 12-byte read at
 * 400 kHz takes about (3 + 12) x 9 bits / 400 kHz = 340 us, three control
 * periods. The I2C peripheral stretches SCL while the control interrupt
 * pre-empts the loop, which the bus allows. Every wait has a timeout, and a
 * stuck bus is reset, so a missing IMU costs telemetry freshness
 * (ST_IMU_ERROR), never the control loop.
 *
 * Master transfers follow RM0090 section 27.3.3 (the I2C v1 peripheral's
 * event sequence: SB, ADDR, TXE/BTF, and the N > 2 reception ending with
 * ACK cleared before the last two bytes).
 */
#include "board.h"
#include "stm32f405.h"

#define TIMEOUT_CYCLES (BOARD_SYSCLK_HZ / 1000u) /* 1 ms, three times a whole read */

static bool wait_sr1(uint32_t flag)
{
    uint32_t start = board_cycles();
    while (!(I2C1->SR1 & flag)) {
        if (I2C1->SR1 & (I2C_SR1_AF | I2C_SR1_ARLO | I2C_SR1_BERR))
            return false; /* no acknowledge, arbitration lost, bus error */
        if (board_cycles() - start > TIMEOUT_CYCLES)
            return false;
    }
    return true;
}

static void bus_reset(void)
{
    I2C1->CR1 |= I2C_CR1_STOP;
    I2C1->CR1 = I2C_CR1_SWRST; /* RM0090: software reset releases a stuck peripheral */
    I2C1->CR1 = 0;
    imu_init_bus();
}

void imu_init_bus(void)
{
    RCC->AHB1ENR |= RCC_AHB1ENR_GPIOBEN;
    RCC->APB1ENR |= RCC_APB1ENR_I2C1EN;
    (void)RCC->APB1ENR;
    /* PB6 SCL, PB7 SDA: alternate function 4, open drain, pull-ups as a backup
     * to the board's resistors. */
    GPIOB->MODER = (GPIOB->MODER & ~(0xFu << 12)) | (0xAu << 12);
    GPIOB->OTYPER |= 3u << 6;
    GPIOB->OSPEEDR |= 0xFu << 12;
    GPIOB->PUPDR = (GPIOB->PUPDR & ~(0xFu << 12)) | (0x5u << 12);
    GPIOB->AFR[0] = (GPIOB->AFR[0] & ~(0xFFu << 24)) | (0x44u << 24);
    I2C1->CR1 = 0;
    I2C1->CR2 = BOARD_APB1_HZ / 1000000u; /* FREQ: 42 (MHz) */
    /* Fast mode, duty 2:1: f = PCLK1 / (3 CCR), so CCR = 42 MHz / (3 x 400 kHz) = 35. */
    I2C1->CCR = I2C_CCR_FS | (BOARD_APB1_HZ / (3u * BOARD_I2C_HZ));
    /* TRISE = 300 ns (fast-mode maximum) x 42 MHz + 1 = 13. */
    I2C1->TRISE = (BOARD_APB1_HZ / 1000000u) * 300u / 1000u + 1u;
    I2C1->CR1 = I2C_CR1_PE;
}

static bool start_address(uint8_t addr_rw)
{
    I2C1->CR1 |= I2C_CR1_START;
    if (!wait_sr1(I2C_SR1_SB))
        return false;
    I2C1->DR = addr_rw;
    if (!wait_sr1(I2C_SR1_ADDR))
        return false;
    return true;
}

static bool write_reg(uint8_t reg, uint8_t value)
{
    bool ok = start_address((uint8_t)(BOARD_MAX21100_ADDR << 1));
    if (ok) {
        (void)I2C1->SR2; /* reading SR1 then SR2 clears ADDR */
        I2C1->DR = reg;
        ok = wait_sr1(I2C_SR1_TXE);
    }
    if (ok) {
        I2C1->DR = value;
        ok = wait_sr1(I2C_SR1_BTF);
    }
    I2C1->CR1 |= I2C_CR1_STOP;
    if (!ok)
        bus_reset();
    return ok;
}

/* Read n >= 3 bytes from reg onwards. */
static bool read_regs(uint8_t reg, uint8_t *dst, uint32_t n)
{
    bool ok = start_address((uint8_t)(BOARD_MAX21100_ADDR << 1));
    if (ok) {
        (void)I2C1->SR2;
        I2C1->DR = reg;
        ok = wait_sr1(I2C_SR1_BTF);
    }
    ok = ok && start_address((uint8_t)(BOARD_MAX21100_ADDR << 1 | 1u)); /* repeated start, read */
    if (ok) {
        I2C1->CR1 |= I2C_CR1_ACK;
        (void)I2C1->SR2;
        uint32_t i = 0;
        while (ok && n - i > 3u) {
            ok = wait_sr1(I2C_SR1_RXNE);
            dst[i++] = (uint8_t)I2C1->DR;
        }
        /* The last three: wait until byte N-2 is in DR and N-1 in the shift register,
         * NACK the last, then STOP between reading N-2 and N-1 (RM0090 27.3.3). */
        ok = ok && wait_sr1(I2C_SR1_BTF);
        if (ok) {
            I2C1->CR1 &= ~I2C_CR1_ACK;
            dst[i++] = (uint8_t)I2C1->DR;
            ok = wait_sr1(I2C_SR1_BTF);
        }
        if (ok) {
            I2C1->CR1 |= I2C_CR1_STOP;
            dst[i++] = (uint8_t)I2C1->DR;
            ok = wait_sr1(I2C_SR1_RXNE);
            dst[i++] = (uint8_t)I2C1->DR;
            return true;
        }
    }
    I2C1->CR1 |= I2C_CR1_STOP;
    bus_reset();
    return false;
}

bool imu_configure(const max21100_settings *s)
{
    max21100_write w[MAX21100_CONFIG_WRITES];
    uint8_t who[3];
    if (!max21100_config(s, w))
        return false;
    if (!read_regs(MAX21100_WHO_AM_I, who, 3) || who[0] != MAX21100_WHO_AM_I_VALUE)
        return false;
    for (unsigned i = 0; i < MAX21100_CONFIG_WRITES; i++)
        if (!write_reg(w[i].reg, w[i].value))
            return false;
    return true;
}

bool imu_read(int16_t gyro[3], int16_t accel[3])
{
    uint8_t raw[MAX21100_OUTPUT_BYTES];
    if (!read_regs(MAX21100_GYRO_X_H, raw, MAX21100_OUTPUT_BYTES))
        return false;
    max21100_parse_outputs(raw, gyro, accel);
    return true;
}
