/* The AS5048A on SPI1 (frames and parity in core/as5048a.c).
 *
 * Mode 1 (CPOL 0, CPHA 1), 16-bit frames, MSB first (datasheet, SPI section).
 * SCK = APB2 84 MHz / 16 = 5.25 MHz, under the chip's 10 MHz. One reading is
 * two frames: READ ANGLE, then a read of NOP that clocks the angle out (the
 * answer to a command comes in the next frame), so the angle is this cycle's,
 * not the previous one's: about 2 x 16 / 5.25 MHz = 6.1 us of busy wait, plus
 * the chip's CSn timing (datasheet: 350 ns CSn high between frames, 350 ns
 * from CSn low to the first clock edge).
 */
#include "board.h"
#include "stm32f405.h"

#define CS_PIN 4u        /* PA4 */
#define SPI_BR_DIV16 3u  /* BR = 011: fPCLK / 16 (RM0090 SPI_CR1) */
#define T_CSN_CYCLES 60u /* 350 ns at 168 MHz = 59 cycles */

static as5048a_status pending_error = AS5048A_OK; /* clear the chip's error flag on the next read */

static void spin(uint32_t cycles)
{
    uint32_t start = board_cycles();
    while (board_cycles() - start < cycles)
        ;
}

static uint16_t transfer(uint16_t out)
{
    GPIOA->BSRR = 1u << (CS_PIN + 16u); /* CSn low */
    spin(T_CSN_CYCLES);
    while (!(SPI1->SR & SPI_SR_TXE))
        ;
    SPI1->DR = out;
    while (!(SPI1->SR & SPI_SR_RXNE))
        ;
    uint16_t in = (uint16_t)SPI1->DR;
    while (SPI1->SR & SPI_SR_BSY)
        ;
    GPIOA->BSRR = 1u << CS_PIN; /* CSn high */
    spin(T_CSN_CYCLES);
    return in;
}

void encoder_init(void)
{
    RCC->AHB1ENR |= RCC_AHB1ENR_GPIOAEN;
    RCC->APB2ENR |= RCC_APB2ENR_SPI1EN;
    (void)RCC->APB2ENR;
    /* PA5, PA6, PA7: alternate function 5 (SPI1); PA4: output, idle high. */
    GPIOA->BSRR = 1u << CS_PIN;
    GPIOA->MODER = (GPIOA->MODER & ~(0xFFu << 8)) | (0xA9u << 8); /* PA4 01, PA5-7 10 */
    GPIOA->OSPEEDR |= 0xFFu << 8;
    GPIOA->AFR[0] = (GPIOA->AFR[0] & ~(0xFFFu << 20)) | (0x555u << 20);
    /* Master, software NSS, 16-bit, mode 1. */
    SPI1->CR1 = SPI_CR1_MSTR | (SPI_BR_DIV16 << SPI_CR1_BR_SHIFT) | SPI_CR1_CPHA | SPI_CR1_DFF | SPI_CR1_SSM |
                SPI_CR1_SSI;
    SPI1->CR1 |= SPI_CR1_SPE;
}

as5048a_status encoder_read(uint16_t *count)
{
    if (pending_error == AS5048A_ERROR_FLAG) {
        /* Reading Clear Error Flag clears EF (its answer, the flags, comes in the next frame). */
        (void)transfer(as5048a_read_command(AS5048A_REG_CLEAR_ERROR_FLAG));
        pending_error = AS5048A_OK;
    }
    (void)transfer(as5048a_read_command(AS5048A_REG_ANGLE));
    uint16_t frame = transfer(as5048a_read_command(AS5048A_REG_NOP));
    as5048a_status s = as5048a_parse(frame, count);
    if (s == AS5048A_ERROR_FLAG)
        pending_error = s;
    return s;
}
