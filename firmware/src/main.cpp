/* ballplate bridge firmware: Arduino Uno (ATmega328P, 16 MHz).
 *
 * A 4-wire resistive touch screen on A0..A3 and two hobby servos on D9/D10, bridged
 * to the host over the USB serial link with the protocol of docs/protocol.md.
 *
 * Plain avr-libc rather than the Arduino core: the core owns Timer0 for millis()
 * and its Serial class hides a full transmit buffer (which the status frame must
 * count as tx_dropped), while this firmware needs Timer1 for the servo PWM and a
 * sample clock of its own.
 *
 *   Timer1  fast PWM mode 14, TOP = ICR1 = 39999, prescaler 8: 0.5 us ticks, 20 ms
 *           period; OC1A (D9) drives servo x, OC1B (D10) servo y.
 *   Timer2  CTC every 100 us: the device clock (t_us, micros()) and the schedule of
 *           the samples, so the period never depends on how long loop work takes.
 *   USART0  115200 8N1, interrupt-driven ring buffers.
 *   ADC     AVCC reference, 125 kHz (prescaler 128), one conversion ~104 us.
 *   WDT     250 ms hardware watchdog: a hung firmware resets and boots level.
 */
#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/sleep.h>
#include <avr/wdt.h>
#include <util/delay.h>

#include "bp_device.h"
#include "bp_protocol.h"

#define FIRMWARE_MAJOR 1
#define FIRMWARE_MINOR 0

/* Touch screen on port C (pin map in README.md). */
#define XP PC0 /* A0, ADC0: X+ */
#define YP PC1 /* A1, ADC1: Y+ */
#define XM PC2 /* A2, ADC2: X- */
#define YM PC3 /* A3, ADC3: Y- */
#define SCREEN_MASK (_BV(XP) | _BV(YP) | _BV(XM) | _BV(YM))
/* The screen's layers and the RC filter on the sense line need time to settle
 * after a drive change; the first conversion after it is discarded as well. */
#define SETTLE_US 200
/* X is read this long before Y: one layer switch plus settling (protocol.md). */
#define X_TO_Y_US 2000ul
#define STATUS_PERIOD_MS 1000ul
/* The Y read comes this long before a servo frame starts (Timer1 BOTTOM, where
 * the double-buffered OCR1x load): time for the reads to finish and the sample to
 * go out (~4.5 ms), the host to answer and the command to come back (~1 ms), so
 * the answer drives the next pulse. Without this phase lock a command waits for a
 * frame start that falls anywhere in the period. */
#define SERVO_LEAD_US 17000ul
#define SERVO_FRAME_US 20000ul
/* No frame is decoded this close to a scheduled read: decoding a frame and answering
 * it would delay the read and jitter its timestamp. The longest is a config frame
 * with its status reply: with a 0.4 ms guard, configs at random phases delayed reads
 * by up to 0.25 ms in simavr, so that path takes ~0.65 ms. The bytes wait in the
 * 64-byte receive buffer (at 115200 baud, 12 bytes per ms). */
#define DECODE_GUARD_US 1000
/* The main loop does not sleep this close to a read but waits for its instant. */
#define WAKE_GUARD_US 400
#define TICK_US 100u

/* ---------------------------------------------------------------- the clock */
static volatile uint32_t g_tick_us; /* us since boot at the last tick (wraps at 2^32) */
static volatile uint32_t g_ms;      /* ms since boot, for uptime_ms */
static volatile uint8_t g_ms_div;

ISR(TIMER2_COMPA_vect)
{
    g_tick_us += TICK_US;
    if (++g_ms_div == 10) {
        g_ms_div = 0;
        g_ms++;
    }
}

static uint32_t micros_now(void)
{
    uint8_t sreg = SREG;
    cli();
    uint32_t us = g_tick_us;
    uint8_t t = TCNT2;
    /* A tick that matched but whose interrupt has not run yet. */
    if ((TIFR2 & _BV(OCF2A)) && t < 100)
        us += TICK_US;
    SREG = sreg;
    return us + t / 2u;
}

static uint32_t millis_now(void)
{
    uint8_t sreg = SREG;
    cli();
    uint32_t ms = g_ms;
    SREG = sreg;
    return ms;
}

/* ---------------------------------------------------------------- the UART */
#define RX_SIZE 64u
#define TX_SIZE 128u
static volatile uint8_t rx_buf[RX_SIZE], rx_head, rx_tail;
static volatile uint8_t tx_buf[TX_SIZE], tx_head, tx_tail;
static volatile uint16_t rx_overflows;

ISR(USART_RX_vect)
{
    uint8_t b = UDR0;
    uint8_t next = (uint8_t)((rx_head + 1u) & (RX_SIZE - 1u));
    if (next == rx_tail) {
        rx_overflows++; /* the deframer then sees a broken frame and counts it */
        return;
    }
    rx_buf[rx_head] = b;
    rx_head = next;
}

ISR(USART_UDRE_vect)
{
    if (tx_head == tx_tail) {
        UCSR0B &= (uint8_t)~_BV(UDRIE0);
        return;
    }
    UDR0 = tx_buf[tx_tail];
    tx_tail = (uint8_t)((tx_tail + 1u) & (TX_SIZE - 1u));
}

static void uart_init(void)
{
    /* 115200 with U2X: UBRR = 16, -0.8 % error (as the Arduino core sets it). */
    UCSR0A = _BV(U2X0);
    UBRR0 = 16;
    UCSR0C = _BV(UCSZ01) | _BV(UCSZ00);
    UCSR0B = _BV(RXEN0) | _BV(TXEN0) | _BV(RXCIE0);
}

/* Queue n bytes whole or not at all: a frame cut in half would cost the host a
 * framing error on top of the lost frame. */
static uint8_t uart_send(const uint8_t *p, uint8_t n)
{
    uint8_t used = (uint8_t)((tx_head - tx_tail) & (TX_SIZE - 1u));
    if (n > TX_SIZE - 1u - used)
        return 0;
    uint8_t h = tx_head;
    for (uint8_t i = 0; i < n; i++) {
        tx_buf[h] = p[i];
        h = (uint8_t)((h + 1u) & (TX_SIZE - 1u));
    }
    cli();
    tx_head = h;
    UCSR0B |= _BV(UDRIE0);
    sei();
    return 1;
}

static int uart_read(void)
{
    if (rx_head == rx_tail)
        return -1;
    uint8_t b = rx_buf[rx_tail];
    rx_tail = (uint8_t)((rx_tail + 1u) & (RX_SIZE - 1u));
    return b;
}

/* ---------------------------------------------------------------- the servos */
static void pwm_init(void)
{
    DDRB |= _BV(PB1) | _BV(PB2);
    ICR1 = 39999u;
    TCCR1A = _BV(COM1A1) | _BV(COM1B1) | _BV(WGM11);
    TCCR1B = _BV(WGM13) | _BV(WGM12) | _BV(CS11);
}

static void pwm_set(const uint16_t pulse_us[2])
{
    /* High from BOTTOM through the compare match: (OCR + 1) half-microsecond ticks.
     * OCR1x is double-buffered and loads at BOTTOM, so a pulse is never cut. */
    OCR1A = (uint16_t)(2u * pulse_us[0] - 1u);
    OCR1B = (uint16_t)(2u * pulse_us[1] - 1u);
}

/* ---------------------------------------------------------------- the screen */
static uint16_t adc_read(uint8_t channel)
{
    ADMUX = (uint8_t)(_BV(REFS0) | channel);
    ADCSRA |= _BV(ADSC);
    while (ADCSRA & _BV(ADSC)) {
    }
    return ADC;
}

/* drive_hi / drive_lo are outputs at 5 V / 0 V, every other screen pin floats. */
static void screen_drive(uint8_t drive_hi, uint8_t drive_lo)
{
    PORTC = (uint8_t)((PORTC & ~SCREEN_MASK) | _BV(drive_hi));
    DDRC = (uint8_t)((DDRC & ~SCREEN_MASK) | _BV(drive_hi) | _BV(drive_lo));
    _delay_us(SETTLE_US);
}

static void screen_release(void)
{
    DDRC &= (uint8_t)~SCREEN_MASK;
    PORTC &= (uint8_t)~SCREEN_MASK;
}

/* One read: the first conversion after the drive change is discarded, then the
 * median of n rejects the spikes a light touch produces. */
static uint16_t screen_read(uint8_t channel, uint8_t n)
{
    uint16_t v[16];
    adc_read(channel);
    for (uint8_t i = 0; i < n; i++)
        v[i] = adc_read(channel);
    return bp_median(v, n);
}

/* ---------------------------------------------------------------- the device */
static bp_config_t config;
static bp_deframer_t rx;
static uint16_t tx_seq, config_seq, command_seq;
static uint16_t pulses[2];
static uint8_t configured, watchdog;
static uint16_t rejected, unknown_dir, trips, commands, tx_dropped;
static uint32_t last_command_us, last_y_us, next_y_us, next_status_ms;
static uint8_t x_done, status_due;
static uint16_t x_counts;

static void send_frame(uint8_t type, const uint8_t *payload, uint8_t len, uint8_t is_sample)
{
    uint8_t wire[BP_MAX_ENCODED + 1];
    uint8_t n = (uint8_t)bp_frame_encode(type, tx_seq++, payload, len, wire);
    if (!uart_send(wire, n) && is_sample)
        tx_dropped++;
}

static void send_status(uint8_t boot)
{
    bp_status_t s;
    const bp_deframer_stats_t *st = &rx.stats;
    s.firmware_major = FIRMWARE_MAJOR;
    s.firmware_minor = FIRMWARE_MINOR;
    s.flags = (uint8_t)((boot ? BP_FLAG_BOOT : 0) | (watchdog ? BP_FLAG_WATCHDOG : 0)
                        | (configured ? BP_FLAG_CONFIGURED : 0));
    s.reserved = 0;
    s.uptime_ms = millis_now();
    s.sample_period_us = config.sample_period_us;
    s.config_seq = config_seq;
    s.crc_errors = st->crc_errors;
    s.framing_errors = (uint16_t)(st->framing + st->overruns);
    s.unknown_frames = (uint16_t)(st->unknown_types + st->bad_lengths
                                  + st->version_mismatches + unknown_dir);
    s.rejected_frames = rejected;
    s.watchdog_trips = trips;
    s.commands = commands;
    s.tx_dropped = tx_dropped;
    uint8_t p[BP_STATUS_LEN];
    bp_pack_status(&s, p);
    send_frame(BP_TYPE_STATUS, p, BP_STATUS_LEN, 0);
}

static void apply(uint16_t target_x, uint16_t target_y)
{
    pulses[0] = bp_limit_pulse(&config, 0, pulses[0], target_x);
    pulses[1] = bp_limit_pulse(&config, 1, pulses[1], target_y);
    pwm_set(pulses);
}

static void on_frame(void)
{
    if (rx.type == BP_TYPE_SERVO) {
        bp_servo_t c;
        bp_unpack_servo(rx.payload, &c);
        apply(c.pulse_x_us, c.pulse_y_us);
        command_seq = rx.seq;
        commands++;
        last_command_us = micros_now();
        watchdog = 0;
    } else if (rx.type == BP_TYPE_CONFIG) {
        bp_config_t c;
        bp_unpack_config(rx.payload, &c);
        if (bp_config_valid(&c)) {
            config = c;
            config_seq = rx.seq;
            configured = 1;
            if (!x_done) /* from the last sample, so it applies from the next one */
                next_y_us = last_y_us + config.sample_period_us;
        } else {
            rejected++;
        }
        send_status(0);
    } else {
        unknown_dir++; /* a device-to-host frame sent to the device */
    }
}

static void sample_x(void)
{
    screen_drive(XP, XM);
    x_counts = screen_read(YP, config.oversampling);
    screen_release();
    x_done = 1;
}

static void sample_y(void)
{
    uint32_t t_us = micros_now();
    uint8_t n = config.oversampling;
    screen_drive(YP, YM);
    uint16_t y = screen_read(XP, n);
    screen_drive(YP, XM);
    uint16_t z1 = screen_read(XP, n);
    uint16_t z2 = screen_read(YM, n);
    screen_release();
    if (watchdog) /* slew towards level, one period's step at a time */
        apply(config.level_pulse_us[0], config.level_pulse_us[1]);
    bp_sample_t s;
    s.t_us = t_us;
    /* Contact is decided here: without it, the positions are noise. */
    uint8_t contact = bp_pressure(z1, z2) >= BP_CONTACT_THRESHOLD;
    s.x_counts = contact ? x_counts : 0u;
    s.y_counts = contact ? y : 0u;
    s.z1_counts = z1;
    s.z2_counts = z2;
    s.pulse_x_us = pulses[0];
    s.pulse_y_us = pulses[1];
    s.command_seq = command_seq;
    uint8_t p[BP_SAMPLE_LEN];
    bp_pack_sample(&s, p);
    send_frame(BP_TYPE_SAMPLE, p, BP_SAMPLE_LEN, 1);
    x_done = 0;
    last_y_us = next_y_us;
    next_y_us += config.sample_period_us;
    /* Late by a whole period or more (a long stall): skip, never burst. */
    while ((int32_t)(micros_now() - (next_y_us - X_TO_Y_US)) > 0)
        next_y_us += config.sample_period_us;
}

static uint32_t next_read_us(void) { return x_done ? next_y_us : next_y_us - X_TO_Y_US; }

static uint8_t read_within(int32_t guard_us)
{
    return (int32_t)(next_read_us() - micros_now()) < guard_us;
}

static void poll_schedule(void)
{
    uint32_t now = micros_now();
    if (!x_done && (int32_t)(now - (next_y_us - X_TO_Y_US)) >= 0) {
        sample_x();
    } else if (x_done && (int32_t)(now - next_y_us) >= 0) {
        sample_y();
        /* The status goes out right after a sample: building it takes ~0.2 ms,
         * which would otherwise delay a read that falls due meanwhile. */
        if (status_due) {
            status_due = 0;
            send_status(0);
        }
    }
    now = micros_now();
    if (!watchdog && now - last_command_us >= (uint32_t)config.watchdog_timeout_ms * 1000u) {
        watchdog = 1;
        trips++;
    }
    uint32_t ms = millis_now();
    if ((int32_t)(ms - next_status_ms) >= 0) {
        next_status_ms += STATUS_PERIOD_MS;
        status_due = 1;
    }
}

int main(void)
{
    MCUSR = 0;
    wdt_disable();
    bp_default_config(&config);
    bp_deframer_init(&rx);
    pulses[0] = config.level_pulse_us[0];
    pulses[1] = config.level_pulse_us[1];
    pwm_set(pulses);
    pwm_init();
    screen_release();
    ADCSRA = _BV(ADEN) | _BV(ADPS2) | _BV(ADPS1) | _BV(ADPS0);
    /* Timer2: CTC, prescaler 8 (0.5 us), 200 counts = one 100 us tick. */
    TCCR2A = _BV(WGM21);
    OCR2A = 199;
    TIMSK2 = _BV(OCIE2A);
    TCCR2B = _BV(CS21);
    uart_init();
    watchdog = 1; /* no command yet: the plate is held level */
    sei();

    uint8_t zero = 0;
    uart_send(&zero, 1); /* ends whatever the host had buffered */
    send_status(1);
    next_status_ms = STATUS_PERIOD_MS;
    /* Both timers count 0.5 us ticks of the one crystal, so this phase holds. */
    cli();
    uint32_t now = micros_now();
    uint32_t since_bottom_us = TCNT1 / 2u;
    sei();
    next_y_us = now - since_bottom_us + SERVO_FRAME_US - SERVO_LEAD_US;
    while ((int32_t)(next_y_us - X_TO_Y_US - now) <= 0)
        next_y_us += SERVO_FRAME_US;
    last_y_us = next_y_us - config.sample_period_us;
    wdt_enable(WDTO_250MS);

    set_sleep_mode(SLEEP_MODE_IDLE);
    for (;;) {
        wdt_reset();
        int b;
        while (!read_within(DECODE_GUARD_US) && (b = uart_read()) >= 0)
            if (bp_deframer_feed(&rx, (uint8_t)b))
                on_frame();
        /* A read that is near is waited for here, not asleep: woken by whichever
         * interrupt came first after it fell due (the 100 us tick, or a received
         * byte), it would begin up to 100 us late and jitter the sample's timestamp
         * by as much. */
        if (read_within(WAKE_GUARD_US)) {
            uint32_t due = next_read_us();
            while ((int32_t)(micros_now() - due) < 0) {
            }
        }
        poll_schedule();
        /* Sleep until the next interrupt (the 100 us tick at the latest); checking
         * for input with interrupts off closes the race with the RX interrupt. */
        uint8_t near = read_within(WAKE_GUARD_US);
        cli();
        if (rx_head == rx_tail && !near) {
            sleep_enable();
            sei();
            sleep_cpu();
            sleep_disable();
        }
        sei();
    }
}
