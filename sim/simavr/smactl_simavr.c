/*
 * smactl-simavr: runs the real smactl firmware ELF in simavr (Debian libsimavr 1.6), paced to
 * wall-clock time, with UART0 on a pty and the applied PWM duty on stdout.
 *
 * Usage:  smactl-simavr [--board-id ID] ELF LINK_PATH
 *         smactl-simavr --script [--board-id ID] ELF      (lock-step, for the differential test)
 *
 *   Loads ELF for an atmega328p at 16 MHz, connects UART0 to a pty (simavr's uart_pty part) and
 *   makes LINK_PATH a symlink to the pty slave (replacing whatever file is there; simavr's own
 *   /tmp/simavr-uart0 link is removed if it points to our pty).  Open LINK_PATH with pyserial.
 *   --board-id ID (u32, decimal or 0x hex): EEPROM bytes 0-3 hold ID (little-endian) at power-up,
 *   so the firmware reports it in IDENT; without it the EEPROM is erased (0xFF) and the firmware
 *   makes its id at first boot (the same in every run: simavr's SRAM and ADC are deterministic).
 *   Two instances with different ids stand in for two boards.
 *
 * stdout, line-buffered, one event a line:
 *   ready pty=<slave path> link=<LINK_PATH>     once, when the link exists and the MCU runs
 *   pwm t_us=<µs> duty=<0..10000> drive=<d>      once right after ready (t_us=0), then every
 *                                                time the applied duty on OC1A (Uno pin 9) or the
 *                                                pin's drive changes.  drive: float (PB1 an input:
 *                                                only the gate pull-down holds the MOSFET off; duty
 *                                                then reads 0), low, high, pwm
 *   pwm_b t_us=<µs> duty=<0..10000> drive=<d>    the same for channel B (protocol v4): OC1B,
 *                                                Uno pin 10, PB2
 *   driven t_us=<µs> cycles=<n> level=<low|high> after power-up and after every reset: the
 *                                                instruction cycles until PB1 became an output,
 *                                                and its level then (checked every instruction)
 *   driven_b t_us=<µs> cycles=<n> level=<..>     the same for PB2 (channel B)
 *   reset t_us=<µs>                              the MCU reset (watchdog); it reboots at once
 * t_us is simulated time since start (it keeps counting across resets).  duty is in 0.01 %
 * units, computed from Timer1's registers: 0 when OC1A is disconnected and the pin low, or the
 * pin is an input; (OCR1A+1)/(TOP+1) in fast PWM (non-inverting); OCR1A/TOP in phase-correct
 * modes; the pin level (0 or 10000) otherwise.  The registers are sampled every 250 µs of
 * simulated time, so a change is reported at most 250 µs late.
 *
 * --script: no pty and no pacing.  stdin has one step a line, `T_NS HEX END_NS` (HEX "-": no
 *   bytes; times in ns from the moment the firmware starts Timer0, its millisecond clock); the
 *   harness injects byte i into UART0 at exactly T_NS + i * (byte time) of simulated time (UART0
 *   then receives it one byte time later, as over a wire), runs to END_NS, and prints the bytes
 *   the firmware wrote to UDR0 meanwhile as one HEX line ("-": none).  Runs flat out: the same
 *   script gives the same output on any machine, however loaded.
 * SMACTL_SIMAVR_STOP_TIMER0_MS=<ms> (test hook): at that simulated time the harness clears
 *   TIMSK0, as if the firmware's clock interrupt had died; the firmware must then stop feeding
 *   its hardware watchdog and be reset by it.
 *
 * SIGTERM / SIGINT: removes LINK_PATH and exits with status 0 via _exit() (uart_pty_stop() can
 * hang in simavr 1.6).  Errors (missing ELF, bad link path, simavr failure): message on
 * stderr, exit status 2.  simavr's own log messages go to stderr.
 *
 * Environment: SMACTL_SIMAVR_PINSTATS=1 also prints, every 100 ms of simulated time,
 *   pin t_us=<µs> high_ppm=<high time of PB1 in parts per million> edges=<n>
 * measured from PB1's pin-change IRQs: a check that simavr's pin follows the PWM mode.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <limits.h>
#include <signal.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

#include "avr_eeprom.h"
#include "avr_ioport.h"
#include "avr_uart.h"
#include "sim_avr.h"
#include "sim_elf.h"
#include "sim_irq.h"
#include "uart_pty.h"

#define MCU_NAME "atmega328p"
#define MCU_HZ 16000000ull
#define SLICE_CYCLES (MCU_HZ / 4000u) /* 250 µs */
#define PINSTATS_CYCLES (MCU_HZ / 10u) /* 100 ms */

/* ATmega328P data-space addresses (datasheet register summary). */
#define A_DDRB 0x24
#define A_PORTB 0x25
#define A_ICR1L 0x86
#define A_ICR1H 0x87
#define A_OCR1AL 0x88
#define A_OCR1AH 0x89
#define A_OCR1BL 0x8A
#define A_OCR1BH 0x8B
#define A_TCCR1A 0x80
#define A_TCCR1B 0x81
#define PB_PWM 1   /* PB1 = OC1A = Arduino pin 9: channel A */
#define PB_PWM_B 2 /* PB2 = OC1B = Arduino pin 10: channel B (protocol v4) */

static volatile sig_atomic_t g_stop;
static const char *const DRIVE_NAMES[] = {"float", "low", "high", "pwm"};
enum { DRIVE_FLOAT, DRIVE_LOW, DRIVE_HIGH, DRIVE_PWM };
static const char *g_link;
static avr_t *g_avr;
static void (*g_mcu_reset)(avr_t *avr);
static int g_resets;

/* pin statistics (SMACTL_SIMAVR_PINSTATS) */
static int g_pin_level;
static uint64_t g_pin_since, g_pin_high, g_pin_edges;
static uint64_t g_base_cycles; /* cycles before the last avr->cycle restart */

static void fail(const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    fputs("smactl-simavr: ", stderr);
    vfprintf(stderr, fmt, ap);
    fputc('\n', stderr);
    va_end(ap);
    _exit(2);
}

static void on_signal(int sig)
{
    (void)sig;
    g_stop = 1;
}

static void log_to_stderr(avr_t *avr, const int level, const char *fmt, va_list ap)
{
    if (avr == NULL || level <= avr->log) {
        vfprintf(stderr, fmt, ap);
    }
}

static void no_sleep(avr_t *avr, avr_cycle_count_t how_long)
{
    (void)avr; /* pacing is done by the main loop for running and sleeping alike */
    (void)how_long;
}

static void on_reset(avr_t *avr)
{
    g_resets++;
    if (g_mcu_reset != NULL) {
        g_mcu_reset(avr);
    }
}

static uint64_t now_cycles(void)
{
    return g_base_cycles + g_avr->cycle;
}

static void on_pin(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)param;
    int level = value ? 1 : 0;
    uint64_t c = now_cycles();
    if (level == g_pin_level) {
        return;
    }
    if (g_pin_level) {
        g_pin_high += c - g_pin_since;
    }
    g_pin_edges++;
    g_pin_since = c;
    g_pin_level = level;
}

static uint16_t reg16(uint16_t lo)
{
    return (uint16_t)(g_avr->data[lo] | ((uint16_t)g_avr->data[lo + 1] << 8));
}

/* Duty on OC1A (ch 0) or OC1B (ch 1) in 0.01 % units from the Timer1 and port B registers;
 * *drive gets how the pin is driven (an input floats: the gate pull-down alone holds the MOSFET
 * off). */
static int applied_duty_drive(int ch, int *drive);
static int applied_duty_raw(int ch);

static int channel_pin(int ch)
{
    return ch == 0 ? PB_PWM : PB_PWM_B;
}

static int applied_duty_drive(int ch, int *drive)
{
    int duty = applied_duty_raw(ch);
    const uint8_t *d = g_avr->data;
    if (!((d[A_DDRB] >> channel_pin(ch)) & 1)) {
        *drive = DRIVE_FLOAT;
    } else if (duty == 0) {
        *drive = DRIVE_LOW;
    } else if (duty == 10000) {
        *drive = DRIVE_HIGH;
    } else {
        *drive = DRIVE_PWM;
    }
    return duty;
}

static int applied_duty_raw(int ch)
{
    const uint8_t *d = g_avr->data;
    int pin = channel_pin(ch);
    int is_output = (d[A_DDRB] >> pin) & 1;
    int port_high = (d[A_PORTB] >> pin) & 1;
    if (!is_output) {
        return 0; /* input: reported as drive=float; the gate pull-down holds it off */
    }
    uint8_t a = d[A_TCCR1A], b = d[A_TCCR1B];
    int com = (a >> (ch == 0 ? 6 : 4)) & 3; /* COM1A1:0 or COM1B1:0 */
    int wgm = (a & 3) | ((b >> 1) & 0x0C);
    int clock = b & 7;
    if (com == 0 || clock == 0) {
        return port_high ? 10000 : 0; /* plain port pin (timer stopped: OC1x latch, ~pin) */
    }
    uint32_t ocr = reg16(ch == 0 ? A_OCR1AL : A_OCR1BL);
    uint32_t top;
    int fast;
    switch (wgm) {
    case 5: top = 0xFF, fast = 1; break;
    case 6: top = 0x1FF, fast = 1; break;
    case 7: top = 0x3FF, fast = 1; break;
    case 14: top = reg16(A_ICR1L), fast = 1; break;
    case 1: top = 0xFF, fast = 0; break;
    case 2: top = 0x1FF, fast = 0; break;
    case 3: top = 0x3FF, fast = 0; break;
    case 8:
    case 10: top = reg16(A_ICR1L), fast = 0; break;
    default: return port_high ? 10000 : 0; /* non-PWM modes: toggling, report the pin */
    }
    if (com == 1) {
        return port_high ? 10000 : 0; /* toggle mode: not a PWM on OC1x in these modes */
    }
    uint32_t duty;
    if (top == 0) {
        duty = 0;
    } else if (ocr >= top) {
        duty = 10000;
    } else if (fast) {
        duty = (uint32_t)(((ocr + 1) * 10000u + (top + 1) / 2) / (top + 1));
    } else {
        duty = (uint32_t)((ocr * 10000u + top / 2) / top);
    }
    if (com == 3) {
        duty = 10000u - duty; /* inverting */
    }
    return (int)duty;
}

static uint64_t mono_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000000ull + (uint64_t)ts.tv_nsec;
}

static void make_link(const char *slave, const char *link)
{
    struct stat st;
    if (lstat(link, &st) == 0) {
        if (S_ISDIR(st.st_mode)) {
            fail("%s: is a directory", link);
        }
        if (unlink(link) != 0) {
            fail("%s: cannot replace: %s", link, strerror(errno));
        }
    }
    if (symlink(slave, link) != 0) {
        fail("%s: cannot create symlink: %s", link, strerror(errno));
    }
    char target[PATH_MAX];
    ssize_t n = readlink("/tmp/simavr-uart0", target, sizeof target - 1);
    if (n > 0) {
        target[n] = '\0';
        if (strcmp(target, slave) == 0 && strcmp(link, "/tmp/simavr-uart0") != 0) {
            unlink("/tmp/simavr-uart0");
        }
    }
}

static void quit(void)
{
    char target[PATH_MAX];
    if (g_link != NULL && readlink(g_link, target, sizeof target) > 0) {
        unlink(g_link);
    }
    fflush(stdout);
    _exit(0);
}

/* ---- --script: lock-step byte injection ------------------------------------------------- */

static uint8_t g_tx[1u << 16];
static size_t g_tx_n;
static const uint8_t *g_inject;
static size_t g_inject_n, g_inject_i;
static avr_irq_t *g_uart_in;
static avr_cycle_count_t g_byte_cycles;

static void on_uart_out(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)param;
    if (g_tx_n < sizeof g_tx) {
        g_tx[g_tx_n++] = (uint8_t)value;
    }
}

static avr_cycle_count_t inject_next(avr_t *avr, avr_cycle_count_t when, void *param)
{
    (void)avr;
    (void)param;
    if (g_inject_i >= g_inject_n) {
        return 0;
    }
    avr_raise_irq(g_uart_in, g_inject[g_inject_i++]);
    return g_inject_i < g_inject_n ? when + g_byte_cycles : 0; /* re-armed for the next byte */
}

static avr_cycle_count_t stop_here(avr_t *avr, avr_cycle_count_t when, void *param)
{
    (void)avr;
    (void)when;
    (void)param;
    return 0; /* only makes avr_run() stop at this cycle (a sleeping core jumps to timers) */
}

/* SMACTL_SIMAVR_TRACE=1 in --script mode: on stderr, every change of the applied duty and
 * every reset (`trace t_ns=... duty=...`, `trace t_ns=... reset`), and after each step the
 * cycles the CPU spent awake in it (`trace step=N awake_cycles=... cycles=...`): the cost of
 * handling the step's bytes, ISRs included. */
static int g_trace;
static avr_cycle_count_t g_origin;
static uint64_t g_awake_cycles;
static int g_trace_duty = -1;
static int g_trace_duty_b = -1;
static int g_trace_resets;
static int g_seen_resets;

static unsigned long long cycles_to_ns(avr_cycle_count_t c)
{
    return (unsigned long long)(c * 1000ull / (MCU_HZ / 1000000ull));
}

static void run_until(avr_cycle_count_t cycle)
{
    if (g_avr->cycle < cycle) {
        avr_cycle_timer_register(g_avr, cycle - g_avr->cycle, stop_here, NULL);
    }
    while (g_avr->cycle < cycle) {
        avr_cycle_count_t before = g_avr->cycle;
        int sleeping = g_avr->state == cpu_Sleeping;
        int cpu = avr_run(g_avr);
        if (cpu == cpu_Done || cpu == cpu_Crashed) {
            fail("the MCU stopped (state %d, pc 0x%04x)", cpu, (unsigned)g_avr->pc);
        }
        if (g_resets != g_seen_resets) {
            /* avr_reset() drops the cycle timers: keep injecting (a reset MCU loses bytes as
             * a real one would, the line does not stop) and keep our stop. */
            g_seen_resets = g_resets;
            if (g_inject_i < g_inject_n) {
                avr_cycle_timer_register(g_avr, g_byte_cycles, inject_next, NULL);
            }
            if (g_avr->cycle < cycle) {
                avr_cycle_timer_register(g_avr, cycle - g_avr->cycle, stop_here, NULL);
            }
        }
        if (g_trace) {
            if (!sleeping) {
                g_awake_cycles += g_avr->cycle - before;
            }
            unsigned long long t = cycles_to_ns(g_avr->cycle - g_origin);
            if (g_resets != g_trace_resets) {
                g_trace_resets = g_resets;
                fprintf(stderr, "trace t_ns=%llu reset\n", t);
            }
            int duty = applied_duty_raw(0);
            if (duty != g_trace_duty) {
                g_trace_duty = duty;
                fprintf(stderr, "trace t_ns=%llu duty=%d\n", t, duty);
            }
            int duty_b = applied_duty_raw(1);
            if (duty_b != g_trace_duty_b) {
                g_trace_duty_b = duty_b;
                fprintf(stderr, "trace t_ns=%llu duty_b=%d\n", t, duty_b);
            }
        }
    }
}

static avr_cycle_count_t ns_to_cycles(unsigned long long ns)
{
    return (avr_cycle_count_t)(ns * (MCU_HZ / 1000000ull) / 1000ull);
}

static int run_script(void)
{
    avr_irq_register_notify(avr_io_getirq(g_avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT),
                            on_uart_out, NULL);
    g_uart_in = avr_io_getirq(g_avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
    uint32_t flags = 0;
    avr_ioctl(g_avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
    flags &= ~(uint32_t)AVR_UART_FLAG_STDIO;
    avr_ioctl(g_avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
    /* The origin: Timer0 started (TCCR0B clock select set in setup()). */
    while ((g_avr->data[0x45] & 7) == 0) {
        if (g_avr->cycle > MCU_HZ) {
            fail("the firmware did not start Timer0 within 1 s");
        }
        run_until(g_avr->cycle + 1);
    }
    avr_cycle_count_t origin = g_avr->cycle;
    g_origin = origin;
    g_trace = getenv("SMACTL_SIMAVR_TRACE") != NULL;
    /* One UART byte (10 bits) from the firmware's own UBRR0 and U2X0, once setup() set them. */
    while ((g_avr->data[0xC1] & 0x10) == 0) { /* UCSR0B RXEN0 */
        if (g_avr->cycle > origin + MCU_HZ) {
            fail("the firmware did not enable UART0 within 1 s of Timer0");
        }
        run_until(g_avr->cycle + 1);
    }
    uint32_t ubrr = (uint32_t)(g_avr->data[0xC4] | ((g_avr->data[0xC5] & 0x0F) << 8));
    g_byte_cycles = 10u * ((g_avr->data[0xC0] & 0x02) ? 8u : 16u) * (ubrr + 1u);
    fprintf(stderr, "smactl-simavr: script origin at cycle %llu, %llu cycles per UART byte\n",
            (unsigned long long)origin, (unsigned long long)g_byte_cycles);
    static char line[1 << 14];
    static uint8_t bytes[1 << 13];
    int lineno = 0;
    while (fgets(line, sizeof line, stdin) != NULL) {
        lineno++;
        unsigned long long t_ns, end_ns;
        static char hex[1 << 14];
        if (sscanf(line, "%llu %16383s %llu", &t_ns, hex, &end_ns) != 3) {
            fail("stdin line %d: expected 'T_NS HEX END_NS'", lineno);
        }
        size_t n = 0;
        if (strcmp(hex, "-") != 0) {
            size_t len = strlen(hex);
            if (len % 2 != 0 || len / 2 > sizeof bytes) {
                fail("stdin line %d: bad hex", lineno);
            }
            for (size_t i = 0; i < len / 2; i++) {
                unsigned v;
                if (sscanf(&hex[2 * i], "%2x", &v) != 1) {
                    fail("stdin line %d: bad hex", lineno);
                }
                bytes[n++] = (uint8_t)v;
            }
        }
        g_tx_n = 0;
        run_until(origin + ns_to_cycles(t_ns));
        if (n > 0) {
            g_inject = bytes;
            g_inject_n = n;
            g_inject_i = 0;
            inject_next(g_avr, g_avr->cycle, NULL);
            if (n > 1) {
                avr_cycle_timer_register(g_avr, g_byte_cycles, inject_next, NULL);
            }
        }
        uint64_t awake0 = g_awake_cycles;
        avr_cycle_count_t c0 = g_avr->cycle;
        run_until(origin + ns_to_cycles(end_ns));
        if (g_trace) {
            fprintf(stderr, "trace step=%d awake_cycles=%llu cycles=%llu\n", lineno,
                    (unsigned long long)(g_awake_cycles - awake0),
                    (unsigned long long)(g_avr->cycle - c0));
        }
        if (g_inject_i < g_inject_n) {
            fail("stdin line %d: END_NS before the last byte was sent", lineno);
        }
        if (g_tx_n == 0) {
            fputs("-", stdout);
        }
        for (size_t i = 0; i < g_tx_n; i++) {
            printf("%02x", g_tx[i]);
        }
        fputc('\n', stdout);
        fflush(stdout);
    }
    return 0;
}

int main(int argc, char **argv)
{
    const char *prog = argv[0];
    int script = 0, have_id = 0;
    uint32_t board_id = 0;
    int a = 1;
    for (; a < argc && strncmp(argv[a], "--", 2) == 0; a++) {
        if (strcmp(argv[a], "--script") == 0) {
            script = 1;
        } else if (strcmp(argv[a], "--board-id") == 0 && a + 1 < argc) {
            char *end = NULL;
            errno = 0;
            unsigned long long v = strtoull(argv[++a], &end, 0);
            if (errno != 0 || end == argv[a] || *end != '\0' || v > 0xFFFFFFFFull) {
                fprintf(stderr, "smactl-simavr: --board-id %s: expected a u32 (e.g. 0x5EED0002)\n",
                        argv[a]);
                return 2;
            }
            board_id = (uint32_t)v;
            have_id = 1;
        } else {
            fprintf(stderr, "smactl-simavr: unknown option %s\n", argv[a]);
            return 2;
        }
    }
    argv += a - 1;
    argc -= a - 1;
    if (argc != (script ? 2 : 3)) {
        fprintf(stderr, "usage: %s [--board-id ID] ELF LINK_PATH\n"
                        "       %s --script [--board-id ID] ELF < steps\n", prog, prog);
        return 2;
    }
    const char *elf = argv[1];
    g_link = NULL;
    setvbuf(stdout, NULL, _IOLBF, 0);
    avr_global_logger_set(log_to_stderr);

    if (access(elf, R_OK) != 0) {
        fail("%s: %s", elf, strerror(errno));
    }
    static elf_firmware_t fw;
    memset(&fw, 0, sizeof fw);
    if (elf_read_firmware(elf, &fw) != 0) {
        fail("%s: not a readable AVR ELF", elf);
    }
    g_avr = avr_make_mcu_by_name(MCU_NAME);
    if (g_avr == NULL) {
        fail("simavr has no %s core", MCU_NAME);
    }
    if (avr_init(g_avr) != 0) {
        fail("avr_init failed");
    }
    g_avr->log = LOG_WARNING;
    avr_load_firmware(g_avr, &fw);
    g_avr->frequency = (uint32_t)MCU_HZ; /* after loading: the ELF may carry its own */
    if (have_id) {
        uint8_t ee[4] = {(uint8_t)board_id, (uint8_t)(board_id >> 8), (uint8_t)(board_id >> 16),
                         (uint8_t)(board_id >> 24)};
        avr_eeprom_desc_t desc = {ee, 0, sizeof ee};
        /* simavr 1.6's avr_ioctl() reports -1 even when the EEPROM module did the work: read
         * the bytes back instead. */
        avr_ioctl(g_avr, AVR_IOCTL_EEPROM_SET, &desc);
        uint8_t back[4] = {0, 0, 0, 0};
        avr_eeprom_desc_t check = {back, 0, sizeof back};
        avr_ioctl(g_avr, AVR_IOCTL_EEPROM_GET, &check);
        if (check.ee == NULL || memcmp(check.ee, ee, sizeof ee) != 0) {
            fail("cannot preload the EEPROM with the board id");
        }
    }
    /* SMACTL_SIMAVR_MCUSR=<byte> (test hook): MCUSR at power-up, e.g. 0x04 (BORF) for a boot
     * after a brown-out, which simavr 1.6 cannot produce by itself. */
    const char *mcusr = getenv("SMACTL_SIMAVR_MCUSR");
    if (mcusr != NULL) {
        g_avr->data[0x54] = (uint8_t)strtoul(mcusr, NULL, 0);
    }
    g_avr->sleep = no_sleep;
    g_mcu_reset = g_avr->reset;
    g_avr->reset = on_reset;

    if (script) {
        setvbuf(stdout, NULL, _IOFBF, 1 << 16);
        return run_script();
    }

    struct sigaction sa;
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_signal;
    sigemptyset(&sa.sa_mask);
    sigaction(SIGTERM, &sa, NULL);
    sigaction(SIGINT, &sa, NULL);
    signal(SIGPIPE, SIG_IGN);

    /* uart_pty prints its pty names on stdout: keep stdout for our events only. */
    static uart_pty_t pty;
    fflush(stdout);
    int saved_stdout = dup(STDOUT_FILENO);
    dup2(STDERR_FILENO, STDOUT_FILENO);
    uart_pty_init(g_avr, &pty);
    uart_pty_connect(&pty, '0');
    fflush(stdout);
    dup2(saved_stdout, STDOUT_FILENO);
    close(saved_stdout);
    if (pty.pty.slavename[0] == '\0') {
        fail("uart_pty did not open a pty");
    }
    uint32_t flags = 0;
    avr_ioctl(g_avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
    flags &= ~(uint32_t)AVR_UART_FLAG_STDIO; /* no "UART0: ..." console echo */
    avr_ioctl(g_avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
    make_link(pty.pty.slavename, argv[2]);
    g_link = argv[2];

    int pinstats = getenv("SMACTL_SIMAVR_PINSTATS") != NULL &&
                   strcmp(getenv("SMACTL_SIMAVR_PINSTATS"), "1") == 0;
    if (pinstats) {
        avr_irq_t *pin = avr_io_getirq(g_avr, AVR_IOCTL_IOPORT_GETIRQ('B'), PB_PWM);
        avr_irq_register_notify(pin, on_pin, NULL);
    }

    printf("ready pty=%s link=%s\n", pty.pty.slavename, g_link);

    uint64_t wall0 = mono_ns();
    uint64_t last_cycle = g_avr->cycle;
    uint64_t next_pinstats = PINSTATS_CYCLES, window_start = 0;
    int drive;
    int state[2], pending[2]; /* per channel: duty and drive, reported together */
    static const char *const PWM_WORD[2] = {"pwm", "pwm_b"};
    for (int ch = 0; ch < 2; ch++) {
        int duty = applied_duty_drive(ch, &drive);
        state[ch] = duty * 4 + drive;
        pending[ch] = state[ch]; /* the previous sample's (see the debounce below) */
    }
    unsigned long transients = 0;
    int resets_seen = 0;
    printf("pwm t_us=0 duty=%d drive=%s\n", state[0] / 4, DRIVE_NAMES[state[0] % 4]);
    printf("pwm_b t_us=0 duty=%d drive=%s\n", state[1] / 4, DRIVE_NAMES[state[1] % 4]);
    int waiting_drive = 1;   /* until PB1 is an output after power-up or a reset */
    int waiting_drive_b = 1; /* the same for PB2 (channel B) */
    const char *stop_env = getenv("SMACTL_SIMAVR_STOP_TIMER0_MS");
    uint64_t stop_timer0_us = stop_env ? strtoull(stop_env, NULL, 10) * 1000ull : 0;
    uint64_t reset_cycle = now_cycles();

    while (!g_stop) {
        uint64_t slice_end = now_cycles() + SLICE_CYCLES;
        while (now_cycles() < slice_end) {
            int cpu = avr_run(g_avr);
            if (g_avr->cycle < last_cycle) { /* some simavr versions restart cycle on reset */
                g_base_cycles += last_cycle;
            }
            last_cycle = g_avr->cycle;
            if (cpu == cpu_Done || cpu == cpu_Crashed) {
                fail("the MCU stopped (state %d, pc 0x%04x): firmware crashed or slept with "
                     "interrupts off",
                     cpu, (unsigned)g_avr->pc);
            }
            if (waiting_drive && ((g_avr->data[A_DDRB] >> PB_PWM) & 1)) {
                uint64_t c = now_cycles();
                printf("driven t_us=%llu cycles=%llu level=%s\n",
                       (unsigned long long)(c * 1000000ull / MCU_HZ),
                       (unsigned long long)(c - reset_cycle),
                       ((g_avr->data[A_PORTB] >> PB_PWM) & 1) ? "high" : "low");
                waiting_drive = 0;
            }
            if (waiting_drive_b && ((g_avr->data[A_DDRB] >> PB_PWM_B) & 1)) {
                uint64_t c = now_cycles();
                printf("driven_b t_us=%llu cycles=%llu level=%s\n",
                       (unsigned long long)(c * 1000000ull / MCU_HZ),
                       (unsigned long long)(c - reset_cycle),
                       ((g_avr->data[A_PORTB] >> PB_PWM_B) & 1) ? "high" : "low");
                waiting_drive_b = 0;
            }
            if (g_resets != resets_seen) {
                break;
            }
        }
        uint64_t cyc = now_cycles();
        uint64_t t_us = cyc * 1000000ull / MCU_HZ;
        if (g_resets != resets_seen) {
            resets_seen = g_resets;
            printf("reset t_us=%llu\n", (unsigned long long)t_us);
            waiting_drive = 1;
            waiting_drive_b = 1;
            reset_cycle = cyc;
        }
        /* A 16-bit OCR1A write reaches simavr's register image one byte at a time (the chip
         * itself writes both bytes at once through its TEMP register), so a sample can catch a
         * half-written value that the real timer never uses. A change is reported only once
         * two consecutive samples (one slice apart) agree; a value seen once is a transient,
         * counted and described on stderr so it is never silently hidden. */
        for (int ch = 0; ch < 2; ch++) {
            int d = applied_duty_drive(ch, &drive) * 4 + drive;
            if (pending[ch] != state[ch] && d != pending[ch]) {
                transients++;
                fprintf(stderr, "smactl-simavr: transient %s duty %d drive %s before t_us=%llu "
                        "not reported (%lu so far)\n", PWM_WORD[ch], pending[ch] / 4,
                        DRIVE_NAMES[pending[ch] % 4], (unsigned long long)t_us, transients);
            }
            if (d != state[ch] && d == pending[ch]) {
                state[ch] = d;
                printf("%s t_us=%llu duty=%d drive=%s\n", PWM_WORD[ch],
                       (unsigned long long)t_us, state[ch] / 4, DRIVE_NAMES[state[ch] % 4]);
            }
            pending[ch] = d;
        }
        if (pinstats && cyc >= next_pinstats) {
            uint64_t high = g_pin_high + (g_pin_level ? cyc - g_pin_since : 0);
            uint64_t window = cyc - window_start;
            printf("pin t_us=%llu high_ppm=%llu edges=%llu\n", (unsigned long long)t_us,
                   (unsigned long long)(high * 1000000ull / window),
                   (unsigned long long)g_pin_edges);
            g_pin_high = 0;
            g_pin_edges = 0;
            g_pin_since = cyc;
            window_start = cyc;
            next_pinstats = cyc + PINSTATS_CYCLES;
        }
        if (stop_timer0_us != 0 && t_us >= stop_timer0_us) {
            g_avr->data[0x6E] = 0; /* TIMSK0: the clock interrupt dies (test hook) */
            fprintf(stderr, "smactl-simavr: Timer0 interrupt disabled at t_us=%llu\n",
                    (unsigned long long)t_us);
            stop_timer0_us = 0;
        }
        /* Pace: simulated time must not run ahead of the wall clock. */
        uint64_t sim_ns = cyc * 1000000000ull / MCU_HZ;
        uint64_t wall_ns = mono_ns() - wall0;
        if (sim_ns > wall_ns + 100000ull) {
            struct timespec ts = {(time_t)((sim_ns - wall_ns) / 1000000000ull),
                                  (long)((sim_ns - wall_ns) % 1000000000ull)};
            nanosleep(&ts, NULL); /* EINTR on SIGTERM: the loop condition ends it */
        }
    }
    quit();
    return 0;
}
