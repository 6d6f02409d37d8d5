/*
 * smactl serial protocol v4: framing, CRC and command handling (see PROTOCOL.md).
 *
 * Plain C99, no hardware access, no dynamic memory: the same file is compiled into the AVR
 * firmware (avr-gcc) and into the host unit tests and fuzzer (gcc, sanitizers).  Time enters
 * only as an argument (`now_ms`, a free-running u32 millisecond clock; differences are taken
 * modulo 2^32 so the wrap after 49 days is harmless).
 */
#ifndef SMACTL_PROTO_H
#define SMACTL_PROTO_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* ---- compile-time configuration ------------------------------------------------------- */

#ifndef DUTY_MAX
#define DUTY_MAX 10000u /* duty ceiling in 0.01 % units; override with -DDUTY_MAX=... */
#endif
#ifndef TEST_HANG
#define TEST_HANG 0 /* 1 only in the test build: enables the TEST_HANG command */
#endif

#define PROTO_VERSION 4u
#define PROTO_FW_MAJOR 0u
#define PROTO_FW_MINOR 4u
#define PROTO_CHANNELS 2u /* v4: A on OC1A (pin 9), B on OC1B (pin 10); SET_DUTY drives A alone */

/* ---- wire format ---------------------------------------------------------------------- */

#define PROTO_START 0x7Eu
#define PROTO_MAX_PAYLOAD 32u
#define PROTO_OVERHEAD 6u /* start, LEN, SEQ, TYPE, CRC_HI, CRC_LO */
#define PROTO_MAX_FRAME (PROTO_MAX_PAYLOAD + PROTO_OVERHEAD)
#define PROTO_INTERBYTE_TIMEOUT_MS 5u /* a half frame is dropped when now - last byte > 5 ticks */

/* PWM: Timer1 fast PWM with TOP 1023, the pin high for `ticks` of 1024 clocks per period. */
#define PROTO_PWM_STEPS 1024u
/* The most ticks whose duty does not exceed DUTY_MAX: floor(DUTY_MAX * 1024 / 10000). */
#define PROTO_TICKS_MAX ((uint16_t)(((uint32_t)DUTY_MAX * PROTO_PWM_STEPS) / 10000u))

#define PROTO_DUTY_FULL 10000u
#define PROTO_TIMEOUT_DEFAULT_MS 200u
#define PROTO_TIMEOUT_MIN_MS 20u
#define PROTO_TIMEOUT_MAX_MS 2000u

/* commands (host -> MCU) */
#define PROTO_CMD_HELLO 0x01u
#define PROTO_CMD_SET_DUTY 0x02u
#define PROTO_CMD_GET_STATUS 0x03u
#define PROTO_CMD_ARM 0x04u
#define PROTO_CMD_SET_TIMEOUT 0x05u
#define PROTO_CMD_DISARM 0x06u
#define PROTO_CMD_SET_DUTY2 0x07u /* v4: duty_a and duty_b in one frame (an antagonistic pair) */
#define PROTO_CMD_TEST_HANG 0x7Fu

/* replies (MCU -> host) */
#define PROTO_REPLY_IDENT 0x81u
#define PROTO_REPLY_STATUS 0x82u
#define PROTO_REPLY_ERROR 0xFFu
#define PROTO_REPLY_BIT 0x80u /* TYPE >= 0x80: a reply; the MCU ignores such frames */
#define PROTO_IDENT_LEN 18u
#define PROTO_STATUS_LEN 23u /* v4: duty_b at offset 21 */
#define PROTO_ERROR_LEN 2u
/* v3: every command but HELLO starts with session u32 and counter u32 (the freshness rule) */
#define PROTO_AUTH_LEN 8u

/* STATUS flags */
#define PROTO_FLAG_ARMED 0x01u
#define PROTO_FLAG_FAULT 0x02u
#define PROTO_FLAG_CLAMPED 0x04u

/* error codes */
#define PROTO_ERR_UNKNOWN_CMD 1u
#define PROTO_ERR_BAD_LENGTH 2u
#define PROTO_ERR_BAD_ARG 3u
#define PROTO_ERR_NOT_ARMED 4u
#define PROTO_ERR_STALE 5u       /* the counter not above the last accepted command's */
#define PROTO_ERR_BAD_SESSION 6u /* not this session's (an older session, or no HELLO yet) */

/* fault codes */
#define PROTO_FAULT_NONE 0u
#define PROTO_FAULT_COMM_TIMEOUT 1u
#define PROTO_FAULT_WATCHDOG_RESET 2u
#define PROTO_FAULT_BROWNOUT 3u /* the MCU booted after a brown-out reset (BORF): latched at boot */

/* reset cause bits (MCUSR layout of the ATmega328P) */
#define PROTO_RESET_PORF 0x01u
#define PROTO_RESET_EXTRF 0x02u
#define PROTO_RESET_BORF 0x04u
#define PROTO_RESET_WDRF 0x08u

/* effects returned by proto_handle() besides the state change */
#define PROTO_EFFECT_HANG 0x01u       /* test build only: the caller must spin forever */
#define PROTO_EFFECT_SAVE_EPOCH 0x02u /* d->epoch changed: the caller stores it (EEPROM) */

#if DUTY_MAX > 10000
#error "DUTY_MAX must be 0..10000 (units of 0.01 %)"
#endif

/* ---- CRC-16/CCITT-FALSE ---------------------------------------------------------------- */

#define PROTO_CRC_INIT 0xFFFFu
uint16_t proto_crc16_update(uint16_t crc, uint8_t byte);
uint16_t proto_crc16(const uint8_t *data, size_t n); /* seeded with 0xFFFF */

/* ---- frames ----------------------------------------------------------------------------- */

typedef struct {
    uint8_t len;
    uint8_t seq;
    uint8_t type;
    uint8_t payload[PROTO_MAX_PAYLOAD];
} proto_frame_t;

/* Writes a complete frame into out (cap bytes).  Returns its length, or 0 if len > 32 or the
 * frame does not fit. */
size_t proto_encode(uint8_t *out, size_t cap, uint8_t seq, uint8_t type, const uint8_t *payload,
                    uint8_t len);

/* ---- receiver ----------------------------------------------------------------------------
 * A byte-by-byte receiver.  It holds the bytes of the frame being received, starting at its
 * 0x7E; the state (HUNT, LEN, SEQ, TYPE, PAYLOAD, CRC_HI, CRC_LO) is the number of bytes held.
 * When LEN > 32 or the CRC fails it drops the 0x7E and rescans the bytes it holds from the next
 * one, so a real frame that began inside a broken one is still found; so does an inter-byte
 * timeout (protocol v2).  Only CRC-valid frames with a command TYPE (0x00-0x7F) reach the
 * callback and count in frames_ok: a reply-typed frame (an echo of the MCU's own output) is
 * dropped without a trace.  The callback may be called more than once per byte or tick. */

typedef void (*proto_frame_cb)(void *ctx, const proto_frame_t *frame);

typedef struct {
    uint8_t buf[PROTO_MAX_FRAME];
    uint8_t n; /* bytes held, buf[0] == 0x7E whenever n > 0 */
    uint32_t last_byte_ms;
    uint16_t frames_ok;
    uint16_t crc_errors;
    uint16_t framing_errors;
    uint8_t accept_replies; /* 0 (the MCU, set by init): reply TYPEs dropped; 1: a host decoder */
} proto_parser_t;

void proto_parser_init(proto_parser_t *p);
void proto_parser_feed(proto_parser_t *p, uint8_t byte, uint32_t now_ms, proto_frame_cb cb,
                       void *ctx);
/* Drops a half frame idle for more than 5 ms (framing error) and rescans the bytes held after
 * its 0x7E, which may complete frames (hence the callback).  Call it every tick. */
void proto_parser_tick(proto_parser_t *p, uint32_t now_ms, proto_frame_cb cb, void *ctx);

/* ---- device ------------------------------------------------------------------------------ */

typedef struct {
    uint8_t armed;
    uint8_t fault;
    uint8_t clamped;
    uint8_t reset_cause;
    uint16_t epoch;      /* boot epoch (EEPROM, +1 every boot and every 65535 sessions) */
    uint16_t hellos;     /* sessions begun in this epoch */
    uint32_t session;    /* proto_session(board_id, epoch, hellos); 0: none (no HELLO since boot) */
    uint32_t last_ctr;   /* counter of the last command accepted in this session */
    uint16_t pwm_ticks;  /* channel A: PWM high ticks of 1024 to apply now, 0..PROTO_TICKS_MAX */
    uint16_t duty;       /* the duty those ticks give, 0..DUTY_MAX, in 0.01 % (STATUS) */
    uint16_t pwm_ticks_b; /* channel B (v4), as pwm_ticks; SET_DUTY sets it to 0 */
    uint16_t duty_b;      /* the duty pwm_ticks_b gives (STATUS duty_b) */
    uint16_t timeout_ms; /* command watchdog period */
    uint32_t last_rx_ms; /* time of the last accepted command (it feeds the watchdog) */
    uint16_t cmd_timeouts;
    uint16_t tx_dropped; /* kept by the hardware glue: replies the full TX ring refused */
    uint16_t rx_errors;  /* kept by the hardware glue: UART framing/overrun errors */
    uint32_t board_id;
} proto_dev_t;

/* Boot state: disarmed, both channels duty 0; BROWNOUT latched if reset_cause has BORF, else
 * WATCHDOG_RESET if it has WDRF. */
void proto_dev_init(proto_dev_t *d, uint8_t reset_cause, uint32_t board_id, uint16_t epoch,
                    uint32_t now_ms);

/* The boot epoch from the one stored (EEPROM bytes 4-5, erased 0xFFFF): stored + 1, wrapping.
 * The caller stores the new one before the first HELLO. */
uint16_t proto_next_epoch(uint16_t stored);

/* The board id to keep: `stored` (EEPROM bytes 0-3) unless it is erased (0xFFFFFFFF) or 0;
 * then one made from `entropy`, never 0 or 0xFFFFFFFF.  The caller writes back a changed id. */
uint32_t proto_board_id(uint32_t stored, uint32_t entropy);

/* The 32-bit finaliser behind board ids and session numbers (a bijection). */
uint32_t proto_mix32(uint32_t x);
/* The session number HELLO number `hellos` of boot epoch `epoch` begins on board `board_id`:
 * mix32((epoch << 16 | hellos) ^ board_id), never the same twice on one board (until the epoch
 * wraps after 65536 boots), unrelated between boards.  0 is skipped (it means "none"). */
uint32_t proto_session(uint32_t board_id, uint16_t epoch, uint16_t hellos);

/* Handles one CRC-valid frame: updates d, writes the reply frame into reply (>= 38 bytes) and
 * returns its length (0: no reply).  *effects gets PROTO_EFFECT_* bits.  The parser supplies the
 * link counters for STATUS (it may be NULL: counters read as 0).  Order of the checks: a reply
 * TYPE is ignored (no reply, no effect); unknown TYPE -> UNKNOWN_CMD, wrong LEN -> BAD_LENGTH
 * (neither touches the session state); HELLO -> a new session (disarmed, both duties 0), IDENT; any
 * other command whose session is not the current one -> BAD_SESSION, whose counter is not above
 * the last accepted one's -> STALE; else it is executed and its counter remembered.  Only a
 * command answered by something other than ERROR feeds the watchdog (HELLO does not). */
size_t proto_handle(proto_dev_t *d, const proto_parser_t *p, const proto_frame_t *f,
                    uint32_t now_ms, uint8_t *reply, uint8_t *effects);

/* Command watchdog: armed and no accepted command for more than timeout_ms -> both duties 0,
 * disarm, latch COMM_TIMEOUT.  Returns 1 when it tripped on this call. */
uint8_t proto_dev_tick(proto_dev_t *d, uint32_t now_ms);

/* PWM quantisation.  A commanded duty d (0.01 %, already <= DUTY_MAX) gives
 * ticks = min(round(d * 1024 / 10000), PROTO_TICKS_MAX), so 1..4 give 0 ticks (off) and the
 * applied duty never exceeds DUTY_MAX.  The applied duty reported in STATUS is
 * round(ticks * 10000 / 1024).  Ticks 0: the caller disconnects OC1A (OC1B) and drives the pin
 * low; otherwise OCR1A (OCR1B) = ticks - 1 (the pin is high for OCR1x + 1 of 1024 clocks).  The
 * same for both channels, each with its own ceiling check. */
uint16_t proto_duty_to_ticks(uint16_t duty);
uint16_t proto_ticks_to_duty(uint16_t ticks);

#ifdef __cplusplus
}
#endif

#endif /* SMACTL_PROTO_H */
