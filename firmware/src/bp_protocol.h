/* Serial protocol of the bridge (docs/protocol.md), in plain C so that the same
 * code runs on the ATmega328P and in the host unit tests.
 *
 * Wire: COBS(body) 0x00, body = version u8 | type u8 | seq u16 | payload | crc u16,
 * little-endian, CRC-16/CCITT-FALSE over everything before the CRC.
 * Fields are packed byte by byte, never through struct layout, so host and AVR
 * agree whatever the compiler's padding and endianness. */
#ifndef BP_PROTOCOL_H
#define BP_PROTOCOL_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define BP_PROTOCOL_VERSION 1u
#define BP_TYPE_STATUS 0x01u
#define BP_TYPE_SAMPLE 0x02u
#define BP_TYPE_SERVO 0x03u
#define BP_TYPE_CONFIG 0x04u

#define BP_STATUS_LEN 28u
#define BP_SAMPLE_LEN 18u
#define BP_SERVO_LEN 4u
#define BP_CONFIG_LEN 24u

#define BP_HEADER_LEN 4u
#define BP_CRC_LEN 2u
/* The longest body is a status frame (34 bytes); 64 leaves room and matches the
 * host codec, which gives up on a frame after MAX_ENCODED = 65 bytes. */
#define BP_MAX_BODY 64u
#define BP_MAX_ENCODED (BP_MAX_BODY + BP_MAX_BODY / 254u + 1u)

#define BP_FLAG_BOOT 0x01u
#define BP_FLAG_WATCHDOG 0x02u
#define BP_FLAG_CONFIGURED 0x04u

uint16_t bp_crc16(const uint8_t *data, size_t len, uint16_t crc);

/* COBS-encode len bytes into out (room for len + len/254 + 1); returns the length. */
size_t bp_cobs_encode(const uint8_t *in, size_t len, uint8_t *out);
/* Inverse of bp_cobs_encode; returns the decoded length, or -1 if malformed
 * (a 0x00 inside, or a block that runs past the end). out needs len bytes. */
int bp_cobs_decode(const uint8_t *in, size_t len, uint8_t *out);

typedef struct {
    uint8_t firmware_major, firmware_minor, flags, reserved;
    uint32_t uptime_ms, sample_period_us;
    uint16_t config_seq, crc_errors, framing_errors, unknown_frames, rejected_frames,
        watchdog_trips, commands, tx_dropped;
} bp_status_t;

typedef struct {
    uint32_t t_us;
    uint16_t x_counts, y_counts, z1_counts, z2_counts, pulse_x_us, pulse_y_us, command_seq;
} bp_sample_t;

typedef struct {
    uint16_t pulse_x_us, pulse_y_us;
} bp_servo_t;

typedef struct {
    uint32_t sample_period_us;
    uint8_t oversampling, reserved;
    uint16_t watchdog_timeout_ms;
    uint16_t pulse_min_us[2], pulse_max_us[2], level_pulse_us[2];
    uint32_t slew_us_per_s;
} bp_config_t;

void bp_pack_status(const bp_status_t *m, uint8_t *p);
void bp_pack_sample(const bp_sample_t *m, uint8_t *p);
void bp_pack_servo(const bp_servo_t *m, uint8_t *p);
void bp_pack_config(const bp_config_t *m, uint8_t *p);
void bp_unpack_status(const uint8_t *p, bp_status_t *m);
void bp_unpack_sample(const uint8_t *p, bp_sample_t *m);
void bp_unpack_servo(const uint8_t *p, bp_servo_t *m);
void bp_unpack_config(const uint8_t *p, bp_config_t *m);

/* 1 if the device accepts this config (docs/protocol.md, 0x04 ranges). */
int bp_config_valid(const bp_config_t *c);

/* Body (header, payload, CRC) of one frame into body; returns its length. */
size_t bp_frame_body(uint8_t type, uint16_t seq, const uint8_t *payload, size_t len,
                     uint8_t *body);
/* One frame as it goes on the wire, delimiter included, into out
 * (BP_MAX_ENCODED + 1 bytes); returns its length. */
size_t bp_frame_encode(uint8_t type, uint16_t seq, const uint8_t *payload, size_t len,
                       uint8_t *out);

/* Stream of bytes in, frames out: what cannot be used is counted and dropped. */
typedef struct {
    uint16_t frames, framing, overruns, crc_errors, version_mismatches, unknown_types,
        bad_lengths;
} bp_deframer_stats_t;

typedef struct {
    uint8_t buf[BP_MAX_ENCODED];
    uint8_t len;
    uint8_t overrun; /* inside an overlong run: skip to the next delimiter */
    bp_deframer_stats_t stats;
    /* The last frame delivered. */
    uint8_t type;
    uint16_t seq;
    uint8_t payload[BP_MAX_BODY];
    uint8_t payload_len;
} bp_deframer_t;

void bp_deframer_init(bp_deframer_t *d);
/* Feed one byte; returns 1 when it completed a valid frame (in d->type, d->seq,
 * d->payload), 0 otherwise. */
int bp_deframer_feed(bp_deframer_t *d, uint8_t byte);

#ifdef __cplusplus
}
#endif
#endif
