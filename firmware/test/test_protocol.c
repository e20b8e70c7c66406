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
 * vector's payload, so every field lands at its offset both ways. */
static void repack(uint8_t type_id, const uint8_t *in, uint8_t *out)
{
    bp_status_t st;
    bp_sample_t sa;
    bp_servo_t se;
    bp_config_t co;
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

static void test_device_rules(const jval *frames)
{
    bp_config_t c;
    bp_default_config(&c);
    /* The defaults are the config vector (docs/protocol.md, "Device behaviour" 1). */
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
    bp_config_t bad = c;
    bad.sample_period_us = 1999;
    CHECK(!bp_config_valid(&bad), "a 1999 us period is accepted");
    bad = c;
    bad.oversampling = 17;
    CHECK(!bp_config_valid(&bad), "oversampling 17 is accepted");
    bad = c;
    bad.watchdog_timeout_ms = 9;
    CHECK(!bp_config_valid(&bad), "a 9 ms watchdog is accepted");
    bad = c;
    bad.level_pulse_us[1] = 2001;
    CHECK(!bp_config_valid(&bad), "a level pulse above pulse_max is accepted");
    bad = c;
    bad.pulse_min_us[0] = 499;
    CHECK(!bp_config_valid(&bad), "a 499 us pulse_min is accepted");
    bad = c;
    bad.slew_us_per_s = 0;
    CHECK(!bp_config_valid(&bad), "a zero slew is accepted");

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

    uint16_t v1[] = {500, 20, 510, 505, 900};
    CHECK(bp_median(v1, 5) == 505, "median of 5 with two spikes");
    uint16_t v2[] = {10, 14, 1000, 11};
    CHECK(bp_median(v2, 4) == 13, "median of 4 (mean of the middle two, rounded)");
    uint16_t v3[] = {7};
    CHECK(bp_median(v3, 1) == 7, "median of 1");
    CHECK(bp_pressure(216, 810) == 429, "pressure of the sample vector");
    CHECK(bp_pressure(0, 1023) == 0, "pressure without touch");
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
    test_device_rules(json_get(&v, "frames"));
    if (failures) {
        fprintf(stderr, "firmware host tests: %d of %d checks failed\n", failures, checks);
        return 1;
    }
    printf("firmware host tests: %d checks passed (vectors: %s)\n", checks, argv[1]);
    return 0;
}
