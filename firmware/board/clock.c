/* System clock: 8 MHz HSE -> PLL -> 168 MHz (RM0090 sections 6.2 and 6.3). */
#include "board.h"
#include "stm32f405.h"

void clock_init(void)
{
    /* Regulator scale 1: needed above 144 MHz (RM0090 section 5.1.3). */
    RCC->APB1ENR |= RCC_APB1ENR_PWREN;
    PWR->CR |= PWR_CR_VOS;
    RCC->CR |= RCC_CR_HSEON;
    while (!(RCC->CR & RCC_CR_HSERDY))
        ; /* no crystal, no USB: there is nothing useful to fall back to, so wait */
    /* PLLM [5:0], PLLN [14:6], PLLP [17:16] (0 = /2), PLLSRC bit 22, PLLQ [27:24];
     * the reserved bits keep their reset values, as RM0090 asks. */
    const uint32_t fields = 0x3Fu | (0x1FFu << 6) | (3u << 16) | RCC_PLLCFGR_PLLSRC_HSE | (0xFu << 24);
    RCC->PLLCFGR = (RCC->PLLCFGR & ~fields) | BOARD_PLL_M | (BOARD_PLL_N << 6) | (((BOARD_PLL_P / 2u) - 1u) << 16) |
                   RCC_PLLCFGR_PLLSRC_HSE | (BOARD_PLL_Q << 24);
    RCC->CR |= RCC_CR_PLLON;
    while (!(RCC->CR & RCC_CR_PLLRDY))
        ;
    /* Wait states before the faster clock, with prefetch and the ART caches on. */
    FLASH->ACR = BOARD_FLASH_WAIT_STATES | FLASH_ACR_PRFTEN | FLASH_ACR_ICEN | FLASH_ACR_DCEN;
    while ((FLASH->ACR & 7u) != BOARD_FLASH_WAIT_STATES)
        ;
    /* AHB /1 = 168 MHz, APB1 /4 = 42 MHz, APB2 /2 = 84 MHz (their maxima): the
     * prescalers first, so no bus ever runs above its limit, then the switch. */
    RCC->CFGR = RCC_CFGR_PPRE1_DIV4 | RCC_CFGR_PPRE2_DIV2;
    RCC->CFGR = RCC_CFGR_PPRE1_DIV4 | RCC_CFGR_PPRE2_DIV2 | RCC_CFGR_SW_PLL;
    while ((RCC->CFGR & RCC_CFGR_SWS_MASK) != RCC_CFGR_SWS_PLL)
        ;
}

void board_cycle_counter_init(void)
{
    COREDEBUG_DEMCR |= 1u << 24; /* TRCENA */
    DWT->CYCCNT = 0;
    DWT->CTRL |= 1u; /* CYCCNTENA */
}

uint32_t board_cycles(void)
{
    return DWT->CYCCNT;
}

void board_delay_us(uint32_t us)
{
    uint32_t start = DWT->CYCCNT, wait = us * (BOARD_SYSCLK_HZ / 1000000u);
    while (DWT->CYCCNT - start < wait) /* unsigned difference: right across the wrap */
        ;
}
