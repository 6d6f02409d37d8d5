/* smactl serial protocol v4: framing, CRC and command handling.  See proto.h and PROTOCOL.md. */
#include "proto.h"

#include <string.h>

#ifdef __AVR__
#include <util/crc16.h>
#endif

/* ---- CRC-16/CCITT-FALSE ---------------------------------------------------------------- */

uint16_t proto_crc16_update(uint16_t crc, uint8_t byte)
{
#ifdef __AVR__
    /* avr-libc's XMODEM update is poly 0x1021, MSB first: CCITT-FALSE when seeded 0xFFFF. */
    return _crc_xmodem_update(crc, byte);
#else
    crc ^= (uint16_t)((uint16_t)byte << 8);
    for (uint8_t i = 0; i < 8; i++) {
        crc = (crc & 0x8000u) ? (uint16_t)((crc << 1) ^ 0x1021u) : (uint16_t)(crc << 1);
    }
    return crc;
#endif
}

uint16_t proto_crc16(const uint8_t *data, size_t n)
{
    uint16_t crc = PROTO_CRC_INIT;
    for (size_t i = 0; i < n; i++) {
        crc = proto_crc16_update(crc, data[i]);
    }
    return crc;
}

/* ---- frames ----------------------------------------------------------------------------- */

size_t proto_encode(uint8_t *out, size_t cap, uint8_t seq, uint8_t type, const uint8_t *payload,
                    uint8_t len)
{
    size_t total = (size_t)len + PROTO_OVERHEAD;
    if (len > PROTO_MAX_PAYLOAD || out == NULL || cap < total) {
        return 0;
    }
    out[0] = PROTO_START;
    out[1] = len;
    out[2] = seq;
    out[3] = type;
    if (len > 0) {
        memcpy(&out[4], payload, len);
    }
    uint16_t crc = proto_crc16(&out[1], (size_t)len + 3u);
    out[4 + len] = (uint8_t)(crc >> 8);
    out[5 + len] = (uint8_t)(crc & 0xFFu);
    return total;
}

/* ---- receiver ---------------------------------------------------------------------------- */

void proto_parser_init(proto_parser_t *p)
{
    memset(p, 0, sizeof *p);
}

/* Drops buf[0..k) and any following bytes up to the next 0x7E. */
static void drop_front(proto_parser_t *p, uint8_t k)
{
    while (k < p->n && p->buf[k] != PROTO_START) {
        k++;
    }
    p->n = (uint8_t)(p->n - k);
    if (p->n > 0) {
        memmove(p->buf, &p->buf[k], p->n);
    }
}

/* Consumes every complete frame or failure at the front of buf. */
static void scan(proto_parser_t *p, proto_frame_cb cb, void *ctx)
{
    while (p->n >= 2) { /* buf[0] is 0x7E here */
        uint8_t len = p->buf[1];
        if (len > PROTO_MAX_PAYLOAD) {
            p->framing_errors++;
            drop_front(p, 1);
            continue;
        }
        uint8_t total = (uint8_t)(len + PROTO_OVERHEAD);
        if (p->n < total) {
            return; /* frame still arriving */
        }
        uint16_t crc = proto_crc16(&p->buf[1], (size_t)len + 3u);
        uint16_t got = (uint16_t)(((uint16_t)p->buf[4 + len] << 8) | p->buf[5 + len]);
        if (crc != got) {
            p->crc_errors++;
            drop_front(p, 1); /* rescan from the byte after the false 0x7E */
            continue;
        }
        if ((p->buf[3] & PROTO_REPLY_BIT) && !p->accept_replies) {
            drop_front(p, total); /* a reply TYPE: an echo of our own output, ignored (v2) */
            continue;
        }
        proto_frame_t f;
        f.len = len;
        f.seq = p->buf[2];
        f.type = p->buf[3];
        memcpy(f.payload, &p->buf[4], len);
        p->frames_ok++;
        drop_front(p, total);
        if (cb != NULL) {
            cb(ctx, &f);
        }
    }
}

void proto_parser_tick(proto_parser_t *p, uint32_t now_ms, proto_frame_cb cb, void *ctx)
{
    /* Each pass drops one stale false start and rescans what followed it; what is left is as
     * old, so a half frame behind it goes the same way (one framing error each). */
    while (p->n > 0 && (uint32_t)(now_ms - p->last_byte_ms) > PROTO_INTERBYTE_TIMEOUT_MS) {
        p->framing_errors++;
        drop_front(p, 1);
        scan(p, cb, ctx);
    }
}

void proto_parser_feed(proto_parser_t *p, uint8_t byte, uint32_t now_ms, proto_frame_cb cb,
                       void *ctx)
{
    proto_parser_tick(p, now_ms, cb, ctx);
    p->last_byte_ms = now_ms;
    if (p->n == 0 && byte != PROTO_START) {
        return; /* HUNT */
    }
    /* n < PROTO_MAX_FRAME always holds here: scan() consumes any complete frame at once. */
    p->buf[p->n++] = byte;
    scan(p, cb, ctx);
}

/* ---- device ------------------------------------------------------------------------------ */

uint16_t proto_next_epoch(uint16_t stored)
{
    return (uint16_t)(stored + 1u);
}

void proto_dev_init(proto_dev_t *d, uint8_t reset_cause, uint32_t board_id, uint16_t epoch,
                    uint32_t now_ms)
{
    memset(d, 0, sizeof *d);
    d->epoch = epoch;
    d->reset_cause = reset_cause;
    d->board_id = board_id;
    d->timeout_ms = PROTO_TIMEOUT_DEFAULT_MS;
    d->last_rx_ms = now_ms;
    if (reset_cause & PROTO_RESET_BORF) {
        d->fault = PROTO_FAULT_BROWNOUT; /* the supply sagged: the host must decide to re-arm */
    } else if (reset_cause & PROTO_RESET_WDRF) {
        d->fault = PROTO_FAULT_WATCHDOG_RESET;
    }
}

uint32_t proto_mix32(uint32_t x)
{
    /* A 32-bit finaliser (xorshift-multiply): a bijection that spreads every input bit. */
    x ^= x >> 16;
    x *= 0x7FEB352Du;
    x ^= x >> 15;
    x *= 0x846CA68Bu;
    x ^= x >> 16;
    return x;
}

uint32_t proto_session(uint32_t board_id, uint16_t epoch, uint16_t hellos)
{
    return proto_mix32((((uint32_t)epoch << 16) | hellos) ^ board_id);
}

uint32_t proto_board_id(uint32_t stored, uint32_t entropy)
{
    if (stored != 0u && stored != 0xFFFFFFFFu) {
        return stored;
    }
    uint32_t x = proto_mix32(entropy ^ 0x9E3779B9u);
    if (x == 0u || x == 0xFFFFFFFFu) {
        x = 0x5A5A5A5Au;
    }
    return x;
}

static void put_u16(uint8_t *b, uint16_t v)
{
    b[0] = (uint8_t)(v & 0xFFu);
    b[1] = (uint8_t)(v >> 8);
}

static void put_u32(uint8_t *b, uint32_t v)
{
    for (uint8_t i = 0; i < 4; i++) {
        b[i] = (uint8_t)(v >> (8u * i));
    }
}

static uint16_t get_u16(const uint8_t *b)
{
    return (uint16_t)(b[0] | ((uint16_t)b[1] << 8));
}

static uint32_t get_u32(const uint8_t *b)
{
    return (uint32_t)get_u16(b) | ((uint32_t)get_u16(&b[2]) << 16);
}

static size_t reply_status(const proto_dev_t *d, const proto_parser_t *p, uint8_t seq,
                           uint32_t now_ms, uint8_t *reply)
{
    uint8_t pl[PROTO_STATUS_LEN];
    pl[0] = (uint8_t)((d->armed ? PROTO_FLAG_ARMED : 0u) |
                      (d->fault != PROTO_FAULT_NONE ? PROTO_FLAG_FAULT : 0u) |
                      (d->clamped ? PROTO_FLAG_CLAMPED : 0u));
    pl[1] = d->fault;
    put_u16(&pl[2], d->duty);
    put_u32(&pl[4], now_ms);
    put_u16(&pl[8], p ? p->frames_ok : 0u);
    put_u16(&pl[10], p ? p->crc_errors : 0u);
    put_u16(&pl[12], p ? p->framing_errors : 0u);
    put_u16(&pl[14], d->cmd_timeouts);
    pl[16] = d->reset_cause;
    put_u16(&pl[17], d->tx_dropped);
    put_u16(&pl[19], d->rx_errors);
    put_u16(&pl[21], d->duty_b); /* v4 */
    return proto_encode(reply, PROTO_MAX_FRAME, seq, PROTO_REPLY_STATUS, pl, sizeof pl);
}

static size_t reply_ident(const proto_dev_t *d, uint8_t seq, uint8_t *reply)
{
    uint8_t pl[PROTO_IDENT_LEN];
    pl[0] = PROTO_VERSION;
    pl[1] = PROTO_FW_MAJOR;
    pl[2] = PROTO_FW_MINOR;
    pl[3] = PROTO_CHANNELS;
    put_u16(&pl[4], d->timeout_ms);
    put_u16(&pl[6], (uint16_t)DUTY_MAX);
    pl[8] = d->reset_cause;
    put_u32(&pl[9], d->board_id);
    pl[13] = d->fault;
    put_u32(&pl[14], d->session);
    return proto_encode(reply, PROTO_MAX_FRAME, seq, PROTO_REPLY_IDENT, pl, sizeof pl);
}

static size_t reply_error(uint8_t seq, uint8_t code, uint8_t req_type, uint8_t *reply)
{
    uint8_t pl[PROTO_ERROR_LEN] = {code, req_type};
    return proto_encode(reply, PROTO_MAX_FRAME, seq, PROTO_REPLY_ERROR, pl, sizeof pl);
}

/* Payload length each command needs, or -1 for an unknown TYPE. */
static int expected_len(uint8_t type)
{
    switch (type) {
    case PROTO_CMD_HELLO:
    case PROTO_CMD_GET_STATUS:
    case PROTO_CMD_ARM:
    case PROTO_CMD_DISARM:
        return 0;
    case PROTO_CMD_SET_DUTY:
    case PROTO_CMD_SET_TIMEOUT:
        return 2;
    case PROTO_CMD_SET_DUTY2:
        return 4;
#if TEST_HANG
    case PROTO_CMD_TEST_HANG:
        return 0;
#endif
    default:
        return -1;
    }
}

/* Executes a known command of the right length (session and counter already checked). */
static size_t execute(proto_dev_t *d, const proto_parser_t *p, const proto_frame_t *f,
                      uint32_t now_ms, uint8_t *reply, uint8_t *effects)
{
    switch (f->type) {
    case PROTO_CMD_SET_DUTY:    /* channel A; B goes off (a single tendon, as in v3) */
    case PROTO_CMD_SET_DUTY2: { /* v4: both channels at once, or neither */
        uint16_t duty_a = get_u16(&f->payload[PROTO_AUTH_LEN]);
        uint16_t duty_b = f->type == PROTO_CMD_SET_DUTY2
                              ? get_u16(&f->payload[PROTO_AUTH_LEN + 2u])
                              : 0u;
        if (duty_a > PROTO_DUTY_FULL || duty_b > PROTO_DUTY_FULL) {
            return reply_error(f->seq, PROTO_ERR_BAD_ARG, f->type, reply);
        }
        if ((duty_a > 0 || duty_b > 0) && (!d->armed || d->fault != PROTO_FAULT_NONE)) {
            return reply_error(f->seq, PROTO_ERR_NOT_ARMED, f->type, reply);
        }
        /* The ceiling per channel: neither output ever exceeds DUTY_MAX. */
        d->clamped = duty_a > (uint16_t)DUTY_MAX || duty_b > (uint16_t)DUTY_MAX;
        d->pwm_ticks = proto_duty_to_ticks(duty_a); /* <= PROTO_TICKS_MAX */
        d->pwm_ticks_b = proto_duty_to_ticks(duty_b);
        d->duty = proto_ticks_to_duty(d->pwm_ticks); /* what the pins do, never > DUTY_MAX */
        d->duty_b = proto_ticks_to_duty(d->pwm_ticks_b);
        break;
    }

    case PROTO_CMD_GET_STATUS:
        break;

    case PROTO_CMD_ARM:
        d->fault = PROTO_FAULT_NONE;
        d->armed = 1;
        d->clamped = 0;
        d->pwm_ticks = 0;
        d->duty = 0;
        d->pwm_ticks_b = 0;
        d->duty_b = 0;
        break;

    case PROTO_CMD_SET_TIMEOUT: {
        uint16_t t = get_u16(&f->payload[PROTO_AUTH_LEN]);
        if (t < PROTO_TIMEOUT_MIN_MS || t > PROTO_TIMEOUT_MAX_MS) {
            return reply_error(f->seq, PROTO_ERR_BAD_ARG, f->type, reply);
        }
        d->timeout_ms = t;
        break;
    }

    case PROTO_CMD_DISARM: /* an orderly stop; a latched fault stays latched (only ARM clears) */
        d->armed = 0;
        d->pwm_ticks = 0;
        d->duty = 0;
        d->pwm_ticks_b = 0;
        d->duty_b = 0;
        break;

#if TEST_HANG
    case PROTO_CMD_TEST_HANG:
        *effects = PROTO_EFFECT_HANG;
        return 0;
#endif

    default: /* unreachable: expected_len() rejected it */
        return reply_error(f->seq, PROTO_ERR_UNKNOWN_CMD, f->type, reply);
    }
    (void)effects;
    d->last_rx_ms = now_ms; /* an accepted command: the only thing that feeds the watchdog */
    return reply_status(d, p, f->seq, now_ms, reply);
}

size_t proto_handle(proto_dev_t *d, const proto_parser_t *p, const proto_frame_t *f,
                    uint32_t now_ms, uint8_t *reply, uint8_t *effects)
{
    *effects = 0;
    if (f->type & PROTO_REPLY_BIT) {
        return 0; /* a reply TYPE (the parser drops these already): no reply, no effect */
    }
    int want = expected_len(f->type);
    if (want < 0) {
        return reply_error(f->seq, PROTO_ERR_UNKNOWN_CMD, f->type, reply);
    }
    if (f->type == PROTO_CMD_HELLO) {
        if (f->len != 0u) {
            return reply_error(f->seq, PROTO_ERR_BAD_LENGTH, f->type, reply);
        }
        /* A new session: a number this board never used before (the epoch counts boots in
         * EEPROM; the mix is a bijection), so no frame of an earlier session or boot is ever
         * fresh again, and mixed with the board id so that another board's sessions are not
         * this one's.  The output goes off: whoever said HELLO has to ARM knowingly. */
        do {
            d->hellos++;
            if (d->hellos == 0u) {
                d->epoch++;
                d->hellos = 1;
                *effects |= PROTO_EFFECT_SAVE_EPOCH;
            }
            d->session = proto_session(d->board_id, d->epoch, d->hellos);
        } while (d->session == 0u); /* 0 means "no session" (once in 2^32 numbers) */
        d->last_ctr = 0;
        d->armed = 0;
        d->pwm_ticks = 0;
        d->duty = 0;
        d->pwm_ticks_b = 0;
        d->duty_b = 0;
        return reply_ident(d, f->seq, reply);
    }
    if (f->len != (uint8_t)(want + PROTO_AUTH_LEN)) {
        return reply_error(f->seq, PROTO_ERR_BAD_LENGTH, f->type, reply);
    }
    /* Freshness: this session's, with a counter above the last accepted one's (no window: a
     * frame replayed at any distance is refused). */
    if (d->session == 0u || get_u32(f->payload) != d->session) {
        return reply_error(f->seq, PROTO_ERR_BAD_SESSION, f->type, reply);
    }
    uint32_t ctr = get_u32(&f->payload[4]);
    if (ctr <= d->last_ctr) {
        return reply_error(f->seq, PROTO_ERR_STALE, f->type, reply);
    }
    d->last_ctr = ctr;
    return execute(d, p, f, now_ms, reply, effects);
}

uint8_t proto_dev_tick(proto_dev_t *d, uint32_t now_ms)
{
    if (!d->armed || (uint32_t)(now_ms - d->last_rx_ms) <= d->timeout_ms) {
        return 0;
    }
    d->armed = 0;
    d->pwm_ticks = 0;
    d->duty = 0;
    d->pwm_ticks_b = 0;
    d->duty_b = 0;
    d->fault = PROTO_FAULT_COMM_TIMEOUT;
    d->cmd_timeouts++;
    return 1;
}

uint16_t proto_duty_to_ticks(uint16_t duty)
{
    uint32_t ticks = ((uint32_t)duty * PROTO_PWM_STEPS + PROTO_DUTY_FULL / 2u) / PROTO_DUTY_FULL;
    if (ticks > PROTO_TICKS_MAX) {
        ticks = PROTO_TICKS_MAX; /* rounding up past the ceiling: one tick less */
    }
    return (uint16_t)ticks;
}

uint16_t proto_ticks_to_duty(uint16_t ticks)
{
    return (uint16_t)(((uint32_t)ticks * PROTO_DUTY_FULL + PROTO_PWM_STEPS / 2u) /
                      PROTO_PWM_STEPS);
}
