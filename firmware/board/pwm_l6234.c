/* Three-phase PWM to the L6234 on TIM8 (RM0090 section 17).
 *
 * The L6234 has, per half bridge, an input INx (high: upper switch on, low:
 * lower switch on, with its own dead time) and an enable ENx (low: both off).
 * INx takes the PWM; ENx is a plain output held high while driving. TIM8 runs
 * centre-aligned at 20 kHz (BOARD_PWM_ARR = 4200 ticks of 168 MHz each way),
 * PWM mode 1 on CH1..CH3 with preloaded compare registers, so a new duty
 * takes effect at the next period, never mid-pulse. TIM8 is an advanced
 * timer: its outputs stay off until BDTR.MOE is set.
 */
#include "board.h"
#include "stm32f405.h"

#define EN_PINS (7u << 10) /* PC10, PC11, PC12: EN1..EN3 */

void pwm_init(void)
{
    RCC->AHB1ENR |= RCC_AHB1ENR_GPIOCEN;
    RCC->APB2ENR |= RCC_APB2ENR_TIM8EN;
    (void)RCC->APB2ENR;
    GPIOC->BSRR = EN_PINS << 16; /* bridge off before the pins become outputs */
    /* PC6, PC7, PC8: alternate function 3 (TIM8_CH1..3); PC10..12 outputs. */
    GPIOC->MODER = (GPIOC->MODER & ~(0x3Fu << 12 | 0x3Fu << 20)) | (0x2Au << 12) | (0x15u << 20);
    GPIOC->OSPEEDR |= 0x3Fu << 12;
    GPIOC->AFR[0] = (GPIOC->AFR[0] & ~(0xFFu << 24)) | (0x33u << 24);
    GPIOC->AFR[1] = (GPIOC->AFR[1] & ~0xFu) | 0x3u;
    TIM8->PSC = 0;
    TIM8->ARR = BOARD_PWM_ARR;
    TIM8->CCMR1 = (TIM_OCM_PWM1 << 4) | (1u << 3) | (TIM_OCM_PWM1 << 12) | (1u << 11); /* OC1, OC2 with preload */
    TIM8->CCMR2 = (TIM_OCM_PWM1 << 4) | (1u << 3);                                     /* OC3 with preload */
    TIM8->CCR1 = TIM8->CCR2 = TIM8->CCR3 = BOARD_PWM_ARR / 2u; /* 50 %: zero phase voltage */
    TIM8->CCER = (1u << 0) | (1u << 4) | (1u << 8);           /* CC1E, CC2E, CC3E */
    TIM8->BDTR = TIM_BDTR_MOE;
    TIM8->EGR = TIM_EGR_UG; /* load the preloaded values */
    TIM8->CR1 = TIM_CR1_CMS_CENTER1 | TIM_CR1_ARPE | TIM_CR1_CEN;
}

void pwm_set(const float duty[3])
{
    volatile uint32_t *ccr[3] = {&TIM8->CCR1, &TIM8->CCR2, &TIM8->CCR3};
    for (int k = 0; k < 3; k++) {
        float d = duty[k] < 0.0f ? 0.0f : duty[k] > 1.0f ? 1.0f : duty[k];
        *ccr[k] = (uint32_t)(d * (float)BOARD_PWM_ARR + 0.5f);
    }
}

void pwm_enable(bool on)
{
    GPIOC->BSRR = on ? EN_PINS : EN_PINS << 16;
}

void board_motor_off(void)
{
    /* Only the GPIO, whatever state the clocks or the timer are in. */
    GPIOC->BSRR = EN_PINS << 16;
}
