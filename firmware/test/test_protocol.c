/* Host unit tests of the firmware's C code against docs/protocol_vectors.json, the
 * file the Python codec's tests read, so the two sides cannot disagree.
 * Usage: host_tests path/to/protocol_vectors.json */
#include <stdint.h>

#include "bp_device.h"
#include "bp_protocol.h"
#include "json.h"

static int checks, failures;

#define CHECK(cond, ...)                                                    \
    do {                                                                    \
        checks++;                                                           \
        if (!(cond)) {                                                      \
            failures++;                                                     \
            fprintf(stderr, "FAIL %s:%d: ", __FILE__, __LINE__);            \
            fprintf(stderr, __VA_ARGS__);                                   \
            fputc('\n', stderr);                                            \
        }                                                                   \
    } while (0)

static long long field(const jval *fields, const char *name)
{
    const jval *v = json_get(fields, name);
    if (!v || v->kind != J_NUM) {
        fprintf(stderr, "vector has no field %s\n", name);
        exit(2);
    }
    return v->num;
}

static const char *str(const jval *obj, const char *name)
{
    const jval *v = json_get(obj, name);
    if (!v || v->kind != J_STR) {
        fprintf(stderr, "vector has no string %s\n", name);
        exit(2);
    }
    return v->str;
}

static int same(const uint8_t *a, size_t na, const uint8_t *b, size_t nb)
{
    return na == nb && memcmp(a, b, na) == 0;
}

static void test_crc(const jval *cases)
{
    for (size_t i = 0; i < cases->n; i++) {
        const jval *c = &cases->items[i];
        uint8_t data[256];
        size_t n;
        const jval *ascii = json_get(c, "ascii");
        if (ascii) {
            n = strlen(ascii->str);
            memcpy(data, ascii->str, n);
        } else {
            n = hex_bytes(str(c, "hex"), data);
        }
        unsigned want = (unsigned)strtoul(str(c, "crc_hex"), NULL, 16);
        unsigned got = bp_crc16(data, n, 0xFFFF);
        CHECK(got == want, "crc case %zu: got %04x, want %04x", i, got, want);
    }
}

static void test_cobs(const jval *cases)
{
    for (size_t i = 0; i < cases->n; i++) {
        const jval *c = &cases->items[i];
        static uint8_t raw[1024], enc[1100], out[1100];
        size_t nr = hex_bytes(str(c, "raw_hex"), raw);
        size_t ne = hex_bytes(str(c, "encoded_hex"), enc);
        size_t n = bp_cobs_encode(raw, nr, out);
        CHECK(same(out, n, enc, ne), "cobs case %zu (%zu raw bytes): encoding differs", i, nr);
        int m = bp_cobs_decode(enc, ne, out);
        CHECK(m >= 0 && same(out, (size_t)m, raw, nr), "cobs case %zu: decoding differs", i);
    }
}

/* The payload of a frame vector, packed by the firmware's code from its fields. */
static size_t pack_fields(const char *type, const jval *f, uint8_t *p, uint8_t *type_id)
{
    if (!strcmp(type, "Status")) {
        bp_status_t m = {
            (uint8_t)field(f, "firmware_major"), (uint8_t)field(f, "firmware_minor"),
            (uint8_t)field(f, "flags"), (uint8_t)field(f, "reserved"),
            (uint32_t)field(f, "uptime_ms"), (uint32_t)field(f, "sample_period_us"),
            (uint16_t)field(f, "config_seq"), (uint16_t)field(f, "crc_errors"),
            (uint16_t)field(f, "framing_errors"), (uint16_t)field(f, "unknown_frames"),
            (uint16_t)field(f, "rejected_frames"), (uint16_t)field(f, "watchdog_trips"),
            (uint16_t)field(f, "commands"), (uint16_t)field(f, "tx_dropped")};
        bp_pack_status(&m, p);
        *type_id = BP_TYPE_STATUS;
        return BP_STATUS_LEN;
    }
    if (!strcmp(type, "Sample")) {
        bp_sample_t m = {
            (uint32_t)field(f, "t_us"), (uint16_t)field(f, "x_counts"),
            (uint16_t)field(f, "y_counts"), (uint16_t)field(f, "z1_counts"),
            (uint16_t)field(f, "z2_counts"), (uint16_t)field(f, "pulse_x_us"),
            (uint16_t)field(f, "pulse_y_us"), (uint16_t)field(f, "command_seq")};
        bp_pack_sample(&m, p);
        *type_id = BP_TYPE_SAMPLE;
        return BP_SAMPLE_LEN;
    }
    if (!strcmp(type, "ServoCommand")) {
        bp_servo_t m = {(uint16_t)field(f, "pulse_x_us"), (uint16_t)field(f, "pulse_y_us")};
        bp_pack_servo(&m, p);
        *type_id = BP_TYPE_SERVO;
        return BP_SERVO_LEN;
    }
    if (!strcmp(type, "Config")) {
        bp_config_t m = {
            (uint32_t)field(f, "sample_period_us"), (uint8_t)field(f, "oversampling"),
            (uint8_t)field(f, "reserved"), (uint16_t)field(f, "watchdog_timeout_ms"),
            {(uint16_t)field(f, "pulse_min_x_us"), (uint16_t)field(f, "pulse_min_y_us")},
            {(uint16_t)field(f, "pulse_max_x_us"), (uint16_t)field(f, "pulse_max_y_us")},
            {(uint16_t)field(f, "level_pulse_x_us"), (uint16_t)field(f, "level_pulse_y_us")},
            (uint32_t)field(f, "slew_us_per_s")};
        bp_pack_config(&m, p);
        *type_id = BP_TYPE_CONFIG;
        return BP_CONFIG_LEN;
    }
    fprintf(stderr, "unknown frame type %s in the vectors\n", type);
    exit(2);
}

/* Unpack with the firmware's code and pack again: the round trip must give the
 * vector's payload, so every field lands at its offset both ways. The structs start
 * as 0xEE bytes, so that a field unpack leaves out cannot pass on what the stack
 * held from an earlier call. */
static void repack(uint8_t type_id, const uint8_t *in, uint8_t *out)
{
    bp_status_t st;
    bp_sample_t sa;
    bp_servo_t se;
    bp_config_t co;
    memset(&st, 0xEE, sizeof st);
    memset(&sa, 0xEE, sizeof sa);
    memset(&se, 0xEE, sizeof se);
    memset(&co, 0xEE, sizeof co);
    switch (type_id) {
    case BP_TYPE_STATUS: bp_unpack_status(in, &st); bp_pack_status(&st, out); break;
    case BP_TYPE_SAMPLE: bp_unpack_sample(in, &sa); bp_pack_sample(&sa, out); break;
    case BP_TYPE_SERVO: bp_unpack_servo(in, &se); bp_pack_servo(&se, out); break;
    default: bp_unpack_config(in, &co); bp_pack_config(&co, out); break;
    }
}

static void test_frames(const jval *cases)
{
    for (size_t i = 0; i < cases->n; i++) {
        const jval *c = &cases->items[i];
        const char *name = str(c, "name");
        uint8_t payload[BP_MAX_BODY], type_id;
        size_t np = pack_fields(str(c, "type"), json_get(c, "fields"), payload, &type_id);
        uint16_t seq = (uint16_t)field(c, "seq");
        uint8_t want_body[128], want_wire[128], body[BP_MAX_BODY], wire[BP_MAX_ENCODED + 1];
        size_t nb = hex_bytes(str(c, "body_hex"), want_body);
        size_t nw = hex_bytes(str(c, "wire_hex"), want_wire);
        size_t n = bp_frame_body(type_id, seq, payload, np, body);
        CHECK(same(body, n, want_body, nb), "frame %s: body differs", name);
        n = bp_frame_encode(type_id, seq, payload, np, wire);
        CHECK(same(wire, n, want_wire, nw), "frame %s: wire bytes differ", name);

        bp_deframer_t d;
        bp_deframer_init(&d);
        int got = 0;
        for (size_t k = 0; k < nw; k++)
            got += bp_deframer_feed(&d, want_wire[k]);
        CHECK(got == 1 && d.type == type_id && d.seq == seq && d.payload_len == np
                  && !memcmp(d.payload, payload, np),
              "frame %s: the deframer does not return it", name);
        uint8_t again[BP_MAX_BODY];
        repack(type_id, payload, again);
        CHECK(!memcmp(again, payload, np), "frame %s: unpack/pack round trip differs", name);
    }
}

static void test_streams(const jval *cases)
{
    static const char *counters[] = {"framing", "overruns", "crc_errors",
                                     "version_mismatches", "unknown_types", "bad_lengths"};
    for (size_t i = 0; i < cases->n; i++) {
        const jval *c = &cases->items[i];
        const char *name = str(c, "name");
        uint8_t stream[512];
        size_t n = hex_bytes(str(c, "stream_hex"), stream);
        bp_deframer_t d;
        bp_deframer_init(&d);
        long long frames = 0;
        for (size_t k = 0; k < n; k++)
            frames += bp_deframer_feed(&d, stream[k]);
        CHECK(frames == field(c, "frames") && d.stats.frames == frames,
              "stream %s: %lld frames, want %lld", name, frames, field(c, "frames"));
        const uint16_t got[] = {d.stats.framing, d.stats.overruns, d.stats.crc_errors,
                                d.stats.version_mismatches, d.stats.unknown_types,
                                d.stats.bad_lengths};
        const jval *want = json_get(c, "counters");
        for (size_t k = 0; k < sizeof counters / sizeof *counters; k++) {
            const jval *w = json_get(want, counters[k]);
            long long expect = w ? w->num : 0;
            CHECK(got[k] == expect, "stream %s: %s = %u, want %lld", name, counters[k],
                  got[k], expect);
        }
        /* last_foreign_version is the host's, for its error message; the device only
         * counts the frame (in unknown_frames). */
    }
}

/* Malformed COBS is refused with -1 (bp_protocol.h), whichever way it is broken. */
static void test_cobs_malformed(void)
{
    static const uint8_t zero_code[] = {0x00, 0x11}, past_end[] = {0x05, 0x11, 0x22},
                         zero_inside[] = {0x03, 0x11, 0x00};
    uint8_t out[8];
    CHECK(bp_cobs_decode(zero_code, sizeof zero_code, out) == -1, "a 0x00 code is decoded");
    CHECK(bp_cobs_decode(past_end, sizeof past_end, out) == -1,
          "a block that runs past the end is decoded");
    CHECK(bp_cobs_decode(zero_inside, sizeof zero_inside, out) == -1,
          "a 0x00 inside a block is decoded");
}

static int counts_up(const uint8_t *p, size_t n)
{
    for (size_t i = 0; i < n; i++)
        if (p[i] != (uint8_t)(i + 1))
            return 0;
    return 1;
}

/* Field values whose little-endian bytes are 1, 2, 3, ... in the order of the tables
 * of docs/protocol.md: every field at its offset, every byte of the payload written,
 * and (unpacked and packed again) every field read back. */
static void test_layouts(void)
{
    const bp_status_t st = {1, 2, 3, 4, 0x08070605, 0x0C0B0A09, 0x0E0D, 0x100F,
                            0x1211, 0x1413, 0x1615, 0x1817, 0x1A19, 0x1C1B};
    const bp_sample_t sa = {0x04030201, 0x0605, 0x0807, 0x0A09,
                            0x0C0B, 0x0E0D, 0x100F, 0x1211};
    const bp_servo_t se = {0x0201, 0x0403};
    const bp_config_t co = {0x04030201, 5, 6, 0x0807, {0x0A09, 0x0C0B},
                            {0x0E0D, 0x100F}, {0x1211, 0x1413}, 0x18171615};
    static const uint8_t types[] = {BP_TYPE_STATUS, BP_TYPE_SAMPLE, BP_TYPE_SERVO,
                                    BP_TYPE_CONFIG};
    static const size_t lens[] = {BP_STATUS_LEN, BP_SAMPLE_LEN, BP_SERVO_LEN, BP_CONFIG_LEN};
    uint8_t p[4][BP_MAX_BODY], in[BP_MAX_BODY], again[BP_MAX_BODY];
    memset(p, 0xEE, sizeof p);
    for (size_t i = 0; i < sizeof in; i++)
        in[i] = (uint8_t)(i + 1);
    bp_pack_status(&st, p[0]);
    bp_pack_sample(&sa, p[1]);
    bp_pack_servo(&se, p[2]);
    bp_pack_config(&co, p[3]);
    for (size_t k = 0; k < 4; k++) {
        CHECK(counts_up(p[k], lens[k]), "type %u: a field is not at its offset", types[k]);
        memset(again, 0xEE, sizeof again);
        repack(types[k], in, again);
        CHECK(counts_up(again, lens[k]), "type %u: a field is not read back", types[k]);
    }
}

static bp_deframer_stats_t deframe(const uint8_t *stream, size_t n)
{
    bp_deframer_t d;
    bp_deframer_init(&d);
    for (size_t k = 0; k < n; k++)
        bp_deframer_feed(&d, stream[k]);
    return d.stats;
}

/* Too short for a frame is a framing error; a whole frame with the wrong payload
 * length is a bad length (the status frame's framing_errors / unknown_frames). */
static void test_short_frames(void)
{
    static const uint8_t lone_byte[] = {0x00, 0x05, 0x00};
    bp_deframer_stats_t s = deframe(lone_byte, sizeof lone_byte);
    CHECK(s.framing == 1 && s.frames == 0, "a lone byte: framing %u, want 1", s.framing);

    /* Five bytes whose last two are the CRC of the first three: still too short. */
    uint8_t body[5] = {BP_PROTOCOL_VERSION, BP_TYPE_SERVO, 0x07}, wire[BP_MAX_ENCODED + 1];
    uint16_t crc = bp_crc16(body, 3, 0xFFFFu);
    body[3] = (uint8_t)crc;
    body[4] = (uint8_t)(crc >> 8);
    size_t n = bp_cobs_encode(body, sizeof body, wire);
    wire[n++] = 0;
    s = deframe(wire, n);
    CHECK(s.framing == 1 && s.crc_errors == 0 && s.bad_lengths == 0,
          "a 5-byte frame: framing %u, crc %u, bad length %u; want 1, 0, 0", s.framing,
          s.crc_errors, s.bad_lengths);

    /* A header and a CRC, no payload: long enough, the wrong length for a command. */
    uint8_t none[1] = {0};
    n = bp_frame_encode(BP_TYPE_SERVO, 7, none, 0, wire);
    s = deframe(wire, n);
    CHECK(s.bad_lengths == 1 && s.framing == 0,
          "a frame without payload: bad length %u, framing %u; want 1, 0", s.bad_lengths,
          s.framing);
}

/* The defaults are the config vector (docs/protocol.md, "Device behaviour" 1). */
static void test_defaults(const jval *frames)
{
    bp_config_t c;
    bp_default_config(&c);
    for (size_t i = 0; i < frames->n; i++) {
        const jval *f = &frames->items[i];
        if (strcmp(str(f, "type"), "Config"))
            continue;
        uint8_t p[BP_CONFIG_LEN], t, q[BP_CONFIG_LEN];
        pack_fields("Config", json_get(f, "fields"), p, &t);
        bp_pack_config(&c, q);
        CHECK(!memcmp(p, q, BP_CONFIG_LEN), "defaults differ from the config vector");
        CHECK(bp_config_valid(&c), "the default config is refused");
    }
}

/* The default config with one field changed is accepted (want 1) or refused (0). */
#define ACCEPTS(field, value, want)                                                  \
    do {                                                                             \
        bp_config_t t = c;                                                           \
        t.field = value;                                                             \
        CHECK(bp_config_valid(&t) == (want), "config with %s = %ld is %s", #field,   \
              (long)(value), (want) ? "refused" : "accepted");                       \
    } while (0)

/* Each range of docs/protocol.md's 0x04 table: accepted at both ends, refused one
 * past each. */
static void test_config_ranges(void)
{
    bp_config_t c;
    bp_default_config(&c);
    ACCEPTS(sample_period_us, 2000, 1);
    ACCEPTS(sample_period_us, 1999, 0);
    ACCEPTS(sample_period_us, 1000000, 1);
    ACCEPTS(sample_period_us, 1000001, 0);
    ACCEPTS(oversampling, 1, 1);
    ACCEPTS(oversampling, 0, 0);
    ACCEPTS(oversampling, 16, 1);
    ACCEPTS(oversampling, 17, 0);
    ACCEPTS(watchdog_timeout_ms, 10, 1);
    ACCEPTS(watchdog_timeout_ms, 9, 0);
    ACCEPTS(watchdog_timeout_ms, 10000, 1);
    ACCEPTS(watchdog_timeout_ms, 10001, 0);
    ACCEPTS(slew_us_per_s, 1, 1);
    ACCEPTS(slew_us_per_s, 0, 0);
    ACCEPTS(pulse_min_us[0], 500, 1);
    ACCEPTS(pulse_min_us[0], 499, 0);
    ACCEPTS(pulse_max_us[1], 2500, 1);
    ACCEPTS(pulse_max_us[1], 2501, 0);
    ACCEPTS(level_pulse_us[0], 999, 0); /* below pulse_min */
    ACCEPTS(level_pulse_us[1], 2001, 0); /* above pulse_max */
    for (uint8_t i = 0; i < 2; i++) {
        bp_config_t t = c;
        t.pulse_min_us[i] = t.level_pulse_us[i] = t.pulse_max_us[i] = 1500;
        CHECK(bp_config_valid(&t), "servo %u: pulse_min = level = pulse_max is refused", i);
    }
}

/* Clip, then slew (docs/protocol.md, "Device behaviour" 3), each servo within its
 * own travel: the two servos of a rig rarely have the same mechanical stops. */
static void test_pulse_limits(void)
{
    bp_config_t c;
    bp_default_config(&c);
    /* 8000 us/s over 20 ms: at most 160 us per sample, inside 1000..2000 us. */
    CHECK(bp_slew_step_us(&c) == 160, "slew step %u, want 160", bp_slew_step_us(&c));
    CHECK(bp_limit_pulse(&c, 0, 1500, 1600) == 1600, "a small step is not applied as is");
    CHECK(bp_limit_pulse(&c, 0, 1500, 1660) == 1660, "a step of exactly the limit is cut");
    CHECK(bp_limit_pulse(&c, 0, 1500, 1661) == 1660, "a step one over the limit is not cut");
    CHECK(bp_limit_pulse(&c, 0, 1500, 1900) == 1660, "the slew limit is not enforced up");
    CHECK(bp_limit_pulse(&c, 1, 1500, 1100) == 1340, "the slew limit is not enforced down");
    CHECK(bp_limit_pulse(&c, 0, 1950, 2400) == 2000, "pulse_max is not enforced");
    CHECK(bp_limit_pulse(&c, 1, 1050, 700) == 1000, "pulse_min is not enforced");
    c.pulse_max_us[1] = 1800;
    CHECK(bp_limit_pulse(&c, 1, 1750, 1900) == 1800, "per-servo pulse_max is not used");
    /* x stops at 1200 us, y at 1100 us: 1150 us is below x's travel, inside y's. */
    c.pulse_min_us[0] = 1200;
    c.pulse_min_us[1] = 1100;
    CHECK(bp_limit_pulse(&c, 0, 1250, 1150) == 1200, "x is not stopped at its own pulse_min");
    CHECK(bp_limit_pulse(&c, 1, 1250, 1150) == 1150, "y is stopped at x's pulse_min");
}

/* The step is slew x period rounded down, so a pulse never moves faster than
 * configured; at least 1 us, so a slow slew still moves; beyond 16 bits it saturates
 * (more than any pulse range) instead of wrapping to a small step. */
static void test_slew_steps(void)
{
    bp_config_t c;
    bp_default_config(&c);
    c.sample_period_us = 27027;
    c.slew_us_per_s = 74; /* 1.999998 us a period */
    CHECK(bp_slew_step_us(&c) == 1, "1.999998 us a period: step %u, want 1",
          bp_slew_step_us(&c));
    c.sample_period_us = 20000;
    c.slew_us_per_s = 1; /* 0.02 us a period */
    CHECK(bp_slew_step_us(&c) == 1, "0.02 us a period: step %u, want 1", bp_slew_step_us(&c));
    CHECK(bp_limit_pulse(&c, 0, 1500, 1600) == 1501, "a slow slew does not move at all");
    c.sample_period_us = 1000000;
    c.slew_us_per_s = 65536;
    CHECK(bp_slew_step_us(&c) == 0xFFFF, "65536 us a period: step %u, want 65535",
          bp_slew_step_us(&c));
    c.slew_us_per_s = 100000;
    CHECK(bp_slew_step_us(&c) == 0xFFFF, "100000 us a period: step %u, want 65535",
          bp_slew_step_us(&c));
    CHECK(bp_limit_pulse(&c, 0, 1000, 2000) == 2000, "an unlimited slew does not move at once");
}

static void test_median_and_pressure(void)
{
    uint16_t v1[] = {500, 20, 510, 505, 900};
    CHECK(bp_median(v1, 5) == 505, "median of 5 with two spikes");
    uint16_t v2[] = {10, 14, 1000, 11};
    CHECK(bp_median(v2, 4) == 13, "median of 4 (mean of the middle two, rounded)");
    uint16_t v3[] = {7};
    CHECK(bp_median(v3, 1) == 7, "median of 1");
    /* The first two out of order; the smallest last: each must find its place. */
    uint16_t v4[] = {30, 10, 20}, v5[] = {20, 30, 10};
    CHECK(bp_median(v4, 3) == 20, "median of 30, 10, 20 is %u", bp_median(v4, 3));
    CHECK(bp_median(v5, 3) == 20, "median of 20, 30, 10 is %u", bp_median(v5, 3));
    uint16_t v6[] = {10, 12, 1000, 0};
    CHECK(bp_median(v6, 4) == 11, "median of 4, middle two 10 and 12: %u, want 11",
          bp_median(v6, 4));
    CHECK(bp_pressure(216, 810) == 429, "pressure of the sample vector");
    CHECK(bp_pressure(0, 1023) == 0, "pressure without touch");
    CHECK(bp_pressure(500, 500) == BP_ADC_MAX, "pressure with z1 = z2 is not full scale");
    /* A hard press with noise reads z1 above z2: full scale, not beyond 10 bits. */
    CHECK(bp_pressure(600, 500) == BP_ADC_MAX, "pressure with z1 > z2 is %u, want 1023",
          bp_pressure(600, 500));
    /* The clamp at 0 is not reachable: reads are 10-bit, so z2 - z1 <= 1023. */
}

int main(int argc, char **argv)
{
    if (argc != 2) {
        fprintf(stderr, "usage: %s protocol_vectors.json\n", argv[0]);
        return 2;
    }
    jval v = json_load(argv[1]);
    const jval *version = json_get(&v, "protocol_version");
    CHECK(version && version->num == BP_PROTOCOL_VERSION, "protocol version differs");
    const char *sections[] = {"crc16_ccitt_false", "cobs", "frames", "streams"};
    for (size_t i = 0; i < 4; i++) {
        const jval *s = json_get(&v, sections[i]);
        if (!s || s->kind != J_ARR || s->n == 0) {
            fprintf(stderr, "%s: no %s vectors\n", argv[1], sections[i]);
            return 2;
        }
    }
    test_crc(json_get(&v, "crc16_ccitt_false"));
    test_cobs(json_get(&v, "cobs"));
    test_frames(json_get(&v, "frames"));
    test_streams(json_get(&v, "streams"));
    test_cobs_malformed();
    test_layouts();
    test_short_frames();
    test_defaults(json_get(&v, "frames"));
    test_config_ranges();
    test_pulse_limits();
    test_slew_steps();
    test_median_and_pressure();
    if (failures) {
        fprintf(stderr, "firmware host tests: %d of %d checks failed\n", failures, checks);
        return 1;
    }
    printf("firmware host tests: %d checks passed (vectors: %s)\n", checks, argv[1]);
    return 0;
}
