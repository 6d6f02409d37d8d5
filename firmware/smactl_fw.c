/*
 * smactl tendon driver firmware: Arduino Uno (ATmega328P, 16 MHz), bare avr-libc.
 *
 * Hardware use (why: see firmware/README.md):
 *   PWM    channel A: OC1A = PB1 = Arduino pin 9; channel B (v4): OC1B = PB2 = Arduino pin 10.
 *          Timer1 fast PWM 10-bit (mode 7, TOP 0x3FF), no prescaler: 16 MHz / 1024 = 15.625 kHz,
 *          1024 steps, both channels on the one timer.  Duty 0 on a channel: its compare output
 *          disconnected and its pin driven low.
 *   clock  Timer0 CTC, /64, OCR0A 249: a 1 kHz tick -> millis.
 *   UART0  250000 8N1 (U2X, UBRR 7: exact at 16 MHz) or BAUD=115200 (UBRR 16, +2.1 %, outside
 *          the datasheet's +-1.5 %), 64-byte RX and TX rings, interrupts.  FE0/DOR0 and a full
 *          RX ring count in rx_errors; a reply the full TX ring cannot take counts in tx_dropped.
 *   WDT    250 ms, reset in loop() only when the 1 kHz tick has advanced (a dead clock ISR
 *          resets the MCU); MCUSR saved and the WDT disabled in .init3.
 *   pins   PB1 and PB2 driven low in .init1, the first code after the reset vector (before the
 *          stack and the C runtime): they float only from reset to there (and through a
 *          bootloader).
 *   EEPROM bytes 0-3: the board id (little-endian), made at the first boot (proto_board_id);
 *          bytes 4-5: the boot epoch, +1 at every boot (the session numbers' high half).
 *
 * The protocol itself (framing, CRC, commands, command watchdog) is proto.c, shared with the
 * host tests.  This file only moves bytes and applies the duty.
 */
#include <avr/eeprom.h>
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
#define BAUD 250000UL
#endif

#define PWM_TOP 0x3FFu
#define PWM_PIN_BIT PB1   /* channel A: OC1A, Arduino pin 9 */
#define PWM_PIN_B_BIT PB2 /* channel B: OC1B, Arduino pin 10 (v4) */
#define RING_SIZE 64u   /* power of two */
#define RING_MASK (RING_SIZE - 1u)
#define EPOCH_EEPROM ((uint16_t *)4) /* EEPROM bytes 4-5: the boot epoch */

/* ---- the output pin: low at the earliest point this program controls ---------------------- */

/* .init1 runs right after the reset vector's jump, before .init2 sets up the stack and r1:
 * single-instruction I/O writes that need neither.  PORTB is 0 after reset; cbi keeps it so.
 * Channel A's pin first (as in v3), then channel B's. */
void pin_low_at_reset(void) __attribute__((naked, used, section(".init1")));
void pin_low_at_reset(void)
{
    __asm__ __volatile__("cbi %0, %1\n\t"
                         "sbi %2, %1\n\t"
                         "cbi %0, %3\n\t"
                         "sbi %2, %3" ::"I"(_SFR_IO_ADDR(PORTB)),
                         "I"(PB1), "I"(_SFR_IO_ADDR(DDRB)), "I"(PB2));
}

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
static volatile uint16_t rx_stamp[RING_SIZE]; /* low 16 bits of the ms each byte arrived in */
static volatile uint8_t rx_head, rx_tail; /* ISR writes head, loop reads tail */
static volatile uint8_t tx_buf[RING_SIZE];
static volatile uint8_t tx_head, tx_tail; /* loop writes head, ISR reads tail */
static volatile uint16_t rx_errors;       /* ISR only; read by the loop with interrupts off */

/* The millisecond now, from inside an ISR (interrupts are off there): a Timer0 compare that
 * is pending but not yet serviced has already started the next millisecond. */
static uint16_t ms_in_isr(void)
{
    uint16_t t = (uint16_t)g_ms;
    if (TIFR0 & _BV(OCF0A)) {
        t++;
    }
    return t;
}

ISR(USART_RX_vect)
{
    uint8_t status = UCSR0A; /* FE0 and DOR0 belong to the byte in UDR0: read them first */
    uint8_t b = UDR0;
    if (status & (_BV(FE0) | _BV(DOR0))) {
        rx_errors++; /* the byte is kept: the CRC rejects the frame it belongs to */
    }
    uint8_t next = (uint8_t)((rx_head + 1u) & RING_MASK);
    if (next != rx_tail) {
        rx_buf[rx_head] = b;
        rx_stamp[rx_head] = ms_in_isr(); /* stamped at its arrival, not when the loop gets it */
        rx_head = next;
    } else {
        rx_errors++; /* ring full: the byte is lost, an overrun like DOR0 */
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

/* The oldest byte in the RX ring and the ms it arrived in (its 16-bit stamp widened against
 * `now_ms`, signed: the stamp may be one ms ahead when the byte came in while a clock tick was
 * pending; a byte never waits 32 s), or -1 if the ring is empty. */
static int rx_pop(uint32_t now_ms, uint32_t *at_ms)
{
    if (rx_tail == rx_head) {
        return -1;
    }
    uint8_t b = rx_buf[rx_tail];
    uint16_t stamp = rx_stamp[rx_tail];
    rx_tail = (uint8_t)((rx_tail + 1u) & RING_MASK);
    *at_ms = now_ms + (uint32_t)(int32_t)(int16_t)(uint16_t)(stamp - (uint16_t)now_ms);
    return b;
}

/* Queues a whole reply, or drops it (and counts it) if the ring lacks room: never waits. */
static uint8_t tx_write(const uint8_t *b, uint8_t n)
{
    uint8_t used = (uint8_t)((tx_head - tx_tail) & RING_MASK);
    if ((uint8_t)(RING_SIZE - 1u - used) < n) {
        return 0;
    }
    for (uint8_t i = 0; i < n; i++) {
        tx_buf[tx_head] = b[i];
        tx_head = (uint8_t)((tx_head + 1u) & RING_MASK);
    }
    UCSR0B |= _BV(UDRIE0);
    return 1;
}

static void uart_init(void)
{
    UCSR0A = _BV(U2X0);
    UBRR0 = (uint16_t)((F_CPU + 4UL * BAUD) / (8UL * BAUD) - 1UL);
    UCSR0C = _BV(UCSZ01) | _BV(UCSZ00); /* 8N1 */
    UCSR0B = _BV(RXEN0) | _BV(TXEN0) | _BV(RXCIE0);
}

/* ---- PWM ---------------------------------------------------------------------------------- */

static uint16_t g_applied;   /* channel A: PWM high ticks of 1024 now on pin 9 */
static uint16_t g_applied_b; /* channel B: on pin 10 */

static void pwm_off(void)
{
    TCCR1A &= (uint8_t)~(_BV(COM1A1) | _BV(COM1A0)); /* OC1A disconnected */
    PORTB &= (uint8_t)~_BV(PWM_PIN_BIT);              /* ... and the pin driven low */
    OCR1A = 0;
}

static void pwm_off_b(void)
{
    TCCR1A &= (uint8_t)~(_BV(COM1B1) | _BV(COM1B0)); /* OC1B disconnected */
    PORTB &= (uint8_t)~_BV(PWM_PIN_B_BIT);            /* ... and the pin driven low */
    OCR1B = 0;
}

static void pwm_init(void)
{
    PORTB &= (uint8_t)~(_BV(PWM_PIN_BIT) | _BV(PWM_PIN_B_BIT)); /* already so since .init1 */
    DDRB |= _BV(PWM_PIN_BIT) | _BV(PWM_PIN_B_BIT);
    TCCR1A = _BV(WGM11) | _BV(WGM10); /* mode 7: fast PWM, 10-bit, TOP 0x3FF */
    TCCR1B = _BV(WGM12) | _BV(CS10);  /* clk/1 */
    pwm_off();
    pwm_off_b();
    g_applied = 0;
    g_applied_b = 0;
}

static void pwm_apply(uint16_t ticks, uint16_t ticks_b)
{
    if (ticks != g_applied) {
        if (ticks == 0) {
            pwm_off();
        } else {
            OCR1A = (uint16_t)(ticks - 1u); /* high for OCR1A + 1 of 1024; double-buffered */
            TCCR1A |= _BV(COM1A1);          /* non-inverting */
        }
        g_applied = ticks;
    }
    if (ticks_b != g_applied_b) {
        if (ticks_b == 0) {
            pwm_off_b();
        } else {
            OCR1B = (uint16_t)(ticks_b - 1u); /* OCR1B is double-buffered like OCR1A */
            TCCR1A |= _BV(COM1B1);
        }
        g_applied_b = ticks_b;
    }
}

/* ---- protocol glue ------------------------------------------------------------------------ */

static proto_parser_t g_parser;
static proto_dev_t g_dev;
static uint32_t g_now;

static void sync_output(void)
{
    /* disarmed is always off, on both channels */
    pwm_apply(g_dev.armed ? g_dev.pwm_ticks : 0u, g_dev.armed ? g_dev.pwm_ticks_b : 0u);
}

static void on_frame(void *ctx, const proto_frame_t *f)
{
    (void)ctx;
    uint8_t reply[PROTO_MAX_FRAME];
    uint8_t effects;
    size_t n = proto_handle(&g_dev, &g_parser, f, g_now, reply, &effects);
    sync_output(); /* the reply reports the output as applied */
    if (effects & PROTO_EFFECT_SAVE_EPOCH) {
        /* Once per 65535 sessions, disarmed (a HELLO): ~7 ms, before the IDENT that announces
         * the first session of the new epoch leaves, so a power loss cannot bring it back. */
        eeprom_update_word(EPOCH_EEPROM, g_dev.epoch);
    }
    if (n > 0 && !tx_write(reply, (uint8_t)n)) {
        g_dev.tx_dropped++; /* reported in STATUS (wraps) */
    }
#if TEST_HANG
    if (effects & PROTO_EFFECT_HANG) {
        for (;;) {
            /* hung on purpose: only the hardware watchdog gets us out */
        }
    }
#endif
}

/* ---- board identity ------------------------------------------------------------------------ */

/* Never zeroed by the C runtime: at power-up SRAM holds a board-specific pattern. */
static uint8_t g_entropy_pool[32] __attribute__((section(".noinit")));

/* Weak entropy, enough to tell boards apart (the id is an identity, not a secret): the
 * power-up SRAM pattern, the LSBs of 16 ADC reads of the internal temperature sensor and the
 * free-running Timer0 count.  Used only when EEPROM holds no id yet. */
static uint32_t gather_entropy(void)
{
    uint32_t e = 0;
    for (uint8_t i = 0; i < sizeof g_entropy_pool; i++) {
        e = (e << 5) ^ (e >> 27) ^ g_entropy_pool[i];
    }
    ADMUX = _BV(REFS1) | _BV(REFS0) | 0x08u; /* 1.1 V reference, temperature sensor */
    ADCSRA = _BV(ADEN) | _BV(ADPS2) | _BV(ADPS1) | _BV(ADPS0);
    for (uint8_t i = 0; i < 16; i++) {
        ADCSRA |= _BV(ADSC);
        /* ~104 us per conversion at clk/128; bounded so a missing ADC (simavr models no
         * temperature channel) cannot hang the boot, which runs before the watchdog. */
        for (uint16_t k = 0; k < 4000u && (ADCSRA & _BV(ADSC)); k++) {
        }
        e = (e << 3) ^ (e >> 29) ^ ADCW ^ TCNT0;
    }
    ADCSRA = 0; /* ADC off again */
    return e;
}

static uint32_t board_id(void)
{
    uint32_t stored = eeprom_read_dword((const uint32_t *)0);
    uint32_t id = proto_board_id(stored, stored == 0u || stored == 0xFFFFFFFFu ? gather_entropy()
                                                                              : 0u);
    if (id != stored) {
        eeprom_write_dword((uint32_t *)0, id); /* ~14 ms, once per board, before the WDT */
    }
    return id;
}

/* The boot epoch: the stored one + 1, stored again at once (before any HELLO can use it). */
static uint16_t boot_epoch(void)
{
    uint16_t epoch = proto_next_epoch(eeprom_read_word(EPOCH_EEPROM));
    eeprom_update_word(EPOCH_EEPROM, epoch);
    return epoch;
}

static void setup(void)
{
    pwm_init(); /* both outputs off before anything else */
    TCCR0A = _BV(WGM01);             /* CTC */
    TCCR0B = _BV(CS01) | _BV(CS00);  /* clk/64 */
    OCR0A = (uint8_t)(F_CPU / 64UL / 1000UL - 1UL);
    TIMSK0 = _BV(OCIE0A);
    uart_init();
    proto_parser_init(&g_parser);
    uint32_t id = board_id();
    proto_dev_init(&g_dev, (uint8_t)(mcusr_at_boot & 0x0Fu), id, boot_epoch(), 0);
    set_sleep_mode(SLEEP_MODE_IDLE);
    sei();
    wdt_enable(WDTO_250MS);
}

/* The periodic duties, run between any two bytes (never only once the RX ring is empty, so a
 * byte stream at any rate cannot starve them): the hardware watchdog, fed only while the 1 ms
 * clock runs; the command watchdog on the real clock; the output. */
static uint32_t g_latest_byte_ms; /* the stamp of the last byte fed */

static uint32_t service(void)
{
    static uint32_t wdt_fed_ms;
    uint32_t now = millis();
    if ((int32_t)(g_latest_byte_ms - now) > 0) {
        now = g_latest_byte_ms; /* that byte came in as a tick fell due: the clock never goes back */
    }
    if (now != wdt_fed_ms) { /* only while the 1 kHz clock runs: a dead tick ISR resets us */
        wdt_reset();
        wdt_fed_ms = now;
    }
    proto_dev_tick(&g_dev, now);
    sync_output();
    return now;
}

static void loop(void)
{
    uint32_t now = service();
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE)
    {
        g_dev.rx_errors = rx_errors;
    }
    /* One byte at a time, each with the ms it arrived in (the parser's inter-byte timeout and
     * the frame's handling use that, however late the loop gets to it), the duties between. */
    int c;
    uint32_t at;
    while ((c = rx_pop(now, &at)) >= 0) {
        g_now = at;
        g_latest_byte_ms = at;
        proto_parser_feed(&g_parser, (uint8_t)c, at, on_frame, NULL);
        now = service();
    }
    /* The ring is empty: a half frame is judged on the real clock. */
    g_now = now;
    proto_parser_tick(&g_parser, now, on_frame, NULL);
    proto_dev_tick(&g_dev, now);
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
