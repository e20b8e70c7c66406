/* See bp_device.h. */
#include "bp_device.h"

void bp_default_config(bp_config_t *c)
{
    c->sample_period_us = 20000u;
    c->oversampling = 4u;
    c->reserved = 0u;
    c->watchdog_timeout_ms = 200u;
    for (uint8_t i = 0; i < 2; i++) {
        c->pulse_min_us[i] = 1000u;
        c->pulse_max_us[i] = 2000u;
        c->level_pulse_us[i] = 1500u;
    }
    c->slew_us_per_s = 8000u;
}

uint16_t bp_slew_step_us(const bp_config_t *c)
{
    /* 64-bit: slew_us_per_s may be any u32 and the period up to 1 s. */
    uint64_t step = (uint64_t)c->slew_us_per_s * c->sample_period_us / 1000000u;
    if (step < 1u)
        return 1u;
    return step > 0xFFFFu ? 0xFFFFu : (uint16_t)step;
}

uint16_t bp_limit_pulse(const bp_config_t *c, uint8_t axis, uint16_t prev, uint16_t target)
{
    uint16_t lo = c->pulse_min_us[axis], hi = c->pulse_max_us[axis];
    uint16_t want = target < lo ? lo : (target > hi ? hi : target);
    uint16_t step = bp_slew_step_us(c);
    if (want > prev && want - prev > step)
        return (uint16_t)(prev + step);
    if (want < prev && prev - want > step)
        return (uint16_t)(prev - step);
    return want;
}

uint16_t bp_median(uint16_t *v, uint8_t n)
{
    for (uint8_t i = 1; i < n; i++) {
        uint16_t x = v[i];
        uint8_t j = i;
        for (; j > 0 && v[j - 1] > x; j--)
            v[j] = v[j - 1];
        v[j] = x;
    }
    if (n & 1u)
        return v[n / 2];
    return (uint16_t)(((uint32_t)v[n / 2 - 1] + v[n / 2] + 1u) / 2u);
}

uint16_t bp_pressure(uint16_t z1, uint16_t z2)
{
    int32_t p = (int32_t)BP_ADC_MAX - ((int32_t)z2 - (int32_t)z1);
    return p < 0 ? 0u : (p > (int32_t)BP_ADC_MAX ? BP_ADC_MAX : (uint16_t)p);
}
