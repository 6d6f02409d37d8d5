/*
 * The firmware's protocol code (proto.c) driven the way smactl_fw.c drives it, on the host, for
 * the differential test against the Python McuModel (tests/test_mcu_differential.py).
 *
 *   diff_proto BYTE_NS BOARD_ID < steps > replies
 *
 * stdin, one step a line:  T_NS HEX END_NS   (HEX "-": no bytes).  The bytes are written at
 * T_NS; byte i has arrived at T_NS + (i + 1) * BYTE_NS (one UART byte time apart, 10 bits);
 * after them the clock runs up to END_NS.  stdout, one line per step: the reply bytes the MCU
 * sent during it, as HEX ("-": none).  Times are ns since boot.
 *
 * What is smactl_fw.c's and what is modelled here:
 *   - loop(): at every tick of the 1 ms clock, proto_parser_tick then proto_dev_tick; at every
 *     byte, proto_parser_feed with the byte's millisecond, then the same two ticks; on_frame
 *     runs proto_handle and queues the reply whole or counts it in tx_dropped (tx_write).
 *   - the UART (hardware, modelled): the TX ring holds 63 bytes; the transmitter sends one byte
 *     per BYTE_NS; the byte being shifted out and the one waiting in UDR0 have left the ring.
 *     The RX ring never overflows (the loop drains it far faster than the line fills it).
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "../proto.h"
#include "vectors.h"

#define TX_RING_BYTES 63u
#define NS_PER_MS 1000000ull

static proto_parser_t g_parser;
static proto_dev_t g_dev;
static uint64_t g_byte_ns;
static uint64_t g_tx_busy_until_ns; /* when the transmitter has sent everything queued */
static uint64_t g_now_ns;           /* how far the clock has run */
static uint64_t g_tick_ms;          /* the last millisecond whose tick has run */
static uint64_t g_event_ns;         /* time of the event being handled (for the TX ring) */
static uint32_t g_now_ms;
static uint8_t g_out[65536];
static size_t g_out_n;

static int tx_write(const uint8_t *b, size_t n)
{
    uint64_t waiting = 0;
    if (g_tx_busy_until_ns > g_event_ns) {
        uint64_t unsent = (g_tx_busy_until_ns - g_event_ns + g_byte_ns - 1) / g_byte_ns;
        waiting = unsent > 2 ? unsent - 2 : 0;
    }
    if (TX_RING_BYTES - waiting < n) {
        return 0;
    }
    uint64_t start = g_tx_busy_until_ns > g_event_ns ? g_tx_busy_until_ns : g_event_ns;
    g_tx_busy_until_ns = start + n * g_byte_ns;
    if (g_out_n + n <= sizeof g_out) {
        memcpy(&g_out[g_out_n], b, n);
        g_out_n += n;
    }
    return 1;
}

static void on_frame(void *ctx, const proto_frame_t *f)
{
    (void)ctx;
    uint8_t reply[PROTO_MAX_FRAME];
    uint8_t effects;
    size_t n = proto_handle(&g_dev, &g_parser, f, g_now_ms, reply, &effects);
    if (n > 0 && !tx_write(reply, n)) {
        g_dev.tx_dropped++;
    }
}

static void loop_tick(uint32_t now_ms, uint64_t at_ns)
{
    g_now_ms = now_ms;
    g_event_ns = at_ns;
    proto_parser_tick(&g_parser, now_ms, on_frame, NULL);
    proto_dev_tick(&g_dev, now_ms);
}

static void run_clock_to(uint64_t t_ns)
{
    uint64_t target_ms = t_ns / NS_PER_MS;
    for (uint64_t ms = g_tick_ms + 1; ms <= target_ms; ms++) {
        loop_tick((uint32_t)ms, ms * NS_PER_MS);
    }
    if (target_ms > g_tick_ms) {
        g_tick_ms = target_ms;
    }
    if (t_ns > g_now_ns) {
        g_now_ns = t_ns;
    }
}

static void receive(const uint8_t *b, size_t n, uint64_t t_ns)
{
    uint64_t start = t_ns > g_now_ns ? t_ns : g_now_ns;
    for (size_t i = 0; i < n; i++) {
        uint64_t at = start + (i + 1) * g_byte_ns;
        run_clock_to(at);
        g_now_ms = (uint32_t)(at / NS_PER_MS);
        g_event_ns = at;
        proto_parser_feed(&g_parser, b[i], g_now_ms, on_frame, NULL);
        proto_parser_tick(&g_parser, g_now_ms, on_frame, NULL);
        proto_dev_tick(&g_dev, g_now_ms);
    }
}

int main(int argc, char **argv)
{
    if (argc != 3) {
        fprintf(stderr, "usage: %s BYTE_NS BOARD_ID < steps\n", argv[0]);
        return 2;
    }
    g_byte_ns = strtoull(argv[1], NULL, 0);
    uint32_t board_id = (uint32_t)strtoul(argv[2], NULL, 0);
    if (g_byte_ns == 0) {
        fprintf(stderr, "BYTE_NS must be > 0\n");
        return 2;
    }
    proto_parser_init(&g_parser);
    proto_dev_init(&g_dev, PROTO_RESET_PORF, board_id, proto_next_epoch(0xFFFFu), 0);
    static char line[8192];
    static uint8_t bytes[4096];
    int lineno = 0;
    while (fgets(line, sizeof line, stdin) != NULL) {
        lineno++;
        unsigned long long t_ns, end_ns;
        static char hex[8192];
        if (sscanf(line, "%llu %8191s %llu", &t_ns, hex, &end_ns) != 3) {
            fprintf(stderr, "line %d: expected 'T_NS HEX END_NS'\n", lineno);
            return 2;
        }
        int n = strcmp(hex, "-") == 0 ? 0 : hex_decode(hex, bytes, sizeof bytes);
        if (n < 0) {
            fprintf(stderr, "line %d: bad hex\n", lineno);
            return 2;
        }
        g_out_n = 0;
        receive(bytes, (size_t)n, t_ns);
        run_clock_to(end_ns);
        if (g_out_n == 0) {
            fputs("-", stdout);
        }
        for (size_t i = 0; i < g_out_n; i++) {
            printf("%02x", g_out[i]);
        }
        fputc('\n', stdout);
        if (getenv("DIFF_DEBUG") != NULL) { /* the parser's state after each step */
            fprintf(stderr, "%d n=%u crc=%u framing=%u ok=%u\n", lineno, g_parser.n,
                    g_parser.crc_errors, g_parser.framing_errors, g_parser.frames_ok);
        }
    }
    return 0;
}
