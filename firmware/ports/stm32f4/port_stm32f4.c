/* The stm32f4 port: a real board with an STM32F405/F407 (Cortex-M4F), the MCU of ODrive v3
 * and VESC. Compiled by make test, not run here (QEMU models none of the peripherals
 * below). Registers and bits: ST RM0090 (STM32F405/415/407/417 reference manual); the
 * section of each block is named beside it.
 *
 * The wiring this port assumes (docs/firmware.md, "Porting"):
 *   8 MHz crystal (HSE); SYSCLK 168 MHz from the PLL, APB1 42 MHz, APB2 84 MHz
 *   USART1, 1 Mbaud 8N1: PB6 TX, PB7 RX (AF7); receive interrupt -> fw_rx_isr
 *   drives: sign-magnitude H-bridges, PWM 20 kHz on TIM1 CH1 PA8 (inner) and CH2 PA9
 *     (outer) (AF1), direction PC0 (inner) and PC1 (outer), enable of both PC2 (high:
 *     on; an external pull-down keeps the bridges off through a reset)
 *   encoders: quadrature on TIM2 CH1/CH2 PA15/PB3 (inner, AF1) and TIM5 CH1/CH2 PA0/PA1
 *     (outer, AF2), both 32-bit counters
 *   current sensors: bidirectional, 0 A at mid-scale, on ADC1 IN14 PC4 (inner) and IN15
 *     PC5 (outer), converted continuously and moved to RAM by DMA2 stream 0
 *   limit switches PB0 (inner) and PB1 (outer), e-stop PB2: normally-closed contacts to
 *     ground with pull-ups, so that a pressed switch and a broken wire both read high
 *   IWDG: about 250 ms; the main loop refreshes it on every pass, and passes at least on
 *     every SysTick interrupt (a sub-period of the control tick, under 100 ms) */
#include "cm.h"
#include "fw.h"
#include "gimbal_params.h"
#include "hal.h"
#include "rig_board.h"

#define CPU_HZ 168000000u
#define APB2_HZ 84000000u
#define TIM1_HZ 168000000u     /* APB2 timers run at twice the bus clock */
#define BAUD 1000000u
#define PWM_HZ 20000u
#define PWM_TOP (TIM1_HZ / PWM_HZ - 1u)

/* RCC (RM0090 Sect. 7.3) and the flash interface (3.9) */
#define RCC 0x40023800u
#define RCC_CR REG32(RCC + 0x00u)
#define RCC_PLLCFGR REG32(RCC + 0x04u)
#define RCC_CFGR REG32(RCC + 0x08u)
#define RCC_AHB1ENR REG32(RCC + 0x30u)
#define RCC_APB1ENR REG32(RCC + 0x40u)
#define RCC_APB2ENR REG32(RCC + 0x44u)
#define FLASH_ACR REG32(0x40023C00u)
#define PWR_CR REG32(0x40007000u)

/* GPIO (Sect. 8.4) */
#define GPIOA 0x40020000u
#define GPIOB 0x40020400u
#define GPIOC 0x40020800u
#define GPIO_MODER(g) REG32((g) + 0x00u)
#define GPIO_OSPEEDR(g) REG32((g) + 0x08u)
#define GPIO_PUPDR(g) REG32((g) + 0x0Cu)
#define GPIO_IDR(g) REG32((g) + 0x10u)
#define GPIO_BSRR(g) REG32((g) + 0x18u)
#define GPIO_AFR(g, n) REG32((g) + 0x20u + 4u * (n))
enum { MODE_INPUT = 0, MODE_OUTPUT = 1, MODE_AF = 2, MODE_ANALOG = 3 };

/* timers (Sect. 17, 18) */
#define TIM1 0x40010000u
#define TIM2 0x40000000u
#define TIM5 0x40000C00u
#define TIM_CR1(t) REG32((t) + 0x00u)
#define TIM_SMCR(t) REG32((t) + 0x08u)
#define TIM_EGR(t) REG32((t) + 0x14u)
#define TIM_CCMR1(t) REG32((t) + 0x18u)
#define TIM_CCER(t) REG32((t) + 0x20u)
#define TIM_CNT(t) REG32((t) + 0x24u)
#define TIM_ARR(t) REG32((t) + 0x2Cu)
#define TIM_CCR(t, ch) REG32((t) + 0x30u + 4u * (ch))
#define TIM_BDTR(t) REG32((t) + 0x44u)

/* ADC1 (Sect. 13.13) and DMA2 stream 0 (Sect. 10.5) */
#define ADC1 0x40012000u
#define ADC_CR1 REG32(ADC1 + 0x04u)
#define ADC_CR2 REG32(ADC1 + 0x08u)
#define ADC_SMPR1 REG32(ADC1 + 0x0Cu)
#define ADC_SQR1 REG32(ADC1 + 0x2Cu)
#define ADC_SQR3 REG32(ADC1 + 0x34u)
#define ADC_DR_ADDRESS (ADC1 + 0x4Cu)
#define ADC_CCR REG32(0x40012304u)
#define DMA2 0x40026400u
#define DMA2_S0CR REG32(DMA2 + 0x10u)
#define DMA2_S0NDTR REG32(DMA2 + 0x14u)
#define DMA2_S0PAR REG32(DMA2 + 0x18u)
#define DMA2_S0M0AR REG32(DMA2 + 0x1Cu)

/* USART1 (Sect. 30.6) */
#define USART1 0x40011000u
#define USART_SR REG32(USART1 + 0x00u)
#define USART_DR REG32(USART1 + 0x04u)
#define USART_BRR REG32(USART1 + 0x08u)
#define USART_CR1 REG32(USART1 + 0x0Cu)
#define USART1_IRQ 37u

/* IWDG (Sect. 19.4) */
#define IWDG_KR REG32(0x40003000u)
#define IWDG_PR REG32(0x40003004u)
#define IWDG_RLR REG32(0x40003008u)

/* the 96-bit unique device id (Sect. 39.1) */
#define UID(n) REG32(0x1FFF7A10u + 4u * (n))

/* the encoders count from 0 at power-up: the position (counts) of that moment. A rig with
 * absolute encoders reads them instead; this one must power up with the gimbals parked
 * where these say (the middle of the travel: docs/firmware.md, what to measure first). */
#define TWO_PI 6.28318530717958647692
static const int32_t encoder_at_power_up[HAL_AXES] = {
    (int32_t)(0.5 * (INNER_TRAVEL_LOWER + INNER_TRAVEL_UPPER) / (TWO_PI / INNER_SENSORS_ENCODER_COUNTS)),
    (int32_t)(0.5 * (OUTER_TRAVEL_LOWER + OUTER_TRAVEL_UPPER) / (TWO_PI / OUTER_SENSORS_ENCODER_COUNTS)),
};
/* the current converters' mid-scale (12 bits): 0 A */
#define ADC_ZERO 2048

static HalBoard board = RIG_BOARD(0);   /* the id: the chip's unique id, in hal_init */
static volatile uint16_t adc_raw[HAL_AXES];   /* written by DMA */
static const uint32_t pwm_timer_channel[HAL_AXES] = {0, 1};

static void pin_mode(uint32_t gpio, unsigned pin, unsigned mode, unsigned af)
{
    GPIO_MODER(gpio) = (GPIO_MODER(gpio) & ~(3u << (2 * pin))) | (mode << (2 * pin));
    if (mode == MODE_AF) {
        unsigned reg = pin / 8, shift = 4 * (pin % 8);
        GPIO_AFR(gpio, reg) = (GPIO_AFR(gpio, reg) & ~(0xFu << shift)) | (af << shift);
        GPIO_OSPEEDR(gpio) |= 2u << (2 * pin);   /* fast */
    }
}

static void pull_up(uint32_t gpio, unsigned pin)
{
    GPIO_PUPDR(gpio) = (GPIO_PUPDR(gpio) & ~(3u << (2 * pin))) | (1u << (2 * pin));
}

static void pin_write(uint32_t gpio, unsigned pin, bool high)
{
    GPIO_BSRR(gpio) = high ? 1u << pin : 1u << (pin + 16);
}

static void clocks_init(void)
{
    RCC_APB1ENR |= 1u << 28;                        /* PWR */
    PWR_CR |= 1u << 14;                             /* voltage scale 1, for 168 MHz */
    RCC_CR |= 1u << 16;                             /* HSEON */
    while (!(RCC_CR & (1u << 17))) {}               /* HSERDY */
    /* PLL: 8 MHz / M 8 * N 336 / P 2 = 168 MHz, / Q 7 = 48 MHz; source HSE */
    RCC_PLLCFGR = 8u | (336u << 6) | (0u << 16) | (1u << 22) | (7u << 24);
    RCC_CR |= 1u << 24;                             /* PLLON */
    while (!(RCC_CR & (1u << 25))) {}               /* PLLRDY */
    FLASH_ACR = 5u | (1u << 8) | (1u << 9) | (1u << 10);   /* 5 wait states, caches */
    RCC_CFGR = (5u << 10) | (4u << 13) | 2u;        /* APB1 /4, APB2 /2, SYSCLK = PLL */
    while (((RCC_CFGR >> 2) & 3u) != 2u) {}
}

static void gpio_init(void)
{
    RCC_AHB1ENR |= (1u << 0) | (1u << 1) | (1u << 2) | (1u << 22);   /* GPIOA-C, DMA2 */
    for (unsigned pin = 0; pin < 3; pin++) {        /* PC0-2: directions, enable; low */
        pin_write(GPIOC, pin, false);
        pin_mode(GPIOC, pin, MODE_OUTPUT, 0);
    }
    for (unsigned pin = 0; pin < 3; pin++) {        /* PB0-2: switches, e-stop */
        pin_mode(GPIOB, pin, MODE_INPUT, 0);
        pull_up(GPIOB, pin);
    }
}

static void pwm_init(void)
{
    RCC_APB2ENR |= 1u << 0;                         /* TIM1 */
    pin_mode(GPIOA, 8, MODE_AF, 1);
    pin_mode(GPIOA, 9, MODE_AF, 1);
    TIM_ARR(TIM1) = PWM_TOP;
    TIM_CCR(TIM1, 0) = TIM_CCR(TIM1, 1) = 0;
    /* CH1, CH2: PWM mode 1 with preload */
    TIM_CCMR1(TIM1) = (6u << 4) | (1u << 3) | (6u << 12) | (1u << 11);
    TIM_CCER(TIM1) = (1u << 0) | (1u << 4);         /* CC1E, CC2E */
    TIM_BDTR(TIM1) = 1u << 15;                      /* MOE: outputs on */
    TIM_EGR(TIM1) = 1u;                             /* load the preloads */
    TIM_CR1(TIM1) = (1u << 7) | 1u;                 /* ARPE, CEN */
}

static void encoder_init(uint32_t tim)
{
    TIM_ARR(tim) = 0xFFFFFFFFu;
    /* CC1S = CC2S = 01 (TI1, TI2), input filter 4 samples */
    TIM_CCMR1(tim) = (1u << 0) | (2u << 4) | (1u << 8) | (2u << 12);
    TIM_SMCR(tim) = 3u;                             /* encoder mode 3: both edges */
    TIM_CNT(tim) = 0;
    TIM_CR1(tim) = 1u;
}

static void encoders_init(void)
{
    RCC_APB1ENR |= (1u << 0) | (1u << 3);           /* TIM2, TIM5 */
    pin_mode(GPIOA, 15, MODE_AF, 1);
    pin_mode(GPIOB, 3, MODE_AF, 1);
    pin_mode(GPIOA, 0, MODE_AF, 2);
    pin_mode(GPIOA, 1, MODE_AF, 2);
    encoder_init(TIM2);
    encoder_init(TIM5);
}

static void adc_init(void)
{
    RCC_APB2ENR |= 1u << 8;                         /* ADC1 */
    pin_mode(GPIOC, 4, MODE_ANALOG, 0);
    pin_mode(GPIOC, 5, MODE_ANALOG, 0);
    ADC_CCR = 1u << 16;                             /* ADCCLK = APB2 / 4 = 21 MHz */
    ADC_SMPR1 = (3u << 12) | (3u << 15);            /* IN14, IN15: 56 cycles */
    ADC_SQR1 = 1u << 20;                            /* two conversions */
    ADC_SQR3 = 14u | (15u << 5);                    /* IN14, then IN15 */
    ADC_CR1 = 1u << 8;                              /* SCAN */
    DMA2_S0PAR = ADC_DR_ADDRESS;
    DMA2_S0M0AR = (uint32_t)adc_raw;
    DMA2_S0NDTR = HAL_AXES;
    /* channel 0 (ADC1), 16-bit to 16-bit, memory increment, circular, peripheral to memory */
    DMA2_S0CR = (1u << 13) | (1u << 11) | (1u << 10) | (1u << 8) | 1u;
    ADC_CR2 = (1u << 9) | (1u << 8) | (1u << 1) | 1u;   /* DDS, DMA, CONT, ADON */
    ADC_CR2 |= 1u << 30;                            /* SWSTART */
}

static void usart_init(void)
{
    RCC_APB2ENR |= 1u << 4;                         /* USART1 */
    pin_mode(GPIOB, 6, MODE_AF, 7);
    pin_mode(GPIOB, 7, MODE_AF, 7);
    USART_BRR = (APB2_HZ + BAUD / 2u) / BAUD;
    USART_CR1 = (1u << 13) | (1u << 5) | (1u << 3) | (1u << 2);   /* UE, RXNEIE, TE, RE */
    nvic_enable(USART1_IRQ);
}

static void iwdg_init(void)
{
    IWDG_KR = 0x5555u;                              /* unlock PR and RLR */
    IWDG_PR = 0;                                    /* LSI (32 kHz) / 4 */
    IWDG_RLR = 2000u;                               /* 2000 / 8 kHz = 250 ms */
    IWDG_KR = 0xCCCCu;                              /* start */
}

void hal_init(void)
{
    clocks_init();
    gpio_init();                                    /* drives off first */
    pwm_init();
    encoders_init();
    adc_init();
    cm_time_init(CPU_HZ);
    board.device_id = UID(0) ^ UID(1) ^ UID(2);
    usart_init();
    iwdg_init();
}

const HalBoard *hal_board(void) { return &board; }

void port_irq_handler(void)
{
    unsigned irq = (SCB_ICSR & 0x1FFu) - 16u;
    if (irq != USART1_IRQ) {
        Default_Handler();
        return;
    }
    while (USART_SR & (1u << 5)) fw_rx_isr((uint8_t)USART_DR);   /* RXNE; DR read clears */
}

void hal_uart_write(const uint8_t *data, uint32_t n)
{
    for (uint32_t i = 0; i < n; i++) {
        while (!(USART_SR & (1u << 7))) {}          /* TXE */
        USART_DR = data[i];
    }
}

void hal_watchdog_kick(void) { IWDG_KR = 0xAAAAu; }   /* replaces the weak no-op */

void hal_drive_set(unsigned axis, float volts)
{
    float limit = board.drive_limit[axis];
    float magnitude = volts < 0.0f ? -volts : volts;
    if (magnitude > limit) magnitude = limit;
    pin_write(GPIOC, axis, volts < 0.0f);           /* direction */
    TIM_CCR(TIM1, pwm_timer_channel[axis]) = (uint32_t)(magnitude / limit * (float)PWM_TOP);
}

void hal_drive_enable(bool on) { pin_write(GPIOC, 2, on); }

int32_t hal_encoder_counts(unsigned axis)
{
    int32_t counted = (int32_t)TIM_CNT(axis == 0 ? TIM2 : TIM5);
    return encoder_at_power_up[axis] + counted;
}

int16_t hal_current_counts(unsigned axis)
{
    int32_t counts = (int32_t)adc_raw[axis] - ADC_ZERO;
    int32_t full = board.current_max_counts;
    return (int16_t)(counts > full ? full : counts < -full ? -full : counts);
}

bool hal_limit_switch(unsigned axis) { return (GPIO_IDR(GPIOB) >> axis) & 1u; }

bool hal_estop_pressed(void) { return (GPIO_IDR(GPIOB) >> 2) & 1u; }

