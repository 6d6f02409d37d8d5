/*
 * smactl tendon driver firmware: Arduino Uno (ATmega328P, 16 MHz), bare avr-libc.
 *
 * Hardware use (why: see firmware/README.md):
 *   PWM    OC1A = PB1 = Arduino pin 9, Timer1 fast PWM 10-bit (mode 7, TOP 0x3FF), no prescaler:
 *          16 MHz / 1024 = 15.625 kHz, 1024 steps.  Duty 0: OC1A disconnected, PB1 driven low.
 *   clock  Timer0 CTC, /64, OCR0A 249: a 1 kHz tick -> millis.
 *   UART0  115200 8N1 (U2X, UBRR 16) or BAUD=250000 (exact), 64-byte RX and TX rings, interrupts.
 *   WDT    250 ms, reset only in loop(); MCUSR saved and the WDT disabled in .init3.
 *
 * The protocol itself (framing, CRC, commands, command watchdog) is proto.c, shared with the
 * host tests.  This file only moves bytes and applies the duty.
 */
#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/sleep.h>
#include <avr/wdt.h>
#include <util/atomic.h>

#include "proto.h"

#ifndef F_CPU
#error "F_CPU must be defined (16000000UL on the Uno)"
#endif
#ifndef BAUD
#define BAUD 115200UL
#endif

#define PWM_TOP 0x3FFu
#define PWM_PIN_BIT PB1 /* OC1A, Arduino pin 9 */
#define RING_SIZE 64u   /* power of two */
#define RING_MASK (RING_SIZE - 1u)

/* ---- reset cause: read before the C runtime, WDT off so a watchdog reset cannot loop ------ */

/* A bootloader may clear MCUSR before starting us: the Uno's stock Optiboot 4.4 does, and
 * passes nothing, so reset_cause reads 0 there.  Optiboot >= 5 passes MCUSR in r2: build with
 * RESET_CAUSE_R2=1 to use it when MCUSR is 0 (never set it without such a bootloader: r2 is
 * undefined after a reset).  Without a bootloader (ISP, simavr) MCUSR is exact. */
#ifndef RESET_CAUSE_R2
#define RESET_CAUSE_R2 0
#endif

uint8_t mcusr_at_boot __attribute__((section(".noinit")));

void save_reset_cause(void) __attribute__((naked, used, section(".init3")));
void save_reset_cause(void)
{
    uint8_t cause = MCUSR;
#if RESET_CAUSE_R2
    if (cause == 0) {
        __asm__ __volatile__("mov %0, r2" : "=r"(cause));
    }
#endif
    mcusr_at_boot = cause;
    MCUSR = 0;
    wdt_disable();
}

/* ---- millisecond clock -------------------------------------------------------------------- */

static volatile uint32_t g_ms;

ISR(TIMER0_COMPA_vect)
{
    g_ms++;
}

static uint32_t millis(void)
{
    uint32_t t;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE)
    {
        t = g_ms;
    }
    return t;
}

/* ---- UART rings --------------------------------------------------------------------------- */

static volatile uint8_t rx_buf[RING_SIZE];
static volatile uint8_t rx_head, rx_tail; /* ISR writes head, loop reads tail */
static volatile uint8_t tx_buf[RING_SIZE];
static volatile uint8_t tx_head, tx_tail; /* loop writes head, ISR reads tail */

ISR(USART_RX_vect)
{
    uint8_t b = UDR0;
    uint8_t next = (uint8_t)((rx_head + 1u) & RING_MASK);
    if (next != rx_tail) { /* full: drop the byte; the CRC rejects the frame it belonged to */
        rx_buf[rx_head] = b;
        rx_head = next;
    }
}

ISR(USART_UDRE_vect)
{
    if (tx_tail == tx_head) {
        UCSR0B &= (uint8_t)~_BV(UDRIE0);
        return;
    }
    UDR0 = tx_buf[tx_tail];
    tx_tail = (uint8_t)((tx_tail + 1u) & RING_MASK);
}

static int rx_pop(void)
{
    if (rx_tail == rx_head) {
        return -1;
    }
    uint8_t b = rx_buf[rx_tail];
    rx_tail = (uint8_t)((rx_tail + 1u) & RING_MASK);
    return b;
}

/* Queues a whole reply, or drops it if the ring lacks room: never waits. */
static void tx_write(const uint8_t *b, uint8_t n)
{
    uint8_t used = (uint8_t)((tx_head - tx_tail) & RING_MASK);
    if ((uint8_t)(RING_SIZE - 1u - used) < n) {
        return;
    }
    for (uint8_t i = 0; i < n; i++) {
        tx_buf[tx_head] = b[i];
        tx_head = (uint8_t)((tx_head + 1u) & RING_MASK);
    }
    UCSR0B |= _BV(UDRIE0);
}

static void uart_init(void)
{
    UCSR0A = _BV(U2X0);
    UBRR0 = (uint16_t)((F_CPU + 4UL * BAUD) / (8UL * BAUD) - 1UL);
    UCSR0C = _BV(UCSZ01) | _BV(UCSZ00); /* 8N1 */
    UCSR0B = _BV(RXEN0) | _BV(TXEN0) | _BV(RXCIE0);
}

/* ---- PWM ---------------------------------------------------------------------------------- */

static uint16_t g_applied;

static void pwm_off(void)
{
    TCCR1A &= (uint8_t)~(_BV(COM1A1) | _BV(COM1A0)); /* OC1A disconnected */
    PORTB &= (uint8_t)~_BV(PWM_PIN_BIT);              /* ... and the pin driven low */
    OCR1A = 0;
}

static void pwm_init(void)
{
    PORTB &= (uint8_t)~_BV(PWM_PIN_BIT);
    DDRB |= _BV(PWM_PIN_BIT);
    TCCR1A = _BV(WGM11) | _BV(WGM10); /* mode 7: fast PWM, 10-bit, TOP 0x3FF */
    TCCR1B = _BV(WGM12) | _BV(CS10);  /* clk/1 */
    pwm_off();
    g_applied = 0;
}

static void pwm_apply(uint16_t duty)
{
    if (duty == g_applied) {
        return;
    }
    if (duty == 0) {
        pwm_off();
    } else {
        OCR1A = proto_duty_to_ocr(duty, PWM_TOP); /* double-buffered: next period */
        TCCR1A |= _BV(COM1A1);                    /* non-inverting */
    }
    g_applied = duty;
}

/* ---- protocol glue ------------------------------------------------------------------------ */

static proto_parser_t g_parser;
static proto_dev_t g_dev;
static uint32_t g_now;

static void sync_output(void)
{
    pwm_apply(g_dev.armed ? g_dev.duty : 0u); /* disarmed is always off */
}

static void on_frame(void *ctx, const proto_frame_t *f)
{
    (void)ctx;
    uint8_t reply[PROTO_MAX_FRAME];
    uint8_t effects;
    size_t n = proto_handle(&g_dev, &g_parser, f, g_now, reply, &effects);
    sync_output(); /* the reply reports the output as applied */
    if (n > 0) {
        tx_write(reply, (uint8_t)n);
    }
#if TEST_HANG
    if (effects & PROTO_EFFECT_HANG) {
        for (;;) {
            /* hung on purpose: only the hardware watchdog gets us out */
        }
    }
#else
    (void)effects;
#endif
}

static void setup(void)
{
    pwm_init(); /* output off before anything else */
    TCCR0A = _BV(WGM01);             /* CTC */
    TCCR0B = _BV(CS01) | _BV(CS00);  /* clk/64 */
    OCR0A = (uint8_t)(F_CPU / 64UL / 1000UL - 1UL);
    TIMSK0 = _BV(OCIE0A);
    uart_init();
    proto_parser_init(&g_parser);
    proto_dev_init(&g_dev, (uint8_t)(mcusr_at_boot & 0x0Fu), 0);
    set_sleep_mode(SLEEP_MODE_IDLE);
    sei();
    wdt_enable(WDTO_250MS);
}

static void loop(void)
{
    wdt_reset();
    g_now = millis();
    int c;
    while ((c = rx_pop()) >= 0) {
        proto_parser_feed(&g_parser, (uint8_t)c, g_now, on_frame, NULL);
    }
    proto_parser_tick(&g_parser, g_now);
    proto_dev_tick(&g_dev, g_now);
    sync_output();
    /* Idle until the next interrupt (the 1 kHz tick at the latest); race-free with RX. */
    cli();
    if (rx_tail == rx_head) {
        sleep_enable();
        sei();
        sleep_cpu();
        sleep_disable();
    }
    sei();
}

int main(void)
{
    setup();
    for (;;) {
        loop();
    }
}
