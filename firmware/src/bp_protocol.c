/* See bp_protocol.h. */
#include "bp_protocol.h"

#include <string.h>

uint16_t bp_crc16(const uint8_t *data, size_t len, uint16_t crc)
{
    /* Bitwise rather than a 512-byte table: RAM is the Uno's scarcest resource and
     * a 36-byte frame costs well under 0.1 ms at 16 MHz. */
    while (len--) {
        crc ^= (uint16_t)(*data++) << 8;
        for (uint8_t i = 0; i < 8; i++)
            crc = (crc & 0x8000u) ? (uint16_t)((crc << 1) ^ 0x1021u) : (uint16_t)(crc << 1);
    }
    return crc;
}

size_t bp_cobs_encode(const uint8_t *in, size_t len, uint8_t *out)
{
    size_t code_at = 0, o = 1;
    uint8_t code = 1;
    for (size_t i = 0; i < len; i++) {
        if (in[i] == 0) {
            out[code_at] = code;
            code_at = o++;
            code = 1;
            continue;
        }
        out[o++] = in[i];
        if (++code == 0xFF) {
            out[code_at] = code;
            code = 1;
            /* A full block that ends the data closes it: no empty block after it. */
            if (i + 1 == len)
                return o;
            code_at = o++;
        }
    }
    out[code_at] = code;
    return o;
}

int bp_cobs_decode(const uint8_t *in, size_t len, uint8_t *out)
{
    size_t i = 0, o = 0;
    while (i < len) {
        uint8_t code = in[i];
        if (code == 0)
            return -1;
        size_t end = i + code;
        if (end > len)
            return -1;
        for (size_t j = i + 1; j < end; j++) {
            if (in[j] == 0)
                return -1;
            out[o++] = in[j];
        }
        i = end;
        if (code != 0xFF && i < len)
            out[o++] = 0;
    }
    return (int)o;
}

static void put16(uint8_t *p, uint16_t v)
{
    p[0] = (uint8_t)v;
    p[1] = (uint8_t)(v >> 8);
}

static void put32(uint8_t *p, uint32_t v)
{
    put16(p, (uint16_t)v);
    put16(p + 2, (uint16_t)(v >> 16));
}

static uint16_t get16(const uint8_t *p)
{
    return (uint16_t)(p[0] | ((uint16_t)p[1] << 8));
}

static uint32_t get32(const uint8_t *p)
{
    return get16(p) | ((uint32_t)get16(p + 2) << 16);
}

void bp_pack_status(const bp_status_t *m, uint8_t *p)
{
    p[0] = m->firmware_major;
    p[1] = m->firmware_minor;
    p[2] = m->flags;
    p[3] = m->reserved;
    put32(p + 4, m->uptime_ms);
    put32(p + 8, m->sample_period_us);
    const uint16_t c[8] = {m->config_seq, m->crc_errors, m->framing_errors,
                           m->unknown_frames, m->rejected_frames, m->watchdog_trips,
                           m->commands, m->tx_dropped};
    for (uint8_t i = 0; i < 8; i++)
        put16(p + 12 + 2 * i, c[i]);
}

void bp_unpack_status(const uint8_t *p, bp_status_t *m)
{
    m->firmware_major = p[0];
    m->firmware_minor = p[1];
    m->flags = p[2];
    m->reserved = p[3];
    m->uptime_ms = get32(p + 4);
    m->sample_period_us = get32(p + 8);
    m->config_seq = get16(p + 12);
    m->crc_errors = get16(p + 14);
    m->framing_errors = get16(p + 16);
    m->unknown_frames = get16(p + 18);
    m->rejected_frames = get16(p + 20);
    m->watchdog_trips = get16(p + 22);
    m->commands = get16(p + 24);
    m->tx_dropped = get16(p + 26);
}

void bp_pack_sample(const bp_sample_t *m, uint8_t *p)
{
    put32(p, m->t_us);
    const uint16_t c[7] = {m->x_counts, m->y_counts, m->z1_counts, m->z2_counts,
                           m->pulse_x_us, m->pulse_y_us, m->command_seq};
    for (uint8_t i = 0; i < 7; i++)
        put16(p + 4 + 2 * i, c[i]);
}

void bp_unpack_sample(const uint8_t *p, bp_sample_t *m)
{
    m->t_us = get32(p);
    m->x_counts = get16(p + 4);
    m->y_counts = get16(p + 6);
    m->z1_counts = get16(p + 8);
    m->z2_counts = get16(p + 10);
    m->pulse_x_us = get16(p + 12);
    m->pulse_y_us = get16(p + 14);
    m->command_seq = get16(p + 16);
}

void bp_pack_servo(const bp_servo_t *m, uint8_t *p)
{
    put16(p, m->pulse_x_us);
    put16(p + 2, m->pulse_y_us);
}

void bp_unpack_servo(const uint8_t *p, bp_servo_t *m)
{
    m->pulse_x_us = get16(p);
    m->pulse_y_us = get16(p + 2);
}

void bp_pack_config(const bp_config_t *m, uint8_t *p)
{
    put32(p, m->sample_period_us);
    p[4] = m->oversampling;
    p[5] = m->reserved;
    put16(p + 6, m->watchdog_timeout_ms);
    for (uint8_t i = 0; i < 2; i++) {
        put16(p + 8 + 2 * i, m->pulse_min_us[i]);
        put16(p + 12 + 2 * i, m->pulse_max_us[i]);
        put16(p + 16 + 2 * i, m->level_pulse_us[i]);
    }
    put32(p + 20, m->slew_us_per_s);
}

void bp_unpack_config(const uint8_t *p, bp_config_t *m)
{
    m->sample_period_us = get32(p);
    m->oversampling = p[4];
    m->reserved = p[5];
    m->watchdog_timeout_ms = get16(p + 6);
    for (uint8_t i = 0; i < 2; i++) {
        m->pulse_min_us[i] = get16(p + 8 + 2 * i);
        m->pulse_max_us[i] = get16(p + 12 + 2 * i);
        m->level_pulse_us[i] = get16(p + 16 + 2 * i);
    }
    m->slew_us_per_s = get32(p + 20);
}

int bp_config_valid(const bp_config_t *c)
{
    if (c->sample_period_us < 2000u || c->sample_period_us > 1000000u)
        return 0;
    if (c->oversampling < 1u || c->oversampling > 16u)
        return 0;
    if (c->watchdog_timeout_ms < 10u || c->watchdog_timeout_ms > 10000u)
        return 0;
    for (uint8_t i = 0; i < 2; i++) {
        if (!(500u <= c->pulse_min_us[i] && c->pulse_min_us[i] <= c->level_pulse_us[i]
              && c->level_pulse_us[i] <= c->pulse_max_us[i] && c->pulse_max_us[i] <= 2500u))
            return 0;
    }
    return c->slew_us_per_s >= 1u;
}

size_t bp_frame_body(uint8_t type, uint16_t seq, const uint8_t *payload, size_t len,
                     uint8_t *body)
{
    body[0] = BP_PROTOCOL_VERSION;
    body[1] = type;
    put16(body + 2, seq);
    memcpy(body + BP_HEADER_LEN, payload, len);
    size_t n = BP_HEADER_LEN + len;
    put16(body + n, bp_crc16(body, n, 0xFFFFu));
    return n + BP_CRC_LEN;
}

size_t bp_frame_encode(uint8_t type, uint16_t seq, const uint8_t *payload, size_t len,
                       uint8_t *out)
{
    uint8_t body[BP_MAX_BODY];
    size_t n = bp_cobs_encode(body, bp_frame_body(type, seq, payload, len, body), out);
    out[n] = 0;
    return n + 1;
}

void bp_deframer_init(bp_deframer_t *d)
{
    memset(d, 0, sizeof *d);
}

static uint8_t payload_len_of(uint8_t type)
{
    switch (type) {
    case BP_TYPE_STATUS: return BP_STATUS_LEN;
    case BP_TYPE_SAMPLE: return BP_SAMPLE_LEN;
    case BP_TYPE_SERVO: return BP_SERVO_LEN;
    case BP_TYPE_CONFIG: return BP_CONFIG_LEN;
    default: return 0;
    }
}

/* One delimited chunk: 1 if it is a usable frame, else the reason is counted. */
static int decode_chunk(bp_deframer_t *d)
{
    uint8_t body[BP_MAX_ENCODED];
    int n = bp_cobs_decode(d->buf, d->len, body);
    if (n < (int)(BP_HEADER_LEN + BP_CRC_LEN)) {
        d->stats.framing++;
        return 0;
    }
    size_t m = (size_t)n - BP_CRC_LEN;
    if (get16(body + m) != bp_crc16(body, m, 0xFFFFu)) {
        d->stats.crc_errors++;
        return 0;
    }
    if (body[0] != BP_PROTOCOL_VERSION) {
        d->stats.version_mismatches++;
        return 0;
    }
    uint8_t want = payload_len_of(body[1]);
    if (want == 0) {
        d->stats.unknown_types++;
        return 0;
    }
    if (m - BP_HEADER_LEN != want) {
        d->stats.bad_lengths++;
        return 0;
    }
    d->type = body[1];
    d->seq = get16(body + 2);
    d->payload_len = want;
    memcpy(d->payload, body + BP_HEADER_LEN, want);
    d->stats.frames++;
    return 1;
}

int bp_deframer_feed(bp_deframer_t *d, uint8_t byte)
{
    if (byte != 0) {
        if (d->overrun)
            return 0;
        if (d->len == BP_MAX_ENCODED) {
            /* A lost delimiter: drop all of it up to the next 0x00, counted once. */
            d->stats.overruns++;
            d->len = 0;
            d->overrun = 1;
            return 0;
        }
        d->buf[d->len++] = byte;
        return 0;
    }
    int ok = 0;
    if (!d->overrun && d->len > 0) /* empty chunks are resync padding */
        ok = decode_chunk(d);
    d->len = 0;
    d->overrun = 0;
    return ok;
}
