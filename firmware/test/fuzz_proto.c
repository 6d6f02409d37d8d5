/*
 * Seeded random/mutation fuzzer for proto.c, run under ASan/UBSan by `make fuzz`.
 *
 *   fuzz_proto VECTORS_FILE [N_FRAMES [SEED]]
 *
 * Builds byte streams out of segments separated by pauses longer than the 5 ms inter-byte
 * timeout.  Each segment mixes valid frames (random SEQ/TYPE/payload, the vectors' frames),
 * mutated frames (bit flips, byte changes, insertions, deletions, truncations, a wrong LEN) and
 * garbage (random bytes, 0x7E runs).  Checks:
 *   - the incremental parser's output equals an independent whole-segment reference decoder
 *     (table-driven CRC, scan from every 0x7E): same frames in the same order, same CRC and
 *     framing error counts;
 *   - every accepted frame's CRC, recomputed by the reference over the stream bytes, is good;
 *   - a segment of intact frames only is received in full;
 *   - every accepted frame run through proto_handle() keeps the device invariants (duty within
 *     0..DUTY_MAX and 0 when disarmed, timeout 20..2000, a fault implies disarmed) and yields a
 *     reply that decodes with a good CRC.
 * Exit 0 when all hold; the counts go to stdout.  FUZZ_DEBUG=1 prints failing segments.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "../proto.h"
#include "vectors.h"

/* ---- PRNG (xorshift64*) ------------------------------------------------------------------- */

static uint64_t g_rng;

static uint32_t rnd(void)
{
    g_rng ^= g_rng >> 12;
    g_rng ^= g_rng << 25;
    g_rng ^= g_rng >> 27;
    return (uint32_t)((g_rng * 0x2545F4914F6CDD1Dull) >> 32);
}

static uint32_t rnd_below(uint32_t n)
{
    return n ? rnd() % n : 0;
}

/* ---- reference CRC and decoder (independent of proto.c) ----------------------------------- */

static uint16_t crc_table[256];

static void ref_crc_init(void)
{
    for (unsigned i = 0; i < 256; i++) {
        uint16_t c = (uint16_t)(i << 8);
        for (int k = 0; k < 8; k++) {
            c = (uint16_t)((c & 0x8000) ? (c << 1) ^ 0x1021 : (c << 1));
        }
        crc_table[i] = c;
    }
}

static uint16_t ref_crc(const uint8_t *b, size_t n)
{
    uint16_t c = 0xFFFF;
    for (size_t i = 0; i < n; i++) {
        c = (uint16_t)((c << 8) ^ crc_table[((c >> 8) ^ b[i]) & 0xFF]);
    }
    return c;
}

#define SEG_MAX 2048
#define OUT_MAX 256

typedef struct {
    size_t pos; /* offset of the 0x7E in the segment */
    uint8_t len, seq, type;
    uint8_t payload[32];
} ref_frame_t;

typedef struct {
    ref_frame_t f[OUT_MAX];
    int n;
    unsigned crc_errors, framing_errors;
    int incomplete;        /* bytes left held at the end of the segment */
    size_t incomplete_pos; /* ... from this 0x7E on */
} ref_out_t;

static void ref_decode_x(const uint8_t *b, size_t n, ref_out_t *o, int accept_replies)
{
    memset(o, 0, sizeof *o);
    size_t s = 0;
    for (;;) {
        while (s < n && b[s] != 0x7E) {
            s++;
        }
        if (s >= n) {
            return;
        }
        if (s + 1 >= n) {
            o->incomplete = 1;
            o->incomplete_pos = s;
            return;
        }
        unsigned len = b[s + 1];
        if (len > 32) {
            o->framing_errors++;
            s++;
            continue;
        }
        if (s + len + 6 > n) {
            o->incomplete = 1;
            o->incomplete_pos = s;
            return;
        }
        uint16_t want = (uint16_t)((b[s + 4 + len] << 8) | b[s + 5 + len]);
        if (ref_crc(&b[s + 1], len + 3) != want) {
            o->crc_errors++;
            s++;
            continue;
        }
        if ((b[s + 3] & 0x80) && !accept_replies) { /* a reply TYPE: the MCU drops it (v2) */
            s += len + 6;
            continue;
        }
        if (o->n < OUT_MAX) {
            ref_frame_t *f = &o->f[o->n];
            f->pos = s;
            f->len = (uint8_t)len;
            f->seq = b[s + 2];
            f->type = b[s + 3];
            memcpy(f->payload, &b[s + 4], len);
        }
        o->n++;
        s += len + 6;
    }
}

static void ref_decode(const uint8_t *b, size_t n, ref_out_t *o) /* as the MCU */
{
    ref_decode_x(b, n, o, 0);
}

/* What the inter-byte timeout does to bytes held from a 0x7E on (v2): drop that 0x7E (one
 * framing error), decode the rest, and again for any half frame left behind.  Frames found
 * are appended to o (positions are offsets in held). */
static void ref_flush(const uint8_t *held, size_t n, ref_out_t *o)
{
    memset(o, 0, sizeof *o);
    size_t base = 0;
    while (n > 0) {
        ref_out_t part;
        o->framing_errors++;
        ref_decode(held + base + 1, n - 1, &part);
        o->crc_errors += part.crc_errors;
        o->framing_errors += part.framing_errors;
        for (int i = 0; i < part.n && o->n < OUT_MAX; i++) {
            o->f[o->n] = part.f[i];
            o->f[o->n].pos += base + 1;
            o->n++;
        }
        if (!part.incomplete) {
            return;
        }
        size_t next = base + 1 + part.incomplete_pos;
        n -= next - base;
        base = next;
    }
}

/* ---- stream generation -------------------------------------------------------------------- */

static vector_t g_vec[VEC_MAX];
static int g_nvec;

static size_t gen_valid(uint8_t *out, size_t cap)
{
    if (g_nvec > 0 && rnd_below(8) == 0) { /* a frame from the vectors file */
        const vector_t *v = &g_vec[rnd_below((uint32_t)g_nvec)];
        if (strcmp(v->kind, "reject") != 0 && v->nbytes <= cap) {
            memcpy(out, v->bytes, v->nbytes);
            return v->nbytes;
        }
    }
    uint8_t pl[32];
    uint8_t type;
    uint8_t len;
    uint32_t r = rnd_below(10);
    if (r < 7) { /* a command, usually with the right length */
        static const uint8_t cmds[] = {1, 2, 3, 4, 5, 6, 7, 0x7F};
        type = cmds[rnd_below(sizeof cmds)];
        len = (type == 2 || type == 5) ? 2 : (type == 7 ? 4 : 0);
        if (rnd_below(10) == 0) {
            len = (uint8_t)rnd_below(33);
        }
    } else {
        type = (uint8_t)rnd();
        len = (uint8_t)rnd_below(33);
    }
    for (unsigned i = 0; i < len; i++) {
        pl[i] = (uint8_t)rnd();
    }
    if (len == 2 && rnd_below(2)) { /* plausible duty/timeout values, edges included */
        static const uint16_t vals[] = {0, 1, 19, 20, 200, 2000, 2001, 5000, 9999, 10000, 10001};
        uint16_t x = vals[rnd_below(sizeof vals / sizeof vals[0])];
        pl[0] = (uint8_t)x;
        pl[1] = (uint8_t)(x >> 8);
    }
    return proto_encode(out, cap, (uint8_t)rnd(), type, pl, len);
}

/* Appends one item (valid, mutated or garbage); returns bytes written, sets *kind. */
enum { K_VALID, K_MUTATED, K_GARBAGE, K_VALID_REPLY /* valid, reply TYPE: the MCU drops it */ };

static size_t gen_item(uint8_t *out, size_t cap, int allow_damage, int *kind)
{
    uint8_t fr[PROTO_MAX_FRAME + 8];
    size_t n = gen_valid(fr, PROTO_MAX_FRAME);
    uint32_t r = allow_damage ? rnd_below(10) : 0;
    if (r < 5) {
        *kind = (fr[3] & 0x80) ? K_VALID_REPLY : K_VALID;
    } else if (r < 9) {
        *kind = K_MUTATED;
        switch (rnd_below(6)) {
        case 0: /* 1..3 bit flips */
            for (uint32_t k = 1 + rnd_below(3); k > 0; k--) {
                fr[rnd_below((uint32_t)n)] ^= (uint8_t)(1u << rnd_below(8));
            }
            break;
        case 1: /* a byte replaced */
            fr[rnd_below((uint32_t)n)] = (uint8_t)rnd();
            break;
        case 2: /* truncated */
            n = rnd_below((uint32_t)n);
            break;
        case 3: { /* a byte inserted */
            size_t at = rnd_below((uint32_t)n + 1);
            memmove(&fr[at + 1], &fr[at], n - at);
            fr[at] = rnd_below(3) ? (uint8_t)rnd() : 0x7E;
            n++;
            break;
        }
        case 4: { /* a byte deleted */
            size_t at = rnd_below((uint32_t)n);
            memmove(&fr[at], &fr[at + 1], n - at - 1);
            n--;
            break;
        }
        default: /* a wrong LEN, often > 32 */
            fr[1] = (uint8_t)rnd();
            break;
        }
    } else {
        *kind = K_GARBAGE;
        n = 1 + rnd_below(40);
        for (size_t i = 0; i < n; i++) {
            fr[i] = rnd_below(4) ? (uint8_t)rnd() : 0x7E;
        }
    }
    if (n > cap) {
        return 0;
    }
    memcpy(out, fr, n);
    return n;
}

/* ---- the device under test ---------------------------------------------------------------- */

typedef struct {
    proto_parser_t p;
    proto_dev_t d;
    uint32_t now;
    proto_frame_t got[OUT_MAX];
    int ngot;
    unsigned long handled, replies, invariant_failures, reply_failures, hangs;
} dut_t;

static int invariants_hold(const proto_dev_t *d)
{
    if (d->duty > DUTY_MAX || d->duty > 10000 || d->duty_b > DUTY_MAX || d->duty_b > 10000) {
        return 0;
    }
    if (d->pwm_ticks > PROTO_TICKS_MAX || d->pwm_ticks_b > PROTO_TICKS_MAX) {
        return 0; /* v4: neither channel past its ceiling */
    }
    if (!d->armed && (d->duty != 0 || d->duty_b != 0 || d->pwm_ticks_b != 0)) {
        return 0;
    }
    if (d->fault != PROTO_FAULT_NONE && d->armed) {
        return 0;
    }
    return d->timeout_ms >= PROTO_TIMEOUT_MIN_MS && d->timeout_ms <= PROTO_TIMEOUT_MAX_MS;
}

static void on_frame(void *ctx, const proto_frame_t *f)
{
    dut_t *t = ctx;
    if (t->ngot < OUT_MAX) {
        t->got[t->ngot] = *f;
    }
    t->ngot++;
    uint8_t reply[PROTO_MAX_FRAME];
    uint8_t eff = 0xAA;
    size_t n = proto_handle(&t->d, &t->p, f, t->now, reply, &eff);
    t->handled++;
    if (eff & PROTO_EFFECT_HANG) {
        t->hangs++; /* the firmware would spin here; the model carries on */
    }
    if (!invariants_hold(&t->d)) {
        t->invariant_failures++;
    }
    if (n > 0) {
        t->replies++;
        ref_out_t o;
        ref_decode_x(reply, n, &o, 1);
        if (n > PROTO_MAX_FRAME || o.n != 1 || o.f[0].seq != f->seq || o.f[0].type < 0x80) {
            t->reply_failures++;
        }
    } else if (!(eff & PROTO_EFFECT_HANG)) {
        t->reply_failures++; /* only TEST_HANG goes unanswered */
    }
    proto_dev_tick(&t->d, t->now);
    if (!invariants_hold(&t->d)) {
        t->invariant_failures++;
    }
}

static int same_frame(const proto_frame_t *a, const ref_frame_t *b)
{
    return a->len == b->len && a->seq == b->seq && a->type == b->type &&
           memcmp(a->payload, b->payload, a->len) == 0;
}

int main(int argc, char **argv)
{
    if (argc < 2 || argc > 4) {
        fprintf(stderr, "usage: %s VECTORS_FILE [N_FRAMES [SEED]]\n", argv[0]);
        return 2;
    }
    g_nvec = vectors_load(argv[1], g_vec, VEC_MAX);
    if (g_nvec < 0) {
        return 2;
    }
    unsigned long target = argc > 2 ? strtoul(argv[2], NULL, 0) : 100000ul;
    unsigned long seed = argc > 3 ? strtoul(argv[3], NULL, 0) : 1ul;
    g_rng = 0x9E3779B97F4A7C15ull ^ (uint64_t)seed;
    if (g_rng == 0) {
        g_rng = 1;
    }
    ref_crc_init();
    const char *check = "123456789";
    if (ref_crc((const uint8_t *)check, 9) != 0x29B1 ||
        proto_crc16((const uint8_t *)check, 9) != 0x29B1) {
        fprintf(stderr, "CRC check value mismatch\n");
        return 1;
    }

    static dut_t t;
    proto_parser_init(&t.p);
    proto_dev_init(&t.d, PROTO_RESET_PORF, 0x12345678u, 0, 0);
    t.now = 1000;

    unsigned long items = 0, valid = 0, mutated = 0, garbage = 0, segments = 0, bytes = 0;
    unsigned long accepted = 0, mismatches = 0, bad_crc_accepted = 0, clean_lost = 0;
    unsigned long exp_crc = 0, exp_framing = 0, chance_accepts = 0;
    static uint8_t seg[SEG_MAX];
    static uint8_t held[SEG_MAX]; /* what the parser holds from the last segment: a half frame */
    size_t held_n = 0;
    static ref_frame_t want[2 * OUT_MAX];
    while (items < target) {
        /* a pause: a half frame held is dropped (a framing error) and the bytes after its 0x7E
         * rescanned, by the tick or by the next byte (v2) */
        t.now += PROTO_INTERBYTE_TIMEOUT_MS + 1 + rnd_below(300);
        t.ngot = 0;

        int clean = rnd_below(5) == 0; /* a segment of intact frames only */
        size_t n = 0;
        int n_items = 1 + (int)rnd_below(12), n_cmd = 0;
        for (int i = 0; i < n_items; i++) {
            int kind;
            size_t k = gen_item(&seg[n], SEG_MAX - n, !clean, &kind);
            n += k;
            items++;
            valid += kind == K_VALID || kind == K_VALID_REPLY;
            n_cmd += kind == K_VALID;
            mutated += kind == K_MUTATED;
            garbage += kind == K_GARBAGE;
        }
        segments++;
        bytes += n;
        int ticked = n == 0 || rnd_below(2); /* else the next byte finds the timeout */

        ref_out_t fl, ref;
        ref_flush(held, held_n, &fl);
        ref_decode(seg, n, &ref);
        exp_crc += fl.crc_errors + ref.crc_errors;
        exp_framing += fl.framing_errors + ref.framing_errors;
        if (ticked) {
            proto_parser_tick(&t.p, t.now, on_frame, &t);
        }
        for (size_t i = 0; i < n; i++) {
            proto_parser_feed(&t.p, seg[i], t.now, on_frame, &t);
        }
        held_n = ref.incomplete ? n - ref.incomplete_pos : 0;
        if (held_n > 0) {
            memcpy(held, &seg[ref.incomplete_pos], held_n);
        }
        if (t.p.n != held_n) {
            mismatches++; /* the parser must hold exactly the reference's half frame */
        }
        int n_want = 0;
        for (int i = 0; i < fl.n && i < OUT_MAX; i++) {
            want[n_want++] = fl.f[i];
        }
        for (int i = 0; i < ref.n && i < OUT_MAX; i++) {
            const ref_frame_t *f = &ref.f[i];
            uint16_t crc = (uint16_t)((seg[f->pos + 4 + f->len] << 8) | seg[f->pos + 5 + f->len]);
            if (ref_crc(&seg[f->pos + 1], f->len + 3u) != crc) {
                bad_crc_accepted++;
            }
            want[n_want++] = *f;
        }
        accepted += (unsigned long)t.ngot;
        if (ref.n > n_cmd) {
            chance_accepts += (unsigned long)(ref.n - n_cmd); /* e.g. a byte appended */
        }
        if (t.ngot != n_want) {
            mismatches++;
            if (getenv("FUZZ_DEBUG")) {
                fprintf(stderr, "segment %lu: parser %d frames, reference %d (%d by the flush):",
                        segments, t.ngot, n_want, fl.n);
                for (size_t i = 0; i < n; i++) fprintf(stderr, " %02x", seg[i]);
                fputc('\n', stderr);
            }
        } else {
            for (int i = 0; i < n_want && i < OUT_MAX; i++) {
                if (!same_frame(&t.got[i], &want[i])) {
                    mismatches++;
                }
            }
        }
        if (clean && ref.n != n_cmd) {
            clean_lost++; /* every intact command frame of a clean segment is received */
        }
        if (t.p.crc_errors != (uint16_t)exp_crc || t.p.framing_errors != (uint16_t)exp_framing) {
            mismatches++;
            if (getenv("FUZZ_DEBUG")) {
                fprintf(stderr, "segment %lu: counters crc %u/%lu framing %u/%lu:", segments,
                        t.p.crc_errors, exp_crc, t.p.framing_errors, exp_framing);
                for (size_t i = 0; i < n; i++) fprintf(stderr, " %02x", seg[i]);
                fputc('\n', stderr);
            }
            exp_crc = t.p.crc_errors; /* report once, then resynchronise the expectation */
            exp_framing = t.p.framing_errors;
        }
    }

    printf("fuzz_proto seed %lu: %lu frames (%lu valid, %lu mutated, %lu garbage) in %lu segments, "
           "%lu bytes\n",
           seed, items, valid, mutated, garbage, segments, bytes);
    printf("  accepted %lu (%lu from mutations that left a valid frame), crc_errors %lu, "
           "framing_errors %lu (counters wrap at 65536)\n",
           accepted, chance_accepts, exp_crc, exp_framing);
    printf("  handled %lu, replies %lu, TEST_HANG %lu\n", t.handled, t.replies, t.hangs);
    printf("  FAILURES: reference mismatches %lu, bad-CRC frames accepted %lu, clean segments "
           "with a lost frame %lu, device invariant violations %lu, bad replies %lu\n",
           mismatches, bad_crc_accepted, clean_lost, t.invariant_failures, t.reply_failures);
    int ok = mismatches == 0 && bad_crc_accepted == 0 && clean_lost == 0 &&
             t.invariant_failures == 0 && t.reply_failures == 0 && items >= target;
    printf("fuzz_proto: %s\n", ok ? "OK" : "FAILED");
    return ok ? 0 : 1;
}
