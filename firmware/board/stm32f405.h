/* STM32F405 register definitions: only the peripherals this firmware uses.
 *
 * Written for this project from ST's RM0090 reference manual (rev. 19,
 * STM32F405/415, 407/417, 427/437, 429/439) and ARM's Cortex-M4 Devices
 * Generic User Guide (DUI 0553) for the core peripherals; the section each
 * block comes from is named beside it. Register blocks are structs laid over
 * the peripheral's base address, every member at its documented offset
 * (checked by the _Static_asserts at the end); bit positions are named where
 * they are used.
 */
#ifndef STM32F405_H
#define STM32F405_H

#include <stddef.h>
#include <stdint.h>

#define REG volatile uint32_t

/* ---- Cortex-M4 core (DUI 0553, section 4) --------------------------------- */
typedef struct {
    REG ISER[8];         /* 0x000 interrupt set-enable */
    REG reserved0[24];
    REG ICER[8];         /* 0x080 interrupt clear-enable */
    REG reserved1[24];
    REG ISPR[8];         /* 0x100 interrupt set-pending */
    REG reserved2[24];
    REG ICPR[8];         /* 0x180 interrupt clear-pending */
    REG reserved3[24];
    REG IABR[8];         /* 0x200 active bit */
    REG reserved4[56];
    volatile uint8_t IPR[240]; /* 0x300 priority, one byte per IRQ; the F4 implements the top 4 bits */
} NVIC_TypeDef;
#define NVIC ((NVIC_TypeDef *)0xE000E100u)

typedef struct {
    REG CPUID;  /* 0x00 */
    REG ICSR;   /* 0x04 */
    REG VTOR;   /* 0x08 vector table offset */
    REG AIRCR;  /* 0x0C */
    REG SCR;    /* 0x10 */
    REG CCR;    /* 0x14 */
    volatile uint8_t SHPR[12]; /* 0x18 system handler priorities */
    REG SHCSR;  /* 0x24 */
    REG CFSR;   /* 0x28 */
    REG HFSR;   /* 0x2C */
    REG DFSR;   /* 0x30 */
    REG MMFAR;  /* 0x34 */
    REG BFAR;   /* 0x38 */
    REG AFSR;   /* 0x3C */
    REG reserved[18];
    REG CPACR;  /* 0x88 coprocessor access control: CP10/CP11 are the FPU */
} SCB_TypeDef;
#define SCB ((SCB_TypeDef *)0xE000ED00u)
#define SCB_CPACR_CP10_CP11_FULL (0xFu << 20)

#define FPU_FPCCR (*(REG *)0xE000EF34u) /* floating-point context control (ASPEN, LSPEN: lazy stacking) */

typedef struct {
    REG CTRL;  /* 0x00: bit 0 ENABLE, bit 1 TICKINT, bit 2 CLKSOURCE (1 = processor clock) */
    REG LOAD;  /* 0x04: 24-bit reload */
    REG VAL;   /* 0x08 */
    REG CALIB; /* 0x0C */
} SysTick_TypeDef;
#define SYSTICK ((SysTick_TypeDef *)0xE000E010u)

/* Data watchpoint and trace unit: CYCCNT counts core clock cycles (ARMv7-M ARM, C1.8). */
typedef struct {
    REG CTRL;   /* 0x00: bit 0 CYCCNTENA */
    REG CYCCNT; /* 0x04 */
} DWT_TypeDef;
#define DWT ((DWT_TypeDef *)0xE0001000u)
#define COREDEBUG_DEMCR (*(REG *)0xE000EDFCu) /* bit 24 TRCENA enables the DWT */

/* ---- Memory map (RM0090 section 2.3, Table 1) ------------------------------ */
#define FLASH_BASE 0x08000000u
#define CCMRAM_BASE 0x10000000u
#define SRAM1_BASE 0x20000000u
#define PERIPH_BASE 0x40000000u
#define APB1_BASE (PERIPH_BASE + 0x00000u)
#define APB2_BASE (PERIPH_BASE + 0x10000u)
#define AHB1_BASE (PERIPH_BASE + 0x20000u)
#define AHB2_BASE 0x50000000u
#define UID_BASE 0x1FFF7A10u /* 96-bit unique device ID (RM0090 section 39.1) */

/* ---- RCC (RM0090 section 7.3) ---------------------------------------------- */
typedef struct {
    REG CR;         /* 0x00 */
    REG PLLCFGR;    /* 0x04 */
    REG CFGR;       /* 0x08 */
    REG CIR;        /* 0x0C */
    REG AHB1RSTR;   /* 0x10 */
    REG AHB2RSTR;   /* 0x14 */
    REG AHB3RSTR;   /* 0x18 */
    REG reserved0;  /* 0x1C */
    REG APB1RSTR;   /* 0x20 */
    REG APB2RSTR;   /* 0x24 */
    REG reserved1[2];
    REG AHB1ENR;    /* 0x30 */
    REG AHB2ENR;    /* 0x34 */
    REG AHB3ENR;    /* 0x38 */
    REG reserved2;  /* 0x3C */
    REG APB1ENR;    /* 0x40 */
    REG APB2ENR;    /* 0x44 */
    REG reserved3[2];
    REG AHB1LPENR;  /* 0x50 */
    REG AHB2LPENR;  /* 0x54 */
    REG AHB3LPENR;  /* 0x58 */
    REG reserved4;
    REG APB1LPENR;  /* 0x60 */
    REG APB2LPENR;  /* 0x64 */
    REG reserved5[2];
    REG BDCR;       /* 0x70 */
    REG CSR;        /* 0x74 */
    REG reserved6[2];
    REG SSCGR;      /* 0x80 */
    REG PLLI2SCFGR; /* 0x84 */
} RCC_TypeDef;
#define RCC ((RCC_TypeDef *)(AHB1_BASE + 0x3800u))
#define RCC_CR_HSEON (1u << 16)
#define RCC_CR_HSERDY (1u << 17)
#define RCC_CR_PLLON (1u << 24)
#define RCC_CR_PLLRDY (1u << 25)
#define RCC_PLLCFGR_PLLSRC_HSE (1u << 22)
#define RCC_CFGR_SW_PLL 2u
#define RCC_CFGR_SWS_MASK (3u << 2)
#define RCC_CFGR_SWS_PLL (2u << 2)
#define RCC_CFGR_PPRE1_DIV4 (5u << 10)
#define RCC_CFGR_PPRE2_DIV2 (4u << 13)
#define RCC_AHB1ENR_GPIOAEN (1u << 0)
#define RCC_AHB1ENR_GPIOBEN (1u << 1)
#define RCC_AHB1ENR_GPIOCEN (1u << 2)
#define RCC_AHB1ENR_CCMDATARAMEN (1u << 20)
#define RCC_AHB2ENR_OTGFSEN (1u << 7)
#define RCC_APB1ENR_TIM6EN (1u << 4)
#define RCC_APB1ENR_I2C1EN (1u << 21)
#define RCC_APB1ENR_PWREN (1u << 28)
#define RCC_APB1RSTR_I2C1RST (1u << 21)
#define RCC_APB2ENR_TIM8EN (1u << 1)
#define RCC_APB2ENR_SPI1EN (1u << 12)

/* ---- PWR (RM0090 section 5.4) and FLASH interface (section 3.9) ------------ */
typedef struct {
    REG CR;  /* 0x00: bit 14 VOS, regulator scale 1 (needed for 168 MHz) */
    REG CSR; /* 0x04: bit 14 VOSRDY */
} PWR_TypeDef;
#define PWR ((PWR_TypeDef *)(APB1_BASE + 0x7000u))
#define PWR_CR_VOS (1u << 14)

typedef struct {
    REG ACR;     /* 0x00: LATENCY [2:0], PRFTEN bit 8, ICEN bit 9, DCEN bit 10 */
    REG KEYR;    /* 0x04 */
    REG OPTKEYR; /* 0x08 */
    REG SR;      /* 0x0C */
    REG CR;      /* 0x10 */
    REG OPTCR;   /* 0x14 */
} FLASH_TypeDef;
#define FLASH ((FLASH_TypeDef *)(AHB1_BASE + 0x3C00u))
#define FLASH_ACR_PRFTEN (1u << 8)
#define FLASH_ACR_ICEN (1u << 9)
#define FLASH_ACR_DCEN (1u << 10)

/* ---- GPIO (RM0090 section 8.4) --------------------------------------------- */
typedef struct {
    REG MODER;   /* 0x00: 2 bits per pin: 00 input, 01 output, 10 alternate, 11 analog */
    REG OTYPER;  /* 0x04: 1 = open drain */
    REG OSPEEDR; /* 0x08: 2 bits per pin, 11 = very high */
    REG PUPDR;   /* 0x0C: 2 bits per pin, 01 = pull-up */
    REG IDR;     /* 0x10 */
    REG ODR;     /* 0x14 */
    REG BSRR;    /* 0x18: bits 0-15 set, 16-31 reset, atomic */
    REG LCKR;    /* 0x1C */
    REG AFR[2];  /* 0x20, 0x24: 4 bits per pin, the alternate function number */
} GPIO_TypeDef;
#define GPIOA ((GPIO_TypeDef *)(AHB1_BASE + 0x0000u))
#define GPIOB ((GPIO_TypeDef *)(AHB1_BASE + 0x0400u))
#define GPIOC ((GPIO_TypeDef *)(AHB1_BASE + 0x0800u))

/* ---- Timers: TIM1/TIM8 advanced (RM0090 section 17.4), TIM6 basic (section 20.4).
 * Same layout; the basic timer implements only CR1, CR2, DIER, SR, EGR, CNT, PSC, ARR. */
typedef struct {
    REG CR1;   /* 0x00: CEN bit 0, CMS [6:5] (01 centre-aligned 1), ARPE bit 7 */
    REG CR2;   /* 0x04 */
    REG SMCR;  /* 0x08 */
    REG DIER;  /* 0x0C: UIE bit 0 */
    REG SR;    /* 0x10: UIF bit 0 (write 0 to clear) */
    REG EGR;   /* 0x14: UG bit 0 */
    REG CCMR1; /* 0x18: OC1M [6:4], OC1PE bit 3; OC2M [14:12], OC2PE bit 11 */
    REG CCMR2; /* 0x1C: OC3M [6:4], OC3PE bit 3 */
    REG CCER;  /* 0x20: CC1E bit 0, CC2E bit 4, CC3E bit 8 */
    REG CNT;   /* 0x24 */
    REG PSC;   /* 0x28 */
    REG ARR;   /* 0x2C */
    REG RCR;   /* 0x30 */
    REG CCR1;  /* 0x34 */
    REG CCR2;  /* 0x38 */
    REG CCR3;  /* 0x3C */
    REG CCR4;  /* 0x40 */
    REG BDTR;  /* 0x44: MOE bit 15, main output enable of the advanced timers */
    REG DCR;   /* 0x48 */
    REG DMAR;  /* 0x4C */
} TIM_TypeDef;
#define TIM6 ((TIM_TypeDef *)(APB1_BASE + 0x1000u))
#define TIM8 ((TIM_TypeDef *)(APB2_BASE + 0x0400u))
#define TIM_CR1_CEN (1u << 0)
#define TIM_CR1_CMS_CENTER1 (1u << 5)
#define TIM_CR1_ARPE (1u << 7)
#define TIM_DIER_UIE (1u << 0)
#define TIM_SR_UIF (1u << 0)
#define TIM_EGR_UG (1u << 0)
#define TIM_OCM_PWM1 6u
#define TIM_BDTR_MOE (1u << 15)

/* ---- SPI (RM0090 section 28.5) ----------------------------------------------- */
typedef struct {
    REG CR1;     /* 0x00 */
    REG CR2;     /* 0x04 */
    REG SR;      /* 0x08 */
    REG DR;      /* 0x0C */
    REG CRCPR;   /* 0x10 */
    REG RXCRCR;  /* 0x14 */
    REG TXCRCR;  /* 0x18 */
    REG I2SCFGR; /* 0x1C */
    REG I2SPR;   /* 0x20 */
} SPI_TypeDef;
#define SPI1 ((SPI_TypeDef *)(APB2_BASE + 0x3000u))
#define SPI_CR1_CPHA (1u << 0)
#define SPI_CR1_MSTR (1u << 2)
#define SPI_CR1_BR_SHIFT 3
#define SPI_CR1_SPE (1u << 6)
#define SPI_CR1_SSI (1u << 8)
#define SPI_CR1_SSM (1u << 9)
#define SPI_CR1_DFF (1u << 11)
#define SPI_SR_RXNE (1u << 0)
#define SPI_SR_TXE (1u << 1)
#define SPI_SR_BSY (1u << 7)

/* ---- I2C (RM0090 section 27.6) ----------------------------------------------- */
typedef struct {
    REG CR1;   /* 0x00 */
    REG CR2;   /* 0x04: FREQ [5:0] = APB1 clock in MHz */
    REG OAR1;  /* 0x08 */
    REG OAR2;  /* 0x0C */
    REG DR;    /* 0x10 */
    REG SR1;   /* 0x14 */
    REG SR2;   /* 0x18 */
    REG CCR;   /* 0x1C: CCR [11:0], F/S bit 15 */
    REG TRISE; /* 0x20 */
    REG FLTR;  /* 0x24 */
} I2C_TypeDef;
#define I2C1 ((I2C_TypeDef *)(APB1_BASE + 0x5400u))
#define I2C_CR1_PE (1u << 0)
#define I2C_CR1_START (1u << 8)
#define I2C_CR1_STOP (1u << 9)
#define I2C_CR1_ACK (1u << 10)
#define I2C_CR1_SWRST (1u << 15)
#define I2C_SR1_SB (1u << 0)
#define I2C_SR1_ADDR (1u << 1)
#define I2C_SR1_BTF (1u << 2)
#define I2C_SR1_RXNE (1u << 6)
#define I2C_SR1_TXE (1u << 7)
#define I2C_SR1_BERR (1u << 8)
#define I2C_SR1_ARLO (1u << 9)
#define I2C_SR1_AF (1u << 10)
#define I2C_SR2_BUSY (1u << 1)
#define I2C_CCR_FS (1u << 15)

/* ---- USB OTG FS (RM0090 section 34.16) ------------------------------------------ */
typedef struct {
    REG GOTGCTL;   /* 0x000 */
    REG GOTGINT;   /* 0x004 */
    REG GAHBCFG;   /* 0x008: GINTMSK bit 0 (global interrupt enable) */
    REG GUSBCFG;   /* 0x00C: TRDT [13:10], FHMOD bit 29, FDMOD bit 30 */
    REG GRSTCTL;   /* 0x010: CSRST bit 0, RXFFLSH bit 4, TXFFLSH bit 5, TXFNUM [10:6], AHBIDL bit 31 */
    REG GINTSTS;   /* 0x014 */
    REG GINTMSK;   /* 0x018 */
    REG GRXSTSR;   /* 0x01C */
    REG GRXSTSP;   /* 0x020: read and pop the receive status */
    REG GRXFSIZ;   /* 0x024: receive FIFO depth [words] */
    REG DIEPTXF0;  /* 0x028: EP0 transmit FIFO: start [15:0], depth [31:16], in words */
    REG HNPTXSTS;  /* 0x02C */
    REG reserved0[2];
    REG GCCFG;     /* 0x038: PWRDWN bit 16 (transceiver on), NOVBUSSENS bit 21 */
    REG CID;       /* 0x03C */
    REG reserved1[48];
    REG HPTXFSIZ;  /* 0x100 */
    REG DIEPTXF[3]; /* 0x104.. EP1..EP3 transmit FIFOs */
} USB_OTG_GlobalTypeDef;

typedef struct {
    REG DCFG;       /* 0x800: DSPD [1:0] (11 = full speed), DAD [10:4] (device address) */
    REG DCTL;       /* 0x804: SDIS bit 1 (soft disconnect), CGINAK bit 8 */
    REG DSTS;       /* 0x808 */
    REG reserved0;
    REG DIEPMSK;    /* 0x810 */
    REG DOEPMSK;    /* 0x814 */
    REG DAINT;      /* 0x818: IN endpoints [15:0], OUT endpoints [31:16] */
    REG DAINTMSK;   /* 0x81C */
    REG reserved1[2];
    REG DVBUSDIS;   /* 0x828 */
    REG DVBUSPULSE; /* 0x82C */
    REG reserved2;
    REG DIEPEMPMSK; /* 0x834 */
} USB_OTG_DeviceTypeDef;

typedef struct {
    REG CTL;   /* +0x00 DIEPCTLx / DOEPCTLx */
    REG reserved0;
    REG INT;   /* +0x08 DIEPINTx / DOEPINTx */
    REG reserved1;
    REG TSIZ;  /* +0x10 DIEPTSIZx / DOEPTSIZx: XFRSIZ [18:0], PKTCNT [28:19], STUPCNT [30:29] (EP0 OUT) */
    REG reserved2;
    REG TXFSTS; /* +0x18 DTXFSTSx (IN only): free words in the endpoint's FIFO */
    REG reserved3;
} USB_OTG_EndpointTypeDef;

#define USB_OTG_FS_BASE 0x50000000u
#define USB_OTG_GLOBAL ((USB_OTG_GlobalTypeDef *)USB_OTG_FS_BASE)
#define USB_OTG_DEVICE ((USB_OTG_DeviceTypeDef *)(USB_OTG_FS_BASE + 0x800u))
#define USB_OTG_INEP(n) ((USB_OTG_EndpointTypeDef *)(USB_OTG_FS_BASE + 0x900u + 0x20u * (n)))
#define USB_OTG_OUTEP(n) ((USB_OTG_EndpointTypeDef *)(USB_OTG_FS_BASE + 0xB00u + 0x20u * (n)))
#define USB_OTG_PCGCCTL (*(REG *)(USB_OTG_FS_BASE + 0xE00u))
#define USB_OTG_FIFO(n) (*(REG *)(USB_OTG_FS_BASE + 0x1000u * ((n) + 1u)))

#define OTG_GAHBCFG_GINTMSK (1u << 0)
#define OTG_GUSBCFG_TRDT_SHIFT 10
#define OTG_GUSBCFG_FDMOD (1u << 30)
#define OTG_GRSTCTL_CSRST (1u << 0)
#define OTG_GRSTCTL_RXFFLSH (1u << 4)
#define OTG_GRSTCTL_TXFFLSH (1u << 5)
#define OTG_GRSTCTL_TXFNUM_ALL (0x10u << 6)
#define OTG_GRSTCTL_AHBIDL (1u << 31)
#define OTG_GINT_CMOD (1u << 0)
#define OTG_GINT_RXFLVL (1u << 4)
#define OTG_GINT_USBSUSP (1u << 11)
#define OTG_GINT_USBRST (1u << 12)
#define OTG_GINT_ENUMDNE (1u << 13)
#define OTG_GINT_IEPINT (1u << 18)
#define OTG_GINT_OEPINT (1u << 19)
#define OTG_GINT_WKUPINT (1u << 31)
#define OTG_GCCFG_PWRDWN (1u << 16)
#define OTG_GCCFG_NOVBUSSENS (1u << 21)
#define OTG_DCFG_DSPD_FS 3u
#define OTG_DCFG_DAD_SHIFT 4
#define OTG_DCTL_SDIS (1u << 1)
#define OTG_DCTL_CGINAK (1u << 8)
#define OTG_EPCTL_MPSIZ_MASK 0x7FFu
#define OTG_EPCTL_USBAEP (1u << 15)
#define OTG_EPCTL_EPTYP_SHIFT 18
#define OTG_EPCTL_STALL (1u << 21)
#define OTG_EPCTL_TXFNUM_SHIFT 22
#define OTG_EPCTL_CNAK (1u << 26)
#define OTG_EPCTL_SNAK (1u << 27)
#define OTG_EPCTL_SD0PID (1u << 28)
#define OTG_EPCTL_EPDIS (1u << 30)
#define OTG_EPCTL_EPENA (1u << 31)
#define OTG_EPINT_XFRC (1u << 0)
#define OTG_DOEPINT_STUP (1u << 3)
#define OTG_TSIZ_PKTCNT_SHIFT 19
#define OTG_TSIZ_STUPCNT_SHIFT 29
#define OTG_RXSTS_EPNUM_MASK 0xFu
#define OTG_RXSTS_BCNT_SHIFT 4
#define OTG_RXSTS_BCNT_MASK 0x7FFu
#define OTG_RXSTS_PKTSTS_SHIFT 17
#define OTG_RXSTS_PKTSTS_MASK 0xFu
#define OTG_PKTSTS_OUT_DATA 2u
#define OTG_PKTSTS_SETUP_DATA 6u

/* ---- Interrupt numbers (RM0090 section 12.2, Table 61) ------------------------------ */
#define TIM6_DAC_IRQn 54
#define OTG_FS_IRQn 67
#define IRQ_COUNT 82 /* positions 0..81 on the STM32F405/407 */

static inline void nvic_enable(int irq, uint8_t priority)
{
    NVIC->IPR[irq] = (uint8_t)(priority << 4); /* 4 priority bits, the top nibble */
    NVIC->ISER[irq >> 5] = 1u << (irq & 31);
}

static inline void nvic_set_pending(int irq)
{
    NVIC->ISPR[irq >> 5] = 1u << (irq & 31);
}

static inline void nvic_disable(int irq)
{
    NVIC->ICER[irq >> 5] = 1u << (irq & 31);
    __asm__ volatile("dsb\n isb" ::: "memory");
}

/* The offsets above are the manual's; hold the structs to them. */
_Static_assert(offsetof(RCC_TypeDef, AHB1ENR) == 0x30, "RCC AHB1ENR");
_Static_assert(offsetof(RCC_TypeDef, APB2ENR) == 0x44, "RCC APB2ENR");
_Static_assert(offsetof(RCC_TypeDef, PLLI2SCFGR) == 0x84, "RCC PLLI2SCFGR");
_Static_assert(offsetof(GPIO_TypeDef, AFR) == 0x20, "GPIO AFR");
_Static_assert(offsetof(TIM_TypeDef, BDTR) == 0x44, "TIM BDTR");
_Static_assert(offsetof(SPI_TypeDef, I2SPR) == 0x20, "SPI I2SPR");
_Static_assert(offsetof(I2C_TypeDef, FLTR) == 0x24, "I2C FLTR");
_Static_assert(offsetof(USB_OTG_GlobalTypeDef, GCCFG) == 0x38, "OTG GCCFG");
_Static_assert(offsetof(USB_OTG_GlobalTypeDef, DIEPTXF) == 0x104, "OTG DIEPTXF1");
_Static_assert(offsetof(USB_OTG_DeviceTypeDef, DIEPEMPMSK) == 0x34, "OTG DIEPEMPMSK");
_Static_assert(sizeof(USB_OTG_EndpointTypeDef) == 0x20, "OTG endpoint stride");
_Static_assert(offsetof(NVIC_TypeDef, IPR) == 0x300, "NVIC IPR");
_Static_assert(offsetof(SCB_TypeDef, CPACR) == 0x88, "SCB CPACR");

#endif /* STM32F405_H */
