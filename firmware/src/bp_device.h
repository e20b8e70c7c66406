/* Device rules that do not touch the hardware (docs/protocol.md, "Device
 * behaviour"), in plain C so the host tests exercise the code the AVR runs. */
#ifndef BP_DEVICE_H
#define BP_DEVICE_H

#include <stdint.h>

#include "bp_protocol.h"

#ifdef __cplusplus
extern "C" {
#endif

/* Pressure below this is no contact: the sample then reports 0 for X and Y, as a
 * floating sense line would (the driver's default contact_threshold_counts). */
#define BP_CONTACT_THRESHOLD 60u
#define BP_ADC_MAX 1023u

/* The defaults in force at boot. */
void bp_default_config(bp_config_t *c);

/* Largest pulse change in one sample period: slew_us_per_s × period, at least 1. */
uint16_t bp_slew_step_us(const bp_config_t *c);

/* The pulse that servo axis (0 = x, 1 = y) moves to from prev when asked for
 * target: clipped to its [pulse_min, pulse_max], then to prev ± one slew step. */
uint16_t bp_limit_pulse(const bp_config_t *c, uint8_t axis, uint16_t prev, uint16_t target);

/* Median of n readings (sorts v in place); n even: the mean of the middle two. */
uint16_t bp_median(uint16_t *v, uint8_t n);

/* 1023 − (z2 − z1): larger is firmer, 0 without touch. */
uint16_t bp_pressure(uint16_t z1, uint16_t z2);

#ifdef __cplusplus
}
#endif
#endif
