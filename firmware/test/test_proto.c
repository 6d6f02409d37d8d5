/*
 * Host unit tests of proto.c (protocol v2): the shared test vectors (firmware/vectors.txt) plus
 * the parser's resync and timeout rules, the command watchdog and what feeds it, the freshness
 * rule, reply-typed frames, the duty ceiling and PWM quantisation, the board id.
 *
 *   test_proto VECTORS_FILE      exit 0 when every check passed
 *
 * Built three times by the Makefile: the release configuration, DUTY_MAX=6000 TEST_HANG=1, and
 * DUTY_MAX=6005 (a ceiling between two PWM steps).
 */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "../proto.h"
#include "vectors.h"

static int g_checks;
static int g_failures;

static void check(int ok, const char *where, const char *fmt, ...)
{
    g_checks++;
    if (ok) {
        return;
    }
    g_failures++;
    va_list ap;
    va_start(ap, fmt);
    fprintf(stderr, "FAIL %s: ", where);
    vfprintf(stderr, fmt, ap);
    fputc('\n', stderr);
    va_end(ap);
}

/* ---- a collecting receiver ---------------------------------------------------------------- */

#define MAX_GOT 64
typedef struct {
    proto_frame_t f[MAX_GOT];
    int n;
} got_t;

static void collect(void *ctx, const proto_frame_t *f)
{
    got_t *g = ctx;
    if (g->n < MAX_GOT) {
        g->f[g->n] = *f;
    }
    g->n++;
}

static void feed_all(proto_parser_t *p, const uint8_t *b, size_t n, uint32_t now, got_t *g)
{
    for (size_t i = 0; i < n; i++) {
        proto_parser_feed(p, b[i], now, collect, g);
    }
}

static const uint8_t HELLO[] = {0x7e, 0x00, 0x01, 0x01, 0xef, 0x8c};

static int is_hello(const proto_frame_t *f)
{
    return f->type == PROTO_CMD_HELLO && f->seq == 1 && f->len == 0;
}

/* ---- a device: parser + handler, as the firmware wires them --------------------------------- */

typedef struct {
    proto_parser_t p;
    proto_dev_t d;
    uint32_t now;
    uint8_t reply[8][PROTO_MAX_FRAME];
    size_t reply_len[8];
    int nreply;
    uint8_t effects;
    uint32_t session; /* v3: from the last IDENT; mcu_cmd() says HELLO first when 0 */
    uint32_t ctr;
} mcu_t;

static void mcu_on_frame(void *ctx, const proto_frame_t *f)
{
    mcu_t *m = ctx;
    uint8_t buf[PROTO_MAX_FRAME];
    uint8_t eff = 0;
    size_t n = proto_handle(&m->d, &m->p, f, m->now, buf, &eff);
    m->effects |= eff;
    if (n > 0 && m->nreply < 8) {
        memcpy(m->reply[m->nreply], buf, n);
        m->reply_len[m->nreply] = n;
        m->nreply++;
    }
}

#define TEST_BOARD_ID 0x5EED0001u /* the vectors' board (their session numbers depend on it) */

static void mcu_boot(mcu_t *m, uint8_t reset_cause, uint32_t now)
{
    memset(m, 0, sizeof *m);
    proto_parser_init(&m->p);
    proto_dev_init(&m->d, reset_cause, TEST_BOARD_ID, proto_next_epoch(0xFFFFu), now);
    m->now = now;
}

/* Sends bytes at time now; returns the number of replies. */
static int mcu_send(mcu_t *m, const uint8_t *b, size_t n, uint32_t now)
{
    m->now = now;
    m->nreply = 0;
    m->effects = 0;
    proto_dev_tick(&m->d, now);
    for (size_t i = 0; i < n; i++) {
        proto_parser_feed(&m->p, b[i], now, mcu_on_frame, m);
    }
    return m->nreply;
}

static void put_le32(uint8_t *b, uint32_t v)
{
    for (unsigned i = 0; i < 4; i++) {
        b[i] = (uint8_t)(v >> (8u * i));
    }
}

static int mcu_cmd(mcu_t *m, uint8_t type, const uint8_t *pl, uint8_t len, uint32_t now,
                   proto_frame_t *out);

/* Sends one command of the current session (v3: session and the next counter before the
 * arguments pl; HELLO first if there is no session yet); decodes the single reply into *out
 * (1 on success).  A HELLO's IDENT gives the new session. */
static int mcu_cmd(mcu_t *m, uint8_t type, const uint8_t *pl, uint8_t len, uint32_t now,
                   proto_frame_t *out)
{
    static uint8_t seq;
    uint8_t fr[PROTO_MAX_FRAME];
    uint8_t body[PROTO_MAX_PAYLOAD];
    uint8_t blen = len;
    if (type == PROTO_CMD_HELLO || (type & PROTO_REPLY_BIT)) {
        if (len > 0) {
            memcpy(body, pl, len);
        }
    } else {
        if (m->session == 0) {
            proto_frame_t ident;
            if (!mcu_cmd(m, PROTO_CMD_HELLO, NULL, 0, now, &ident)) {
                return 0;
            }
        }
        put_le32(body, m->session);
        put_le32(&body[4], ++m->ctr);
        if (len > 0) {
            memcpy(&body[PROTO_AUTH_LEN], pl, len);
        }
        blen = (uint8_t)(len + PROTO_AUTH_LEN);
    }
    size_t n = proto_encode(fr, sizeof fr, ++seq, type, body, blen);
    if (mcu_send(m, fr, n, now) != 1) {
        return 0;
    }
    proto_parser_t dec;
    got_t g = {0};
    proto_parser_init(&dec);
    dec.accept_replies = 1;
    feed_all(&dec, m->reply[0], m->reply_len[0], now, &g);
    if (g.n != 1 || g.f[0].seq != seq) {
        return 0;
    }
    *out = g.f[0];
    if (type == PROTO_CMD_HELLO && out->type == PROTO_REPLY_IDENT) {
        m->session = 0;
        for (unsigned i = 0; i < 4; i++) {
            m->session |= (uint32_t)out->payload[14 + i] << (8u * i);
        }
        m->ctr = 0;
    }
    return 1;
}

static uint32_t field(const proto_frame_t *f, unsigned off, unsigned size)
{
    uint32_t v = 0;
    for (unsigned i = 0; i < size && off + i < f->len; i++) {
        v |= (uint32_t)f->payload[off + i] << (8u * i);
    }
    return v;
}

static uint8_t u16_byte(uint16_t d, unsigned i)
{
    return (uint8_t)(i == 0 ? d & 0xFFu : d >> 8);
}

static int set_duty(mcu_t *m, uint16_t duty, uint32_t now, proto_frame_t *out)
{
    uint8_t pl[2] = {u16_byte(duty, 0), u16_byte(duty, 1)};
    return mcu_cmd(m, PROTO_CMD_SET_DUTY, pl, 2, now, out);
}

/* v4: SET_DUTY2, both channels in one frame */
static int set_duty2(mcu_t *m, uint16_t a, uint16_t b, uint32_t now, proto_frame_t *out)
{
    uint8_t pl[4] = {u16_byte(a, 0), u16_byte(a, 1), u16_byte(b, 0), u16_byte(b, 1)};
    return mcu_cmd(m, PROTO_CMD_SET_DUTY2, pl, 4, now, out);
}

/* ---- the shared vectors -------------------------------------------------------------------- */

typedef struct {
    const char *name;
    unsigned off, size;
} field_t;

static const field_t IDENT_FIELDS[] = {
    {"protocol_version", 0, 1}, {"fw_major", 1, 1}, {"fw_minor", 2, 1}, {"channels", 3, 1},
    {"timeout_ms", 4, 2},       {"duty_max", 6, 2}, {"reset_cause", 8, 1}, {"board_id", 9, 4},
    {"fault", 13, 1},           {"session", 14, 4}, {NULL, 0, 0}};
static const field_t STATUS_FIELDS[] = {
    {"flags", 0, 1},           {"fault", 1, 1},           {"duty", 2, 2},
    {"uptime_ms", 4, 4},       {"frames_ok", 8, 2},       {"crc_errors", 10, 2},
    {"framing_errors", 12, 2}, {"cmd_timeouts", 14, 2},   {"reset_cause", 16, 1},
    {"tx_dropped", 17, 2},     {"rx_errors", 19, 2},      {"duty_b", 21, 2},
    {NULL, 0, 0}};
static const field_t ERROR_FIELDS[] = {{"code", 0, 1}, {"request_type", 1, 1}, {NULL, 0, 0}};

static void test_frame_vector(const vector_t *v)
{
    char type_s[16], pl_s[80];
    unsigned seq = 0;
    if (sscanf(v->expect, "%15s %u %79s", type_s, &seq, pl_s) != 3) {
        check(0, v->name, "line %d: bad expectation '%s'", v->line, v->expect);
        return;
    }
    unsigned long type = strtoul(type_s, NULL, 0);
    uint8_t pl[PROTO_MAX_PAYLOAD];
    int pl_n = strcmp(pl_s, "-") == 0 ? 0 : hex_decode(pl_s, pl, sizeof pl);
    check(pl_n >= 0, v->name, "line %d: bad payload hex", v->line);
    if (pl_n < 0) {
        return;
    }
    proto_parser_t p;
    got_t g = {0};
    proto_parser_init(&p);
    p.accept_replies = 1; /* decode as the host does; the MCU's parser drops reply TYPEs */
    feed_all(&p, v->bytes, v->nbytes, 0, &g);
    check(g.n == 1, v->name, "decoded %d frames, want 1", g.n);
    proto_parser_t mcu;
    got_t gm = {0};
    proto_parser_init(&mcu);
    feed_all(&mcu, v->bytes, v->nbytes, 0, &gm);
    check(gm.n == (type < 0x80 ? 1 : 0) && mcu.frames_ok == gm.n, v->name,
          "MCU parser: %d frames for TYPE 0x%02lx", gm.n, type);
    if (g.n == 1) {
        check(g.f[0].type == type && g.f[0].seq == seq && g.f[0].len == pl_n &&
                  memcmp(g.f[0].payload, pl, (size_t)pl_n) == 0,
              v->name, "decoded type/seq/payload differ");
    }
    uint8_t enc[PROTO_MAX_FRAME];
    size_t n = proto_encode(enc, sizeof enc, (uint8_t)seq, (uint8_t)type, pl, (uint8_t)pl_n);
    check(n == v->nbytes && memcmp(enc, v->bytes, n) == 0, v->name, "encode differs");
}

static void test_reject_vector(const vector_t *v)
{
    for (int gap = 0; gap < 2; gap++) { /* the valid frame right after, or after a pause */
        proto_parser_t p;
        got_t g = {0};
        proto_parser_init(&p);
        feed_all(&p, v->bytes, v->nbytes, 100, &g);
        check(g.n == 0, v->name, "rejected bytes produced %d frames", g.n);
        if (strcmp(v->expect, "crc") == 0) {
            check(p.crc_errors >= 1, v->name, "no CRC error counted");
        } else if (strcmp(v->expect, "len") == 0) {
            check(p.framing_errors >= 1, v->name, "no framing error counted");
        } else {
            check(strcmp(v->expect, "truncated") == 0, v->name, "unknown reason '%s'",
                  v->expect);
        }
        feed_all(&p, HELLO, sizeof HELLO, gap ? 110 : 100, &g);
        check(g.n == 1 && is_hello(&g.f[0]), v->name,
              "valid frame after the rejected bytes not received (gap %d)", gap);
    }
}

/* Checks "TYPE field=value ..." against a decoded reply. */
static void check_reply(const vector_t *v, const proto_frame_t *r)
{
    char buf[256];
    strcpy(buf, v->expect);
    char *tok = strtok(buf, " ");
    const field_t *fields = NULL;
    uint8_t want_type = 0, want_len = 0;
    if (tok && strcmp(tok, "IDENT") == 0) {
        fields = IDENT_FIELDS, want_type = PROTO_REPLY_IDENT, want_len = PROTO_IDENT_LEN;
    } else if (tok && strcmp(tok, "STATUS") == 0) {
        fields = STATUS_FIELDS, want_type = PROTO_REPLY_STATUS, want_len = PROTO_STATUS_LEN;
    } else if (tok && strcmp(tok, "ERROR") == 0) {
        fields = ERROR_FIELDS, want_type = PROTO_REPLY_ERROR, want_len = PROTO_ERROR_LEN;
    } else {
        check(0, v->name, "line %d: unknown reply type '%s'", v->line, tok ? tok : "");
        return;
    }
    check(r->type == want_type && r->len == want_len, v->name,
          "reply type 0x%02x len %u, want 0x%02x len %u", r->type, r->len, want_type, want_len);
    check(r->seq == v->bytes[2], v->name, "reply SEQ %u, want %u", r->seq, v->bytes[2]);
    while ((tok = strtok(NULL, " ")) != NULL) {
        char *eq = strchr(tok, '=');
        if (eq == NULL) {
            check(0, v->name, "line %d: bad field '%s'", v->line, tok);
            continue;
        }
        *eq = '\0';
        unsigned long want = strtoul(eq + 1, NULL, 0);
        const field_t *fd = fields;
        while (fd->name && strcmp(fd->name, tok) != 0) {
            fd++;
        }
        if (fd->name == NULL) {
            check(0, v->name, "line %d: unknown field '%s'", v->line, tok);
            continue;
        }
        uint32_t got = field(r, fd->off, fd->size);
        check(got == want, v->name, "%s = %lu, want %lu", tok, (unsigned long)got, want);
    }
}

static void test_exchange_vectors(const vector_t *v, int n)
{
    mcu_t m;
    char scenario[64] = "";
    uint32_t now = 0;
    for (int i = 0; i < n; i++) {
        if (strcmp(v[i].kind, "exchange") != 0) {
            continue;
        }
        char sc[64];
        snprintf(sc, sizeof sc, "%s", v[i].name);
        char *dot = strchr(sc, '.');
        if (dot) {
            *dot = '\0';
        }
        if (strcmp(sc, scenario) != 0) { /* each scenario starts on a freshly booted MCU */
            strcpy(scenario, sc);
            now = 0;
            mcu_boot(&m, PROTO_RESET_PORF, now);
        }
        now += 20;
        int nr = mcu_send(&m, v[i].bytes, v[i].nbytes, now);
        if (strcmp(v[i].expect, "NONE") == 0) {
            check(nr == 0, v[i].name, "%d replies, want none", nr);
            continue;
        }
        check(nr == 1, v[i].name, "%d replies, want 1", nr);
        if (nr != 1) {
            continue;
        }
        proto_parser_t dec;
        got_t g = {0};
        proto_parser_init(&dec);
        dec.accept_replies = 1;
        feed_all(&dec, m.reply[0], m.reply_len[0], now, &g);
        check(g.n == 1, v[i].name, "reply does not decode");
        if (g.n == 1) {
            check_reply(&v[i], &g.f[0]);
        }
    }
}

/* ---- unit tests ---------------------------------------------------------------------------- */

static void test_crc(void)
{
    const char *s = "123456789";
    check(proto_crc16((const uint8_t *)s, 9) == 0x29B1, "crc", "check value 0x%04x",
          proto_crc16((const uint8_t *)s, 9));
    check(proto_crc16(NULL, 0) == 0xFFFF, "crc", "empty input");
}

static void test_encode_limits(void)
{
    uint8_t out[64], pl[33] = {0};
    check(proto_encode(out, sizeof out, 0, 1, pl, 33) == 0, "encode", "LEN 33 accepted");
    check(proto_encode(out, 37, 0, 1, pl, 32) == 0, "encode", "short buffer accepted");
    check(proto_encode(out, 38, 0, 1, pl, 32) == 38, "encode", "LEN 32 refused");
}

static void test_resync_inside_broken_frame(void)
{
    /* A false start claiming LEN 5 swallows the beginning of two real frames. */
    uint8_t b[2 + 2 * sizeof HELLO];
    b[0] = 0x7e;
    b[1] = 0x05;
    memcpy(&b[2], HELLO, sizeof HELLO);
    memcpy(&b[2 + sizeof HELLO], HELLO, sizeof HELLO);
    proto_parser_t p;
    got_t g = {0};
    proto_parser_init(&p);
    feed_all(&p, b, sizeof b, 0, &g);
    check(g.n == 2 && is_hello(&g.f[0]) && is_hello(&g.f[1]), "resync", "got %d frames", g.n);
    check(p.crc_errors == 1 && p.frames_ok == 2, "resync", "crc_errors %u frames_ok %u",
          p.crc_errors, p.frames_ok);
}

static void test_len_rejected_at_once(void)
{
    proto_parser_t p;
    got_t g = {0};
    proto_parser_init(&p);
    proto_parser_feed(&p, 0x7e, 0, collect, &g);
    proto_parser_feed(&p, 33, 0, collect, &g);
    check(p.framing_errors == 1 && p.n == 0, "len33", "not rejected on the LEN byte");
    proto_parser_feed(&p, 0x7e, 0, collect, &g); /* LEN 0x7E is > 32 as well */
    proto_parser_feed(&p, 0x7e, 0, collect, &g);
    check(p.framing_errors == 2 && p.n == 1, "len7e", "framing %u n %u", p.framing_errors, p.n);
    feed_all(&p, &HELLO[1], sizeof HELLO - 1, 0, &g);
    check(g.n == 1 && is_hello(&g.f[0]), "len7e", "frame after 7e 7e not found");
}

static void test_interbyte_timeout(void)
{
    proto_parser_t p;
    got_t g = {0};
    proto_parser_init(&p);
    feed_all(&p, HELLO, 3, 1000, &g);
    feed_all(&p, &HELLO[3], 3, 1005, &g); /* a 5 ms gap is allowed */
    check(g.n == 1, "timeout", "5 ms gap dropped the frame");
    feed_all(&p, HELLO, 3, 2000, &g);
    feed_all(&p, &HELLO[3], 3, 2006, &g); /* 6 ms: the half frame is dropped */
    check(g.n == 1 && p.framing_errors == 1, "timeout", "6 ms gap: frames %d framing %u", g.n,
          p.framing_errors);
    feed_all(&p, HELLO, 2, 3000, &g);
    proto_parser_tick(&p, 3005, collect, &g);
    check(p.n == 2, "tick", "tick at 5 ms dropped the half frame");
    proto_parser_tick(&p, 3006, collect, &g);
    check(p.n == 0 && p.framing_errors == 2, "tick", "tick at 6 ms kept the half frame");
    proto_parser_tick(&p, 9000, collect, &g);
    check(p.framing_errors == 2, "tick", "idle parser counted an error");
    feed_all(&p, HELLO, sizeof HELLO, 0xFFFFFFFEu, &g); /* clock wrap inside a frame is fine */
    check(g.n == 2, "tick", "frame across the clock wrap lost");
}

static size_t auth_frame(uint8_t *out, uint8_t seq, uint8_t type, uint32_t session, uint32_t ctr,
                         const uint8_t *pl, uint8_t len);

static void test_command_watchdog(void)
{
    mcu_t m;
    proto_frame_t r;
    mcu_boot(&m, PROTO_RESET_PORF, 0);
    check(proto_dev_tick(&m.d, 100000) == 0, "cmdwd", "tripped while disarmed");
    check(mcu_cmd(&m, PROTO_CMD_ARM, NULL, 0, 100000, &r) && field(&r, 0, 1) == 1, "cmdwd",
          "ARM");
    check(set_duty(&m, 5000, 100010, &r) && field(&r, 2, 2) == 5000, "cmdwd", "SET_DUTY");
    check(proto_dev_tick(&m.d, 100210) == 0 && m.d.duty == 5000, "cmdwd", "tripped at 200 ms");
    check(proto_dev_tick(&m.d, 100211) == 1, "cmdwd", "not tripped at 201 ms");
    check(m.d.duty == 0 && !m.d.armed && m.d.fault == PROTO_FAULT_COMM_TIMEOUT &&
              m.d.cmd_timeouts == 1,
          "cmdwd", "state after the trip");
    check(proto_dev_tick(&m.d, 100500) == 0 && m.d.cmd_timeouts == 1, "cmdwd", "tripped twice");
    check(set_duty(&m, 5000, 100520, &r) && r.type == PROTO_REPLY_ERROR &&
              field(&r, 0, 1) == PROTO_ERR_NOT_ARMED,
          "cmdwd", "SET_DUTY after the trip not refused");
    check(mcu_cmd(&m, PROTO_CMD_GET_STATUS, NULL, 0, 100530, &r) && field(&r, 0, 1) == 2 &&
              field(&r, 1, 1) == 1 && field(&r, 14, 2) == 1,
          "cmdwd", "STATUS after the trip: flags FAULT, fault COMM_TIMEOUT, cmd_timeouts 1");
    check(mcu_cmd(&m, PROTO_CMD_ARM, NULL, 0, 100540, &r) && field(&r, 0, 1) == 1 &&
              field(&r, 1, 1) == 0,
          "cmdwd", "ARM clears the fault");
    check(set_duty(&m, 5000, 100550, &r) && field(&r, 2, 2) == 5000, "cmdwd", "duty after ARM");
    /* v2: only an accepted command feeds the watchdog.  A frame answered by ERROR does not. */
    uint8_t unknown[PROTO_MAX_FRAME];
    size_t n = proto_encode(unknown, sizeof unknown, 9, 0x33, NULL, 0);
    mcu_send(&m, unknown, n, 100700);
    check(proto_dev_tick(&m.d, 100750) == 0 && proto_dev_tick(&m.d, 100751) == 1, "cmdwd",
          "ERROR-answered frame fed the watchdog");
    mcu_boot(&m, PROTO_RESET_PORF, 0);
    mcu_cmd(&m, PROTO_CMD_ARM, NULL, 0, 10, &r);
    mcu_send(&m, unknown, n, 200); /* UNKNOWN_CMD */
    uint8_t badlen[PROTO_MAX_FRAME], pl1[1] = {0};
    mcu_send(&m, badlen, proto_encode(badlen, sizeof badlen, 20, PROTO_CMD_ARM, pl1, 1), 201);
    set_duty(&m, 10001, 202, &r); /* BAD_ARG */
    check(r.type == PROTO_REPLY_ERROR, "cmdwd", "10001 not refused");
    check(proto_dev_tick(&m.d, 211) == 1, "cmdwd", "UNKNOWN/BAD_LENGTH/BAD_ARG fed it");
    /* NOT_ARMED and STALE do not feed it either; a bad-CRC frame neither. */
    mcu_boot(&m, PROTO_RESET_PORF, 0);
    mcu_cmd(&m, PROTO_CMD_ARM, NULL, 0, 10, &r);
    uint8_t dup[PROTO_MAX_FRAME];
    size_t dn = auth_frame(dup, r.seq, PROTO_CMD_GET_STATUS, m.session, m.ctr, NULL, 0);
    check(mcu_send(&m, dup, dn, 200) == 1 && m.reply[0][3] == PROTO_REPLY_ERROR &&
              m.reply[0][4] == PROTO_ERR_STALE,
          "cmdwd", "duplicate SEQ not STALE");
    unknown[n - 1] ^= 1;
    mcu_send(&m, unknown, n, 205);
    check(proto_dev_tick(&m.d, 211) == 1, "cmdwd", "STALE or bad-CRC frame fed the watchdog");
    check(set_duty(&m, 100, 220, &r) && field(&r, 0, 1) == PROTO_ERR_NOT_ARMED, "cmdwd",
          "NOT_ARMED");
    check(mcu_cmd(&m, PROTO_CMD_GET_STATUS, NULL, 0, 230, &r) && field(&r, 1, 1) == 1, "cmdwd",
          "COMM_TIMEOUT latched");
    /* A reply-typed frame (an echo) feeds nothing, gets nothing, counts nowhere. */
    mcu_boot(&m, PROTO_RESET_PORF, 0);
    mcu_cmd(&m, PROTO_CMD_ARM, NULL, 0, 10, &r);
    uint8_t echo[PROTO_MAX_FRAME];
    size_t en = proto_encode(echo, sizeof echo, r.seq, PROTO_REPLY_STATUS, r.payload, r.len);
    uint16_t ok_before = m.p.frames_ok;
    for (uint32_t t = 20; t <= 400; t += 10) {
        check(mcu_send(&m, echo, en, t) == 0, "echo", "a reply to an echoed STATUS");
        proto_dev_tick(&m.d, t);
    }
    check(!m.d.armed && m.d.fault == PROTO_FAULT_COMM_TIMEOUT && m.d.cmd_timeouts == 1, "echo",
          "an echoing line kept the MCU armed");
    check(m.p.frames_ok == ok_before && m.p.crc_errors == 0, "echo", "echoes were counted");
    /* SET_TIMEOUT bounds */
    mcu_boot(&m, PROTO_RESET_PORF, 0);
    const uint16_t tv[] = {19, 20, 2000, 2001, 0, 65535};
    const int ok[] = {0, 1, 1, 0, 0, 0};
    for (unsigned i = 0; i < 6; i++) {
        uint8_t pl[2] = {u16_byte(tv[i], 0), u16_byte(tv[i], 1)};
        int got = mcu_cmd(&m, PROTO_CMD_SET_TIMEOUT, pl, 2, 10 + i, &r);
        check(got && (r.type == PROTO_REPLY_STATUS) == ok[i], "set_timeout", "value %u", tv[i]);
    }
    check(m.d.timeout_ms == 2000, "set_timeout", "timeout %u", m.d.timeout_ms);
    mcu_cmd(&m, PROTO_CMD_ARM, NULL, 0, 1000, &r);
    check(proto_dev_tick(&m.d, 3000) == 0 && proto_dev_tick(&m.d, 3001) == 1, "set_timeout",
          "2000 ms period not applied");
}

static void test_disarm_keeps_fault_arm_clears(void)
{
    mcu_t m;
    proto_frame_t r;
    mcu_boot(&m, PROTO_RESET_PORF, 0);
    mcu_cmd(&m, PROTO_CMD_ARM, NULL, 0, 0, &r);
    proto_dev_tick(&m.d, 1000); /* COMM_TIMEOUT */
    check(mcu_cmd(&m, PROTO_CMD_DISARM, NULL, 0, 1001, &r) && field(&r, 1, 1) == 1 &&
              field(&r, 0, 1) == PROTO_FLAG_FAULT,
          "disarm", "DISARM cleared the latched fault");
    check(mcu_cmd(&m, PROTO_CMD_ARM, NULL, 0, 1002, &r) && field(&r, 1, 1) == 0 &&
              field(&r, 0, 1) == PROTO_FLAG_ARMED,
          "disarm", "ARM did not clear the fault");
}

/* A command frame of session `session` with counter `ctr` (the arguments after them). */
static size_t auth_frame(uint8_t *out, uint8_t seq, uint8_t type, uint32_t session, uint32_t ctr,
                         const uint8_t *pl, uint8_t len)
{
    uint8_t body[PROTO_MAX_PAYLOAD];
    put_le32(body, session);
    put_le32(&body[4], ctr);
    if (len > 0) {
        memcpy(&body[PROTO_AUTH_LEN], pl, len);
    }
    return proto_encode(out, PROTO_MAX_FRAME, seq, type, body, (uint8_t)(len + PROTO_AUTH_LEN));
}

static int reply_error_code(const mcu_t *m)
{
    return m->nreply == 1 && m->reply[0][3] == PROTO_REPLY_ERROR ? m->reply[0][4] : 0;
}

static void test_freshness(void)
{
    mcu_t m;
    proto_frame_t r;
    uint8_t fr[PROTO_MAX_FRAME];
    /* v3: within a session a counter is fresh only above the last accepted one, at any
     * distance (no window that wraps or reopens) */
    const uint32_t base[] = {1, 200, 65536, 0x7FFFFFFFu, 0xFFFFFF00u};
    const int64_t delta[] = {0, 1, 2, 127, 128, 129, 255, 256, 65535, 0x7FFFFFFF, -1, -127,
                             -128, -129, -255, -256, -65536, -1000000};
    for (unsigned b = 0; b < sizeof base / sizeof base[0]; b++) {
        for (unsigned k = 0; k < sizeof delta / sizeof delta[0]; k++) {
            int64_t c = (int64_t)base[b] + delta[k];
            if (c <= 0 || c > 0xFFFFFFFFll) {
                continue;
            }
            mcu_boot(&m, PROTO_RESET_PORF, 0);
            mcu_cmd(&m, PROTO_CMD_HELLO, NULL, 0, 1, &r);
            mcu_send(&m, fr, auth_frame(fr, 1, PROTO_CMD_GET_STATUS, m.session, base[b], NULL, 0),
                     2);
            check(reply_error_code(&m) == 0, "fresh", "base %u refused", base[b]);
            mcu_send(&m, fr,
                     auth_frame(fr, 2, PROTO_CMD_GET_STATUS, m.session, (uint32_t)c, NULL, 0), 3);
            int stale = reply_error_code(&m) == PROTO_ERR_STALE;
            check(stale == (delta[k] <= 0), "fresh", "base %u delta %lld: stale %d", base[b],
                  (long long)delta[k], stale);
        }
    }
    /* a SET_DUTY replayed 1..1000 commands later is never applied */
    mcu_boot(&m, PROTO_RESET_PORF, 0);
    mcu_cmd(&m, PROTO_CMD_ARM, NULL, 0, 1, &r);
    uint8_t pl[2] = {0x88, 0x13}; /* 5000 */
    uint8_t old5000[PROTO_MAX_FRAME];
    size_t n5000 = auth_frame(old5000, 7, PROTO_CMD_SET_DUTY, m.session, ++m.ctr, pl, 2);
    mcu_send(&m, old5000, n5000, 2);
    check(m.d.duty == 5000, "fresh", "5000 not applied");
    for (unsigned i = 1; i <= 1000; i++) {
        set_duty(&m, 2500, 3, &r);
        if (i == 1 || i == 127 || i == 128 || i == 129 || i == 255 || i == 256 || i == 1000) {
            mcu_send(&m, old5000, n5000, 3);
            check(m.d.duty == 2500 && reply_error_code(&m) == PROTO_ERR_STALE, "fresh",
                  "replayed %u commands later: applied", i);
        }
    }
    /* HELLO begins a new session: disarmed, duty 0, and no frame of the old one is taken */
    uint32_t old_session = m.session;
    check(mcu_cmd(&m, PROTO_CMD_HELLO, NULL, 0, 5, &r) && r.type == PROTO_REPLY_IDENT &&
              m.session != old_session && m.session == proto_session(TEST_BOARD_ID, 0, 2),
          "fresh", "HELLO: session %u after %u", m.session, old_session);
    check(!m.d.armed && m.d.duty == 0 && m.d.pwm_ticks == 0, "fresh", "HELLO left it armed");
    mcu_send(&m, old5000, n5000, 6);
    check(m.d.duty == 0 && reply_error_code(&m) == PROTO_ERR_BAD_SESSION, "fresh",
          "an old session's SET_DUTY after HELLO");
    uint8_t arm[PROTO_MAX_FRAME];
    size_t an = auth_frame(arm, 8, PROTO_CMD_ARM, old_session, 0xFFFFFFFFu, NULL, 0);
    mcu_send(&m, arm, an, 7);
    check(!m.d.armed && reply_error_code(&m) == PROTO_ERR_BAD_SESSION, "fresh",
          "an old session's ARM after HELLO");
    /* no command before the first HELLO; session 0 is never one */
    mcu_boot(&m, PROTO_RESET_PORF, 0);
    mcu_send(&m, arm, auth_frame(arm, 9, PROTO_CMD_ARM, 0, 1, NULL, 0), 1);
    check(!m.d.armed && reply_error_code(&m) == PROTO_ERR_BAD_SESSION, "fresh",
          "ARM before any HELLO");
    /* sessions never repeat on a board: 65535 per epoch, then the epoch goes up (stored) */
    mcu_boot(&m, PROTO_RESET_PORF, 0);
    uint32_t last = 0;
    int rising = 1, saved = 0;
    for (uint32_t i = 0; i < 70000u; i++) {
        mcu_send(&m, fr, proto_encode(fr, sizeof fr, 1, PROTO_CMD_HELLO, NULL, 0), 1);
        rising &= m.d.session != last && m.d.session != 0 &&
                  m.d.session == proto_session(TEST_BOARD_ID, m.d.epoch, m.d.hellos);
        last = m.d.session;
        saved += (m.effects & PROTO_EFFECT_SAVE_EPOCH) != 0;
    }
    check(rising && saved == 1 && m.d.epoch == 1, "fresh",
          "sessions new %d, epoch saved %d times, epoch %u", rising, saved, m.d.epoch);
    check(proto_next_epoch(0xFFFFu) == 0 && proto_next_epoch(41) == 42, "fresh", "next epoch");
    /* sessions of one board differ (the mix is a bijection), and two boards' first ones */
    int distinct = 1;
    uint32_t prev[16];
    for (unsigned i = 0; i < 16; i++) {
        prev[i] = proto_session(TEST_BOARD_ID, (uint16_t)(i / 4), (uint16_t)(i % 4 + 1));
        for (unsigned k = 0; k < i; k++) {
            distinct &= prev[k] != prev[i];
        }
    }
    check(distinct && proto_session(1, 0, 1) != proto_session(2, 0, 1), "fresh",
          "sessions repeat");
}

static void test_brownout_boot(void)
{
    mcu_t m;
    proto_frame_t r;
    mcu_boot(&m, PROTO_RESET_BORF, 0);
    check(m.d.fault == PROTO_FAULT_BROWNOUT, "brownout", "fault %u after BORF", m.d.fault);
    mcu_boot(&m, PROTO_RESET_BORF | PROTO_RESET_WDRF, 0);
    check(m.d.fault == PROTO_FAULT_BROWNOUT, "brownout", "BORF+WDRF: fault %u", m.d.fault);
    check(mcu_cmd(&m, PROTO_CMD_HELLO, NULL, 0, 1, &r) && field(&r, 13, 1) == PROTO_FAULT_BROWNOUT,
          "brownout", "IDENT does not report it");
    check(set_duty(&m, 100, 2, &r) && field(&r, 0, 1) == PROTO_ERR_NOT_ARMED, "brownout",
          "duty before ARM");
    check(mcu_cmd(&m, PROTO_CMD_HELLO, NULL, 0, 3, &r) && field(&r, 13, 1) == PROTO_FAULT_BROWNOUT,
          "brownout", "HELLO cleared it");
    check(mcu_cmd(&m, PROTO_CMD_ARM, NULL, 0, 4, &r) && field(&r, 1, 1) == 0, "brownout",
          "ARM did not clear it");
}

static void test_timeout_rescans_false_start(void)
{
    /* A false start claiming LEN 20 swallows a whole HELLO; after the gap it must be found. */
    uint8_t b[2 + sizeof HELLO + 3];
    b[0] = 0x7e;
    b[1] = 20;
    memcpy(&b[2], HELLO, sizeof HELLO);
    memcpy(&b[2 + sizeof HELLO], HELLO, 3); /* and a half frame behind it */
    proto_parser_t p;
    got_t g = {0};
    proto_parser_init(&p);
    feed_all(&p, b, sizeof b, 500, &g);
    check(g.n == 0, "rescan", "frame before the timeout");
    proto_parser_tick(&p, 505, collect, &g);
    check(g.n == 0 && p.n == sizeof b, "rescan", "dropped at 5 ms");
    proto_parser_tick(&p, 506, collect, &g);
    check(g.n == 1 && is_hello(&g.f[0]), "rescan", "queued HELLO lost: %d frames", g.n);
    check(p.n == 0 && p.framing_errors == 2, "rescan", "n %u framing %u (want 0, 2)", p.n,
          p.framing_errors);
    /* the same when the timeout is found by the next byte rather than a tick */
    proto_parser_init(&p);
    g.n = 0;
    feed_all(&p, b, 2 + sizeof HELLO, 500, &g);
    feed_all(&p, HELLO, sizeof HELLO, 520, &g);
    check(g.n == 2 && p.framing_errors == 1, "rescan", "via feed: %d frames, framing %u", g.n,
          p.framing_errors);
}

static void test_board_id(void)
{
    check(proto_board_id(0xCAFEF00Du, 1) == 0xCAFEF00Du, "board_id", "stored id not kept");
    uint32_t seen[64];
    for (uint32_t e = 0; e < 64; e++) {
        uint32_t a = proto_board_id(0xFFFFFFFFu, e), b = proto_board_id(0, e);
        check(a == b && a != 0 && a != 0xFFFFFFFFu, "board_id", "entropy %u -> 0x%08x", e, a);
        seen[e] = a;
        for (uint32_t k = 0; k < e; k++) {
            check(seen[k] != a, "board_id", "entropy %u and %u give one id", k, e);
        }
    }
    mcu_t m;
    proto_frame_t r;
    mcu_boot(&m, PROTO_RESET_PORF, 0);
    check(mcu_cmd(&m, PROTO_CMD_HELLO, NULL, 0, 1, &r) && r.len == PROTO_IDENT_LEN &&
              field(&r, 9, 4) == TEST_BOARD_ID && field(&r, 0, 1) == PROTO_VERSION,
          "board_id", "IDENT: len %u board_id 0x%08x", r.len, (unsigned)field(&r, 9, 4));
    m.d.tx_dropped = 513;
    m.d.rx_errors = 7;
    check(mcu_cmd(&m, PROTO_CMD_GET_STATUS, NULL, 0, 2, &r) && r.len == PROTO_STATUS_LEN &&
              field(&r, 17, 2) == 513 && field(&r, 19, 2) == 7,
          "status", "tx_dropped/rx_errors not reported");
}

static void test_watchdog_reset_boot(void)
{
    mcu_t m;
    proto_frame_t r;
    mcu_boot(&m, PROTO_RESET_WDRF, 0);
    check(mcu_cmd(&m, PROTO_CMD_HELLO, NULL, 0, 1, &r) && field(&r, 8, 1) == PROTO_RESET_WDRF,
          "wdrf", "IDENT reset_cause");
    check(mcu_cmd(&m, PROTO_CMD_GET_STATUS, NULL, 0, 2, &r) && field(&r, 1, 1) == 2 &&
              field(&r, 0, 1) == PROTO_FLAG_FAULT && field(&r, 16, 1) == PROTO_RESET_WDRF,
          "wdrf", "WATCHDOG_RESET latched at boot");
    check(set_duty(&m, 100, 3, &r) && r.type == PROTO_REPLY_ERROR &&
              field(&r, 0, 1) == PROTO_ERR_NOT_ARMED,
          "wdrf", "duty accepted after a watchdog reset");
    check(mcu_cmd(&m, PROTO_CMD_ARM, NULL, 0, 4, &r) && field(&r, 1, 1) == 0, "wdrf", "ARM");
    check(set_duty(&m, 100, 5, &r) && field(&r, 2, 2) == proto_ticks_to_duty(10), "wdrf",
          "duty after ARM");
}

/* v4: the pair.  Both channels follow the rules of SET_DUTY, each with its own ceiling; every
 * way to off (watchdog, DISARM, HELLO, ARM) turns both off; SET_DUTY drives A and zeroes B. */
static void test_pair(void)
{
    mcu_t m;
    proto_frame_t r;
    uint16_t ceiling = proto_ticks_to_duty(PROTO_TICKS_MAX);
    mcu_boot(&m, PROTO_RESET_PORF, 0);
    check(set_duty2(&m, 0, 100, 1, &r) && field(&r, 0, 1) == PROTO_ERR_NOT_ARMED &&
              m.d.pwm_ticks_b == 0,
          "pair", "B on while disarmed");
    check(set_duty2(&m, 0, 0, 1, &r) && r.type == PROTO_REPLY_STATUS && r.len == PROTO_STATUS_LEN,
          "pair", "0, 0 disarmed refused");
    mcu_cmd(&m, PROTO_CMD_ARM, NULL, 0, 2, &r);
    check(set_duty2(&m, 2500, 1250, 3, &r) && field(&r, 2, 2) == 2500 &&
              field(&r, 21, 2) == 1250 && m.d.pwm_ticks == 256 && m.d.pwm_ticks_b == 128,
          "pair", "2500/1250 applied %u/%u", (unsigned)field(&r, 2, 2),
          (unsigned)field(&r, 21, 2));
    /* the ceiling on each channel, alone and both at once */
    check(set_duty2(&m, 10000, 10000, 4, &r) && field(&r, 2, 2) == ceiling &&
              field(&r, 21, 2) == ceiling && m.d.pwm_ticks == PROTO_TICKS_MAX &&
              m.d.pwm_ticks_b == PROTO_TICKS_MAX &&
              ((field(&r, 0, 1) & PROTO_FLAG_CLAMPED) != 0) == (DUTY_MAX < 10000),
          "pair", "both at full: %u/%u, ceiling %u", (unsigned)field(&r, 2, 2),
          (unsigned)field(&r, 21, 2), ceiling);
    check(set_duty2(&m, 100, 10000, 5, &r) && field(&r, 21, 2) == ceiling &&
              m.d.pwm_ticks_b <= PROTO_TICKS_MAX && field(&r, 21, 2) <= DUTY_MAX &&
              ((field(&r, 0, 1) & PROTO_FLAG_CLAMPED) != 0) == (DUTY_MAX < 10000),
          "pair", "B at full: %u", (unsigned)field(&r, 21, 2));
    check(set_duty2(&m, 10000, 100, 5, &r) && field(&r, 2, 2) == ceiling &&
              ((field(&r, 0, 1) & PROTO_FLAG_CLAMPED) != 0) == (DUTY_MAX < 10000),
          "pair", "A at full: %u", (unsigned)field(&r, 2, 2));
    check(set_duty2(&m, 1000, 10001, 6, &r) && field(&r, 0, 1) == PROTO_ERR_BAD_ARG &&
              m.d.duty == ceiling && m.d.pwm_ticks_b == proto_duty_to_ticks(100),
          "pair", "B 10001 not refused or changed an output");
    check(set_duty2(&m, 65535, 0, 6, &r) && field(&r, 0, 1) == PROTO_ERR_BAD_ARG, "pair",
          "A 65535 not refused");
    check(set_duty2(&m, 4, 5, 7, &r) && field(&r, 2, 2) == 0 && field(&r, 21, 2) == 10 &&
              field(&r, 0, 1) == PROTO_FLAG_ARMED,
          "pair", "quantisation per channel, CLAMPED cleared");
    /* SET_DUTY (one channel) drives A and turns B off, as a v3 host expects */
    set_duty2(&m, 1250, 2500, 8, &r);
    check(set_duty(&m, 3000, 9, &r) && field(&r, 2, 2) == 2998 && field(&r, 21, 2) == 0 &&
              m.d.pwm_ticks_b == 0,
          "pair", "SET_DUTY left B at %u", (unsigned)field(&r, 21, 2));
    /* every way to off turns both off */
    set_duty2(&m, 1250, 2500, 10, &r);
    mcu_cmd(&m, PROTO_CMD_DISARM, NULL, 0, 11, &r);
    check(field(&r, 2, 2) == 0 && field(&r, 21, 2) == 0 && m.d.pwm_ticks_b == 0, "pair",
          "DISARM left B on");
    mcu_cmd(&m, PROTO_CMD_ARM, NULL, 0, 12, &r);
    set_duty2(&m, 1250, 2500, 13, &r);
    mcu_cmd(&m, PROTO_CMD_ARM, NULL, 0, 14, &r);
    check(field(&r, 21, 2) == 0 && m.d.pwm_ticks_b == 0, "pair", "ARM left B on");
    set_duty2(&m, 1250, 2500, 15, &r);
    proto_frame_t ident;
    mcu_cmd(&m, PROTO_CMD_HELLO, NULL, 0, 16, &ident);
    check(!m.d.armed && m.d.pwm_ticks == 0 && m.d.pwm_ticks_b == 0 && m.d.duty_b == 0, "pair",
          "HELLO left B on");
    check(field(&ident, 0, 1) == 4 && field(&ident, 3, 1) == 2, "pair", "IDENT v%u, %u channels",
          (unsigned)field(&ident, 0, 1), (unsigned)field(&ident, 3, 1));
    /* the command watchdog turns both off */
    mcu_cmd(&m, PROTO_CMD_ARM, NULL, 0, 1000, &r);
    check(set_duty2(&m, 0, 5000, 1010, &r) && field(&r, 21, 2) == 5000, "pair", "B 5000");
    check(proto_dev_tick(&m.d, 1210) == 0 && m.d.pwm_ticks_b == 512, "pair", "tripped early");
    check(proto_dev_tick(&m.d, 1211) == 1 && m.d.pwm_ticks == 0 && m.d.pwm_ticks_b == 0 &&
              m.d.duty_b == 0 && m.d.fault == PROTO_FAULT_COMM_TIMEOUT,
          "pair", "watchdog left B on");
    check(set_duty2(&m, 0, 100, 1220, &r) && field(&r, 0, 1) == PROTO_ERR_NOT_ARMED, "pair",
          "B accepted after the trip");
    /* SET_DUTY2 feeds the watchdog like SET_DUTY; a refused one does not */
    mcu_cmd(&m, PROTO_CMD_ARM, NULL, 0, 2000, &r);
    set_duty2(&m, 100, 100, 2150, &r);
    check(proto_dev_tick(&m.d, 2300) == 0, "pair", "SET_DUTY2 did not feed the watchdog");
    set_duty2(&m, 100, 10001, 2340, &r); /* BAD_ARG */
    check(proto_dev_tick(&m.d, 2351) == 1, "pair", "a refused SET_DUTY2 fed the watchdog");
    /* the freshness rule holds for SET_DUTY2 */
    mcu_cmd(&m, PROTO_CMD_ARM, NULL, 0, 3000, &r);
    uint8_t fr2[PROTO_MAX_FRAME];
    uint8_t args[4] = {0x10, 0x27, 0x10, 0x27}; /* 10000, 10000 */
    size_t n2 = auth_frame(fr2, 77, PROTO_CMD_SET_DUTY2, m.session, m.ctr, args, 4);
    mcu_send(&m, fr2, n2, 3001);
    check(m.d.pwm_ticks_b == 0 && reply_error_code(&m) == PROTO_ERR_STALE, "pair",
          "a replayed counter drove B");
    n2 = auth_frame(fr2, 78, PROTO_CMD_SET_DUTY2, m.session ^ 1u, m.ctr + 1u, args, 4);
    mcu_send(&m, fr2, n2, 3002);
    check(m.d.pwm_ticks_b == 0 && reply_error_code(&m) == PROTO_ERR_BAD_SESSION, "pair",
          "another session drove B");
    n2 = auth_frame(fr2, 79, PROTO_CMD_SET_DUTY2, m.session, m.ctr + 1u, args, 2);
    mcu_send(&m, fr2, n2, 3003);
    check(m.d.pwm_ticks_b == 0 && reply_error_code(&m) == PROTO_ERR_BAD_LENGTH, "pair",
          "SET_DUTY2 of LEN 10 not refused");
}

static void test_duty_rules(void)
{
    mcu_t m;
    proto_frame_t r;
    mcu_boot(&m, PROTO_RESET_PORF, 0);
    mcu_cmd(&m, PROTO_CMD_ARM, NULL, 0, 1, &r);
    check(set_duty(&m, 10000, 2, &r) && r.type == PROTO_REPLY_STATUS, "duty", "10000 refused");
    /* the ceiling's applied duty: the most 1/1024 steps not above DUTY_MAX */
    uint16_t want_ticks = (uint16_t)((uint32_t)DUTY_MAX * 1024u / 10000u);
    uint16_t want = (uint16_t)(((uint32_t)want_ticks * 10000u + 512u) / 1024u);
    check(field(&r, 2, 2) == want && m.d.duty == want && m.d.pwm_ticks == want_ticks &&
              want <= DUTY_MAX,
          "duty", "applied %u (ticks %u), want %u", (unsigned)field(&r, 2, 2), m.d.pwm_ticks,
          want);
    /* just below the ceiling: rounding up must not pass it */
    check(set_duty(&m, (uint16_t)DUTY_MAX, 2, &r) && field(&r, 2, 2) <= DUTY_MAX &&
              (field(&r, 0, 1) & PROTO_FLAG_CLAMPED) == 0,
          "duty", "SET_DUTY DUTY_MAX applied %u", (unsigned)field(&r, 2, 2));
    check(set_duty(&m, 10000, 2, &r), "duty", "10000 again");
    check(((field(&r, 0, 1) & PROTO_FLAG_CLAMPED) != 0) == (DUTY_MAX < 10000), "duty",
          "CLAMPED flag %u with DUTY_MAX %u", (unsigned)field(&r, 0, 1), DUTY_MAX);
    check(set_duty(&m, 10001, 3, &r) && field(&r, 0, 1) == PROTO_ERR_BAD_ARG && m.d.duty == want,
          "duty", "10001 not refused or changed the output");
    check(set_duty(&m, 1000, 4, &r) && field(&r, 0, 1) == PROTO_FLAG_ARMED &&
              field(&r, 2, 2) == proto_ticks_to_duty(proto_duty_to_ticks(1000)),
          "duty", "CLAMPED not cleared by an in-range duty");
    check(set_duty(&m, 0, 5, &r) && field(&r, 2, 2) == 0, "duty", "0");
    check(set_duty(&m, 4, 5, &r) && field(&r, 2, 2) == 0 && m.d.pwm_ticks == 0, "duty",
          "SET_DUTY 4 must round to off, STATUS %u", (unsigned)field(&r, 2, 2));
    check(set_duty(&m, 5, 5, &r) && field(&r, 2, 2) == 10 && m.d.pwm_ticks == 1, "duty",
          "SET_DUTY 5 -> one tick, STATUS %u", (unsigned)field(&r, 2, 2));
#if DUTY_MAX < 10000
    check(set_duty(&m, 10000, 5, &r) && (field(&r, 0, 1) & PROTO_FLAG_CLAMPED), "duty", "clamp");
    check(mcu_cmd(&m, PROTO_CMD_ARM, NULL, 0, 5, &r) && field(&r, 0, 1) == PROTO_FLAG_ARMED, "duty",
          "ARM did not clear CLAMPED");
#endif
    mcu_cmd(&m, PROTO_CMD_DISARM, NULL, 0, 6, &r);
    check(field(&r, 0, 1) == 0 && field(&r, 1, 1) == 0, "duty", "DISARM latched a fault");
    check(set_duty(&m, 0, 7, &r) && r.type == PROTO_REPLY_STATUS, "duty", "0 disarmed refused");
    /* STATUS counters come from the parser */
    uint8_t bad[] = {0x7e, 0x00, 0x01, 0x01, 0xef, 0x8d, 0x7e, 0x40};
    mcu_send(&m, bad, sizeof bad, 8);
    uint16_t ok_before = m.p.frames_ok;
    int got = mcu_cmd(&m, PROTO_CMD_GET_STATUS, NULL, 0, 1234, &r);
    check(got && field(&r, 10, 2) == 1 && field(&r, 12, 2) == 1 && field(&r, 4, 4) == 1234 &&
              field(&r, 8, 2) == ok_before + 1u, /* this request included */
          "status", "counters crc %u framing %u uptime %u frames_ok %u",
          (unsigned)field(&r, 10, 2), (unsigned)field(&r, 12, 2), (unsigned)field(&r, 4, 4),
          (unsigned)field(&r, 8, 2));
}

static void test_test_hang(void)
{
    mcu_t m;
    proto_frame_t r;
    mcu_boot(&m, PROTO_RESET_PORF, 0);
    mcu_cmd(&m, PROTO_CMD_HELLO, NULL, 0, 1, &r);
    uint8_t fr[PROTO_MAX_FRAME];
    size_t n = auth_frame(fr, 1, PROTO_CMD_TEST_HANG, m.session, 1, NULL, 0);
    int nr = mcu_send(&m, fr, n, 1);
#if TEST_HANG
    check(nr == 0 && m.effects == PROTO_EFFECT_HANG, "test_hang", "test build: no hang effect");
#else
    check(nr == 1 && m.effects == 0 && m.reply[0][3] == PROTO_REPLY_ERROR &&
              m.reply[0][4] == PROTO_ERR_UNKNOWN_CMD,
          "test_hang", "normal build did not answer UNKNOWN_CMD");
#endif
}

static void test_duty_to_ticks(void)
{
    check(proto_duty_to_ticks(0) == 0 && proto_duty_to_ticks(4) == 0, "ticks", "0..4 not off");
    check(proto_duty_to_ticks(5) == 1, "ticks", "5 -> %u", proto_duty_to_ticks(5));
    check(proto_duty_to_ticks(5000) == (DUTY_MAX >= 5000 ? 512 : PROTO_TICKS_MAX), "ticks",
          "5000 -> %u", proto_duty_to_ticks(5000));
    check(proto_ticks_to_duty(1024) == 10000 && proto_ticks_to_duty(0) == 0, "ticks", "ends");
    uint16_t prev = 0;
    for (uint32_t d = 0; d <= DUTY_MAX; d++) {
        uint16_t t = proto_duty_to_ticks((uint16_t)d);
        uint16_t applied = proto_ticks_to_duty(t);
        int32_t err = (int32_t)applied - (int32_t)d;
        /* within half a step (4.9 in 0.01 %) of the command, except where the ceiling cut it */
        int cut = t == PROTO_TICKS_MAX && d > applied;
        if (t < prev || t > PROTO_TICKS_MAX || applied > DUTY_MAX ||
            (!cut && (err > 5 || err < -5)) || (cut && d - applied > 10)) {
            check(0, "ticks", "duty %u -> ticks %u (applied %u)", d, t, applied);
            break;
        }
        prev = t;
    }
}

int main(int argc, char **argv)
{
    if (argc != 2) {
        fprintf(stderr, "usage: %s VECTORS_FILE\n", argv[0]);
        return 2;
    }
    static vector_t v[VEC_MAX];
    int n = vectors_load(argv[1], v, VEC_MAX);
    if (n <= 0) {
        fprintf(stderr, "%s: no vectors\n", argv[1]);
        return 2;
    }
    int counts[3] = {0, 0, 0};
    for (int i = 0; i < n; i++) {
        if (strcmp(v[i].kind, "frame") == 0) {
            test_frame_vector(&v[i]);
            counts[0]++;
        } else if (strcmp(v[i].kind, "reject") == 0) {
            test_reject_vector(&v[i]);
            counts[1]++;
        } else if (strcmp(v[i].kind, "exchange") == 0) {
            counts[2]++;
        } else {
            check(0, v[i].name, "line %d: unknown kind '%s'", v[i].line, v[i].kind);
        }
    }
    test_exchange_vectors(v, n);
    test_crc();
    test_encode_limits();
    test_resync_inside_broken_frame();
    test_len_rejected_at_once();
    test_interbyte_timeout();
    test_command_watchdog();
    test_watchdog_reset_boot();
    test_duty_rules();
    test_pair();
    test_test_hang();
    test_duty_to_ticks();
    test_disarm_keeps_fault_arm_clears();
    test_freshness();
    test_brownout_boot();
    test_timeout_rescans_false_start();
    test_board_id();
    printf("test_proto (DUTY_MAX=%u TEST_HANG=%d): %d frame, %d reject, %d exchange vectors; "
           "%d checks, %d failures\n",
           DUTY_MAX, TEST_HANG, counts[0], counts[1], counts[2], g_checks, g_failures);
    return g_failures == 0 ? 0 : 1;
}
