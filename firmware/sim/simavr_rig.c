/* simavr_rig: the firmware ELF on a simulated ATmega328P, wired to a simulated rig.
 *
 *   simavr_rig FIRMWARE.elf LINK
 *
 * - UART0 is on a pseudo-terminal; LINK is a symlink to its slave, the device the
 *   host's driver opens. Opening it resets the AVR, as the Uno's DTR line does, and
 *   holds it 0.2 s (AVR time standing still), as the Uno's bootloader would.
 *   Host bytes reach the UART at the line rate (115200 baud, 10 bits a byte).
 * - The ADC inputs get the voltages of the 4-wire touch screen: which layer is
 *   driven is read from DDRC/PORTC at each conversion start, the sense line settles
 *   with an RC time constant after each drive change, a floating line reads 0 V.
 * - The servo pulses: at each rising edge of OC1A (PB1) and OC1B (PB2), the start
 *   of a 20 ms period, the width that period's pulse gets from OCR1x.
 * - AVR time is paced to the wall clock: the simulation never runs ahead of real
 *   time, so the host sees a real-time device. It waits for a stalled host: see
 *   "Waiting for a stalled host" below.
 *
 * The plant lives in the parent process (ballplate_sim.simavr_rig, Python), which
 * talks to this program over its stdin/stdout. Every message is one type byte and
 * little-endian fields; t is AVR time in ns since this program started (it keeps
 * counting across resets):
 *
 *   to the plant    'P' t:u64 axis:u8 width_ns:u32   a servo pulse starts
 *                   'S' t:u64                        screen reading wanted now; the
 *                                                    plant answers 'V' before the
 *                                                    AVR runs on
 *                   'T' t:u64 byte:u8                the firmware wrote a byte to UDR0
 *                   'R' t:u64 byte:u8                a byte reached the UART's input
 *                   'B' t:u64                        the host opened the port: reset
 *                   'W' t:u64 wait_us:u32 gone:u8    the AVR waited this long (wall
 *                                                    time) for a stalled host;
 *                                                    gone = 1: it fell silent
 *   from the plant  'V' x:u16 y:u16 z:u16            screen counts (x, y, pressure)
 *                   'I' n:u8 bytes                   bytes to put on the UART's input
 *                                                    line, after the host's (faults)
 *
 * Messages to the plant come in AVR time order. */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <poll.h>
#include <pty.h>
#include <signal.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include <avr_adc.h>
#include <avr_ioport.h>
#include <avr_uart.h>
#include <sim_avr.h>
#include <sim_elf.h>

#define F_CPU 16000000ull
#define BAUD 115200ull
#define CYCLES_PER_BYTE (F_CPU * 10ull / BAUD) /* start + 8 data + stop */
#define VREF_MV 5000u
/* ATmega328P data-space addresses (datasheet, register summary). */
#define DDRC_ADDR 0x27
#define PORTC_ADDR 0x28
#define XP 0
#define YP 1
#define XM 2
#define YM 3
/* Sense-line settling after a drive change: screen resistance into the 10 nF
 * filter capacitor a 4-wire controller puts there. */
#define SETTLE_TAU_NS 30000.0

static avr_t *avr;
static uint64_t cycle_base; /* cycles before the last reset */
static int master = -1;
static int host_open;
static volatile sig_atomic_t stop;

static uint8_t rxq[4096]; /* host → device bytes waiting for the line */
static size_t rxq_len;
static uint64_t next_feed;

static unsigned long tx_lost; /* device → host bytes the pty did not take */

/* Waiting for a stalled host. Here the host shares the machine's CPUs with this
 * simulation, and a busy machine can stop it for hundreds of ms, which no real host
 * on its own computer sees: the firmware's 200 ms command watchdog would level the
 * plate and the ball roll off. So the AVR does not run more than HOST_STALL_CYCLES
 * past the last frame that came from a commanding host; past that it waits, AVR
 * time (the plant's time too) standing still, until the next host frame comes in.
 * Shorter delays are left as they are: an answer that misses its servo frame drives
 * the next one, as on a rig. A host silent for HOST_GONE_NS of wall time (stopped)
 * is not waited for until it commands again, so the firmware's own watchdog still
 * sees a host stop; nor is a host that has not commanded since the reset (the
 * driver configures the device before any controller is up). */
#define COMMAND_TYPE 0x03
#define HOST_STALL_CYCLES (100ull * F_CPU / 1000ull)
#define HOST_GONE_NS 2000000000ull
#define STEP_CYCLES (F_CPU / 1000ull) /* 1 ms */
static uint64_t gate_cycle = UINT64_MAX; /* waiting for the host from this cycle on */
static int host_gone = 1;                 /* not waited for until it commands */
static uint64_t wait_since_ns;            /* wall time the wait began; 0: none */

/* Which frame a byte stream carries: COBS(version | type | …) 0x00, and with a code
 * byte of 3 or more the two bytes after it are the body's first two, so the type is
 * the third byte on the wire. */
struct frame_type {
    unsigned pos;          /* bytes of this frame so far */
    uint8_t code, type;
};

/* Feeds one byte; returns the type of the frame it ends (0: none, or not a frame). */
static uint8_t frame_type_feed(struct frame_type *f, uint8_t b)
{
    if (b != 0) {
        if (f->pos == 0)
            f->code = b;
        else if (f->pos == 2)
            f->type = b;
        f->pos++;
        return 0;
    }
    uint8_t type = f->pos >= 3 && f->code >= 3 ? f->type : 0;
    f->pos = 0;
    return type;
}

static struct frame_type rx_frame; /* host → device */

static uint64_t sim_cycles(void) { return cycle_base + avr->cycle; }
static uint64_t sim_ns(void) { return sim_cycles() * 1000ull / (F_CPU / 1000000ull); }

/* ------------------------------------------------------------ the plant channel */
static uint8_t inbuf[8192];
static size_t inlen;

static FILE *chan; /* to the plant: the original stdout (simavr logs go to fd 1) */

static void put(const void *p, size_t n) { fwrite(p, 1, n, chan); }

static void msg_head(char type)
{
    uint64_t t = sim_ns();
    put(&type, 1);
    put(&t, 8);
}

static void queue_rx(const uint8_t *p, size_t n)
{
    if (n > sizeof rxq - rxq_len)
        n = sizeof rxq - rxq_len; /* a real line would drop them as well */
    memcpy(rxq + rxq_len, p, n);
    rxq_len += n;
}

/* Handle complete messages from the plant; returns 1 if a 'V' was among them
 * (then *v holds it). */
static int parse_plant(uint16_t v[3])
{
    int got_v = 0;
    size_t i = 0;
    for (;;) {
        if (i >= inlen)
            break;
        uint8_t type = inbuf[i];
        if (type == 'V') {
            if (inlen - i < 7)
                break;
            memcpy(v, inbuf + i + 1, 6);
            i += 7;
            got_v = 1;
        } else if (type == 'I') {
            if (inlen - i < 2 || inlen - i < 2u + inbuf[i + 1])
                break;
            queue_rx(inbuf + i + 2, inbuf[i + 1]);
            i += 2u + inbuf[i + 1];
        } else {
            fprintf(stderr, "simavr_rig: unknown message 0x%02x from the plant\n", type);
            exit(1);
        }
    }
    memmove(inbuf, inbuf + i, inlen - i);
    inlen -= i;
    return got_v;
}

static int read_plant(void)
{
    ssize_t n = read(STDIN_FILENO, inbuf + inlen, sizeof inbuf - inlen);
    if (n == 0) {
        stop = 1; /* the plant went away */
        return 0;
    }
    if (n < 0)
        return errno == EAGAIN || errno == EINTR ? 0 : (stop = 1, 0);
    inlen += (size_t)n;
    return 1;
}

static void screen_counts(uint16_t v[3])
{
    msg_head('S');
    fflush(chan);
    while (!stop) {
        if (parse_plant(v))
            return;
        struct pollfd p = {STDIN_FILENO, POLLIN, 0};
        poll(&p, 1, -1);
        read_plant();
    }
    exit(0);
}

/* ------------------------------------------------------------ the touch screen */
static int drive_key = -1;     /* DDRC/PORTC screen bits of the current drive */
static uint64_t drive_since_ns; /* when that drive was set */
static uint16_t counts[3];      /* the screen's reading for this drive */

static int bit(uint8_t r, int b) { return (r >> b) & 1; }

/* The voltage the sense channel shows under the current drive, in mV. */
static uint32_t sense_mv(uint8_t channel)
{
    uint8_t ddr = avr->data[DDRC_ADDR], port = avr->data[PORTC_ADDR];
    int key = (ddr & 0x0F) << 4 | (port & 0x0F);
    uint64_t now = sim_ns();
    if (key != drive_key) {
        drive_key = key;
        drive_since_ns = now;
        /* One screen reading (x, y, pressure) per layer drive; the pressure drive
         * that follows the Y drive reuses the Y reading (0.7 ms later, the ball
         * has not moved measurably): one plant round trip fewer per sample. */
        int z_drive = bit(ddr, YP) && bit(port, YP) && bit(ddr, XM) && !bit(port, XM)
                      && !bit(ddr, XP) && !bit(ddr, YM);
        if ((ddr & 0x0F) && !z_drive)
            screen_counts(counts);
    }
#define HI(p) (bit(ddr, p) && bit(port, p))
#define LO(p) (bit(ddr, p) && !bit(port, p))
#define IN(p) (!bit(ddr, p))
    double target; /* counts */
    if (HI(XP) && LO(XM) && IN(YP) && IN(YM) && (channel == YP || channel == YM))
        target = counts[0]; /* X layer driven, Y layer senses x */
    else if (HI(YP) && LO(YM) && IN(XP) && IN(XM) && (channel == XP || channel == XM))
        target = counts[1];
    else if (HI(YP) && LO(XM) && IN(XP) && IN(YM) && (channel == XP || channel == YM)) {
        /* Pressure: z = 1023 − (z2 − z1), split as the driver's tests expect. */
        uint16_t z = counts[2], z1 = z / 2;
        target = channel == XP ? z1 : z1 + 1023 - z;
    } else
        target = 0.0; /* floating or driven: nothing a firmware should read */
    double settled = 1.0 - exp(-(double)(now - drive_since_ns) / SETTLE_TAU_NS);
    /* Mid-step voltage of that count: the ADC's floor(V·1024/Vref) gives it back. */
    return (uint32_t)((target * settled + 0.5) * VREF_MV / 1024.0);
}

static avr_irq_t *adc_irq;

static void on_adc_trigger(avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)param;
    /* simavr packs the mux into the value through a union with a uint32_t. */
    union {
        avr_adc_mux_t mux;
        uint32_t v;
    } e = {.v = value};
    avr_adc_mux_t mux = e.mux;
    if (mux.kind != ADC_MUX_SINGLE || mux.src > 7)
        return;
    avr_raise_irq(adc_irq + ADC_IRQ_ADC0 + mux.src, sense_mv((uint8_t)mux.src));
}

/* ------------------------------------------------------------ the servos */
/* Timer1 registers (data space). simavr 1.6 does not re-time the compare output
 * after an OCR1x write in fast PWM mode (the pin keeps the width it had when the
 * mode was set), so the width is taken where the hardware takes it: OCR1x as its
 * double buffer loads at BOTTOM, i.e. at each rising edge of the pin. */
#define TCCR1A_ADDR 0x80
#define TCCR1B_ADDR 0x81
#define OCR1AL_ADDR 0x88
static const uint16_t prescale[8] = {0, 1, 8, 64, 256, 1024, 0, 0};

static uint16_t reg16(int addr) { return (uint16_t)(avr->data[addr] | avr->data[addr + 1] << 8); }

static void on_pwm_pin(avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    int axis = (int)(intptr_t)param; /* 0: OC1A (PB1), 1: OC1B (PB2) */
    uint8_t com = (avr->data[TCCR1A_ADDR] >> (axis ? 4 : 6)) & 3;
    uint16_t div = prescale[avr->data[TCCR1B_ADDR] & 7];
    if (!value || com != 2 || div == 0) /* a period starts; non-inverting output */
        return;
    uint32_t ticks = reg16(OCR1AL_ADDR + 2 * axis) + 1u;
    uint32_t width_ns = (uint32_t)((uint64_t)ticks * div * 1000000000ull / F_CPU);
    uint8_t a = (uint8_t)axis;
    msg_head('P');
    put(&a, 1);
    put(&width_ns, 4);
}

/* ------------------------------------------------------------ the UART */
static avr_irq_t *uart_irq;

static void on_uart_out(avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)param;
    uint8_t b = (uint8_t)value;
    msg_head('T');
    put(&b, 1);
    /* Straight to the pty: held until the end of a pacing step, a byte would reach
     * the host up to that step late. A host that does not read loses it, as on a
     * full line. */
    if (host_open && write(master, &b, 1) != 1)
        tx_lost++;
}

static void wire_up(void)
{
    adc_irq = avr_io_getirq(avr, AVR_IOCTL_ADC_GETIRQ, 0);
    avr_irq_register_notify(adc_irq + ADC_IRQ_OUT_TRIGGER, on_adc_trigger, NULL);
    for (int axis = 0; axis < 2; axis++)
        avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('B'), 1 + axis),
                                on_pwm_pin, (void *)(intptr_t)axis);
    uart_irq = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), 0);
    avr_irq_register_notify(uart_irq + UART_IRQ_OUTPUT, on_uart_out, NULL);
    /* No stdio echo of the UART: its bytes are binary frames. */
    uint32_t flags = 0;
    avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
    flags &= ~AVR_UART_FLAG_STDIO;
    avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
}

/* The Uno's bootloader runs for ~0.5 s after a DTR reset before the sketch starts; the
 * host's open has long finished by then. Without a wait here the firmware's hello
 * could reach the pty before the opener's own input flush (pyserial flushes at the
 * end of open()) and be lost. AVR time stands still meanwhile, as in a stall. */
#define BOOT_HOLD_NS 200000000ull
static uint64_t boot_hold_until_ns; /* 0: not holding */
static uint64_t wall_ns(void);

static void reset_device(void)
{
    uint64_t before = avr->cycle;
    avr_reset(avr);
    cycle_base += before - avr->cycle;
    rxq_len = 0;
    drive_key = -1;
    rx_frame.pos = 0;
    gate_cycle = UINT64_MAX;
    host_gone = 1;
    msg_head('B');
    boot_hold_until_ns = wall_ns() + BOOT_HOLD_NS;
}

/* ------------------------------------------------------------ the pty */
static void open_pty(const char *link)
{
    int slave;
    if (openpty(&master, &slave, NULL, NULL, NULL) < 0) {
        perror("openpty");
        exit(1);
    }
    struct termios t;
    tcgetattr(slave, &t);
    cfmakeraw(&t); /* bytes pass untouched: no echo, no CR/LF translation */
    tcsetattr(slave, TCSANOW, &t);
    const char *path = ttyname(slave);
    char tmp[4096];
    snprintf(tmp, sizeof tmp, "%s.tmp%d", link, (int)getpid());
    unlink(tmp);
    if (symlink(path, tmp) < 0 || rename(tmp, link) < 0) { /* atomic for the host */
        perror(link);
        exit(1);
    }
    close(slave);
    fcntl(master, F_SETFL, O_NONBLOCK);
    fprintf(stderr, "simavr_rig: device on %s (link %s)\n", path, link);
}

/* The master reports POLLHUP while no process has the slave open. */
static int slave_is_open(void)
{
    struct pollfd p = {master, POLLIN, 0};
    poll(&p, 1, 0);
    return !(p.revents & POLLHUP);
}

static uint64_t wall_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000000ull + (uint64_t)ts.tv_nsec;
}

/* The simulation jumps over sleeps; the main loop paces it to the wall clock. */
static void no_sleep(avr_t *a, avr_cycle_count_t how_long)
{
    (void)a;
    (void)how_long;
}

/* The AVR runs on: a host frame came in (gone = 0) or the host fell silent (1). */
static void end_wait(int gone)
{
    gate_cycle = UINT64_MAX;
    if (gone)
        host_gone = 1;
    if (!wait_since_ns)
        return;
    uint64_t us = (wall_ns() - wait_since_ns) / 1000ull;
    uint32_t wait_us = us > UINT32_MAX ? UINT32_MAX : (uint32_t)us;
    uint8_t g = (uint8_t)gone;
    msg_head('W');
    put(&wait_us, 4);
    put(&g, 1);
    wait_since_ns = 0;
}

static void on_signal(int sig)
{
    (void)sig;
    stop = 1;
}

int main(int argc, char **argv)
{
    if (argc != 3) {
        fprintf(stderr, "usage: %s FIRMWARE.elf LINK\n", argv[0]);
        return 2;
    }
    /* simavr prints its messages on stdout: keep that for the plant channel and
     * send anything printed on fd 1 to stderr. */
    chan = fdopen(dup(STDOUT_FILENO), "wb");
    dup2(STDERR_FILENO, STDOUT_FILENO);
    signal(SIGINT, on_signal);
    signal(SIGTERM, on_signal);
    signal(SIGPIPE, SIG_IGN);
    elf_firmware_t fw;
    memset(&fw, 0, sizeof fw);
    if (elf_read_firmware(argv[1], &fw) != 0) {
        fprintf(stderr, "simavr_rig: cannot read %s\n", argv[1]);
        return 1;
    }
    avr = avr_make_mcu_by_name("atmega328p");
    if (!avr) {
        fprintf(stderr, "simavr_rig: simavr has no atmega328p\n");
        return 1;
    }
    avr_init(avr);
    avr->frequency = (uint32_t)F_CPU;
    avr->vcc = avr->avcc = avr->aref = VREF_MV;
    avr->log = LOG_WARNING;
    avr_load_firmware(avr, &fw);
    avr->sleep = no_sleep;
    wire_up();
    open_pty(argv[2]);
    fcntl(STDIN_FILENO, F_SETFL, O_NONBLOCK);

    uint64_t wall0 = wall_ns(), sim0 = 0;
    while (!stop) {
        /* At most STEP_CYCLES at a time, so that the host's bytes are read within that
         * much AVR time of their arrival also while the AVR catches up after a wait. */
        int holding = boot_hold_until_ns && wall_ns() < boot_hold_until_ns;
        if (boot_hold_until_ns && !holding) { /* booted: AVR time runs on from here */
            boot_hold_until_ns = 0;
            wall0 = wall_ns();
            sim0 = sim_cycles();
        }
        uint64_t now_cycle = sim0 + (wall_ns() - wall0) * (F_CPU / 1000000ull) / 1000ull;
        uint64_t target = holding ? sim_cycles() : now_cycle;
        if (target > sim_cycles() + STEP_CYCLES)
            target = sim_cycles() + STEP_CYCLES;
        while (sim_cycles() < target && sim_cycles() < gate_cycle) {
            if (rxq_len && sim_cycles() >= next_feed) {
                avr_raise_irq(uart_irq + UART_IRQ_INPUT, rxq[0]);
                msg_head('R');
                put(&rxq[0], 1);
                memmove(rxq, rxq + 1, --rxq_len);
                next_feed = sim_cycles() + CYCLES_PER_BYTE;
            }
            int state = avr_run(avr);
            if (state == cpu_Done || state == cpu_Crashed) {
                fprintf(stderr, "simavr_rig: the AVR stopped (state %d) at %llu ns\n", state,
                        (unsigned long long)sim_ns());
                return 1;
            }
        }
        if (gate_cycle != UINT64_MAX && sim_cycles() >= gate_cycle && !wait_since_ns)
            wait_since_ns = wall_ns(); /* the host is late */
        fflush(chan);

        struct pollfd fds[2] = {{STDIN_FILENO, POLLIN, 0}, {master, POLLIN, 0}};
        int nfds = host_open ? 2 : 1;
        int behind = !holding && sim_cycles() < now_cycle && sim_cycles() < gate_cycle;
        poll(fds, (nfds_t)nfds, behind ? 0 : 1); /* behind the wall clock: do not wait */
        if (fds[0].revents & (POLLIN | POLLHUP)) {
            uint16_t v[3];
            if (read_plant() && parse_plant(v)) {
                fprintf(stderr, "simavr_rig: a screen reading nobody asked for\n");
                return 1;
            }
        }
        if (host_open && (fds[1].revents & POLLIN)) {
            uint8_t buf[1024];
            ssize_t n = read(master, buf, sizeof buf);
            if (n > 0) {
                if (rxq_len == 0 && next_feed < sim_cycles())
                    next_feed = sim_cycles();
                queue_rx(buf, (size_t)n);
                for (ssize_t k = 0; k < n; k++) {
                    if (frame_type_feed(&rx_frame, buf[k]) == COMMAND_TYPE)
                        host_gone = 0;
                    if (buf[k] == 0) { /* a host frame is complete */
                        end_wait(0);
                        if (!host_gone)
                            gate_cycle = sim_cycles() + HOST_STALL_CYCLES;
                    }
                }
            }
        }
        if (wait_since_ns && wall_ns() - wait_since_ns > HOST_GONE_NS)
            end_wait(1);
        int is_open = slave_is_open();
        if (is_open && !host_open)
            reset_device(); /* DTR: opening the port resets the board */
        host_open = is_open;
        if (!host_open)
            end_wait(0);
    }
    unlink(argv[2]);
    if (tx_lost)
        fprintf(stderr, "simavr_rig: %lu bytes to the host were lost (pty full)\n", tx_lost);
    return 0;
}
