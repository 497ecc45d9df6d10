/* The firmware: start-up, the 10 kHz control interrupt, and the main loop.
 *
 * Two contexts, one direction of data each way:
 *   TIM6 interrupt (10 kHz, highest priority): read the AS5048A, run one
 *     sequence-controller cycle (core/sequence_controller.c), commutate the
 *     GBM5108 through the L6234, and every telemetry decimation store a
 *     snapshot for the main loop. Nothing here waits on anything but the SPI.
 *   main loop: the USB link (frames in, core/device.c's command handling,
 *     replies and telemetry out), the MAX21100 read once per IMU period, and
 *     whatever a command sets in motion. The interrupt pre-empts it at will.
 * The main loop asks the interrupt to start or stop through run_request; the
 * interrupt tells the main loop a run has finished through finished_event.
 * Everything shared is a single aligned word (atomic on the Cortex-M4) or a
 * ring / double buffer with one writer.
 */
#include <string.h>

#include "as5048a.h"
#include "board.h"
#include "commutation.h"
#include "device.h"
#include "protocol.h"
#include "sequence_controller.h"
#include "stm32f405.h"
#include "twin_params.h"
#include "usb_cdc.h"

/* The profile table fills the 64 KB CCM exactly: 16384 float32 = 163.84 s of
 * 10 ms steps (INFO table_capacity). The CPU reads it every control cycle. */
#define TABLE_CAPACITY 16384u
static float table[TABLE_CAPACITY] __attribute__((section(".ccm")));

static device_core dev;
static SequenceController sc;

/* ---- shared between the interrupt and the main loop ------------------------------------ */
enum { RUN_NONE = 0, RUN_START = 1, RUN_STOP = 2 };
static volatile uint32_t run_request;    /* main -> interrupt */
static volatile uint32_t finished_event; /* interrupt -> main: the table ended (not looping) */
static volatile uint32_t running;        /* the interrupt's own: the controller runs */
static volatile uint32_t tick;           /* control cycles since START (since power-on before) */
static volatile uint32_t telemetry_decimation = 10; /* 10000 / 1000 Hz, power-on */
static volatile uint32_t stream_idle;
static volatile uint32_t base_status; /* the device's range / loaded / loop bits, written by main */
static volatile uint32_t slip_now;
static volatile uint32_t done_clear; /* main -> interrupt: a new table is loaded, ST_DONE clears */

/* IMU sample: main writes the buffer the interrupt is not reading, then flips `imu_front`. */
typedef struct {
    int16_t gyro[3], accel[3];
    uint32_t number; /* sample count, to tell a fresh sample */
    uint32_t error;  /* the last read failed: counts stale */
} imu_sample;
static imu_sample imu_buf[2];
static volatile uint32_t imu_front;

/* Telemetry snapshots: the interrupt produces, the main loop encodes and sends. */
typedef struct {
    proto_telemetry t;
    uint32_t drops_before; /* snapshots lost just before this one (their seq numbers are used up) */
} snapshot;
#define SNAP_RING 32u
static snapshot snaps[SNAP_RING];
static volatile uint32_t snap_head, snap_tail;

/* Commutation: found at power-on by aligning the rotor (align_rotor). */
static uint16_t align_offset;
static int32_t align_direction = 1;
static bool align_ok;

/* Cycle counts of the last and the worst control interrupt, for a debugger
 * (DWT CYCCNT; the budget at 10 kHz is 16800). */
volatile uint32_t isr_cycles_last, isr_cycles_max, step_cycles_max;

/* ---- the control interrupt -------------------------------------------------------------- */
static void drive(float mc, uint16_t count)
{
    float duty[3];
    if (!align_ok) {
        duty[0] = duty[1] = duty[2] = 0.5f; /* no commutation without a known rotor angle */
    } else {
        uint16_t e = comm_electrical_counts(count, align_offset, align_direction);
        /* +90 electrical degrees: torque; the sign follows the phase order found at alignment. */
        comm_duties(comm_drive_fraction(mc) * (float)align_direction, e, 0.25f, duty);
    }
    pwm_set(duty);
}

static void motor_zero_volts(void)
{
    const float half[3] = {0.5f, 0.5f, 0.5f}; /* equal duties: 0 V across every winding */
    pwm_set(half);
}

void TIM6_DAC_IRQHandler(void)
{
    static uint16_t last_count;
    static uint16_t step_index = 0xFFFFu; /* PROTOCOL.md: 0xFFFF before any run */
    static uint32_t done, loop_run, final_pending, saturated_seen, encoder_error_seen, zero_next;
    static uint32_t last_imu_number = 0xFFFFFFFFu, drops_pending, saturated_before;
    uint32_t t0 = board_cycles();
    TIM6->SR = 0; /* clear UIF */

    uint16_t count;
    if (encoder_read(&count) == AS5048A_OK)
        last_count = count;
    else {
        count = last_count; /* a bad frame: hold the last good angle for this cycle */
        encoder_error_seen = 1;
    }

    uint32_t req = run_request;
    if (req == RUN_START) {
        tick = 0; /* PROTOCOL.md START: the first control cycle after START is tick 0 */
        running = 1;
        done = 0;
        loop_run = sc.loop;
        saturated_before = 0;
        pwm_enable(true);
        run_request = RUN_NONE;
    } else if (req == RUN_STOP) {
        if (running)
            final_pending = 1; /* one more frame shows how the run ended */
        running = 0;
        slip_now = 0;
        motor_zero_volts();
        run_request = RUN_NONE;
    }
    if (done_clear) {
        done = 0;
        done_clear = 0;
    }

    if (zero_next) { /* the cycle after the last one: 0 V (the twin's ctrl = 0 after done) */
        motor_zero_volts();
        zero_next = 0;
    }

    float mc = 0.0f;
    bool ran = running != 0;
    if (ran) {
        uint32_t ts = board_cycles();
        mc = sc_step(&sc, as5048a_angle_rad(count));
        uint32_t tc = board_cycles() - ts;
        if (tc > step_cycles_max)
            step_cycles_max = tc;
        drive(mc, count);
        step_index = (uint16_t)sc.cs;
        slip_now = sc_slip_cycles(&sc) > 0;
        if (sc.saturated_cycles != saturated_before) {
            saturated_before = sc.saturated_cycles;
            saturated_seen = 1;
        }
        if (sc.done) {
            /* The last step's time has passed: motor at 0 V from the next cycle (deviation 7). */
            running = 0;
            done = 1;
            final_pending = 1;
            finished_event = 1;
            zero_next = 1;
            /* the frame that shows the end carries no slip: the run is over (as the virtual device) */
        }
    }

    uint32_t decimation = telemetry_decimation;
    if (tick % decimation == 0u && (ran || stream_idle || final_pending)) {
        if (!ran)
            final_pending = 0;
        const imu_sample *im = &imu_buf[imu_front];
        uint32_t next = snap_head + 1u;
        if (next - snap_tail > SNAP_RING) {
            drops_pending++; /* the main loop is behind: this frame is lost, its seq used */
        } else {
            snapshot *s = &snaps[snap_head % SNAP_RING];
            proto_telemetry *t = &s->t;
            t->tick = tick;
            t->step_index = step_index;
            t->encoder_count = count;
            t->command = mc;
            memcpy(t->gyro_count, im->gyro, sizeof t->gyro_count);
            memcpy(t->accel_count, im->accel, sizeof t->accel_count);
            uint32_t st = base_status & ~(PROTO_ST_RUNNING | PROTO_ST_DONE | PROTO_ST_SLIP | PROTO_ST_LOOP);
            if (ran)
                st |= PROTO_ST_RUNNING;
            if (done && !ran)
                st |= PROTO_ST_DONE;
            if (loop_run)
                st |= PROTO_ST_LOOP;
            if (ran && slip_now)
                st |= PROTO_ST_SLIP;
            if (saturated_seen)
                st |= PROTO_ST_SATURATED;
            if (im->number != last_imu_number)
                st |= PROTO_ST_IMU_FRESH;
            if (im->error)
                st |= PROTO_ST_IMU_ERROR;
            if (encoder_error_seen)
                st |= PROTO_ST_ENCODER_ERROR;
            t->status = (uint16_t)st;
            s->drops_before = drops_pending;
            drops_pending = 0;
            saturated_seen = 0;
            encoder_error_seen = 0;
            last_imu_number = im->number;
            __asm__ volatile("dmb" ::: "memory");
            snap_head = next;
        }
    }
    tick++;

    uint32_t cycles = board_cycles() - t0;
    isr_cycles_last = cycles;
    if (cycles > isr_cycles_max)
        isr_cycles_max = cycles;
}

/* ---- start-up ---------------------------------------------------------------------------------- */
static void control_timer_start(void)
{
    RCC->APB1ENR |= RCC_APB1ENR_TIM6EN;
    (void)RCC->APB1ENR;
    TIM6->PSC = 0;
    /* 84 MHz x 100 us = 8400 ticks per control period (controller.toml's period). */
    TIM6->ARR = (uint32_t)((float)BOARD_TIM_APB1_HZ * TWIN_CONTROL_PERIOD_S + 0.5f) - 1u;
    TIM6->DIER = TIM_DIER_UIE;
    TIM6->CR1 = TIM_CR1_CEN;
    nvic_enable(TIM6_DAC_IRQn, BOARD_CONTROL_IRQ_PRIORITY);
}

/* Hold the stator field at an electrical angle and let the rotor settle there. */
static uint16_t hold_and_read(uint16_t electrical, uint32_t ms)
{
    float duty[3];
    comm_duties(ALIGN_DRIVE_FRACTION, electrical, 0.0f, duty);
    pwm_set(duty);
    board_delay_us(ms * 1000u);
    uint16_t c = 0;
    for (int tries = 0; tries < 10 && encoder_read(&c) != AS5048A_OK; tries++)
        ;
    return c;
}

/* Find the encoder count of electrical angle 0 and the phase order (the paper,
 * section III: "With the absolute encoder, it is possible to define the
 * initial pole"). The rotor turns by up to half an electrical turn, 1/22 rev. */
static void align_rotor(void)
{
    pwm_enable(true);
    uint16_t c0 = hold_and_read(0, ALIGN_HOLD_MS);
    uint16_t c1 = hold_and_read(COMM_COUNTS / 4u, ALIGN_HOLD_MS); /* +90 electrical degrees */
    (void)hold_and_read(0, ALIGN_HOLD_MS);
    int32_t moved = (int32_t)((c1 - c0) & (COMM_COUNTS - 1u));
    if (moved >= (int32_t)(COMM_COUNTS / 2u))
        moved -= (int32_t)COMM_COUNTS;
    /* A quarter electrical turn is 16384 / (4 x 11) = 372 counts; under a third of
     * that, the rotor did not follow (no supply, blocked, or a phase open). */
    align_ok = moved > 124 || moved < -124;
    align_direction = moved < 0 ? -1 : 1;
    align_offset = c0;
    motor_zero_volts();
    pwm_enable(false);
}

/* ---- main loop ------------------------------------------------------------------------------------- */
static uint16_t tx_seq;    /* every frame the device produces takes the next seq */
static bool tx_overflowed; /* a telemetry frame could not be queued since the last one sent */

static void send_frame(proto_frame *f, bool droppable)
{
    uint8_t out[PROTO_MAX_FRAME];
    f->version = PROTO_VERSION;
    f->seq = tx_seq++;
    size_t n = proto_encode_frame(f, out);
    if (!usb_cdc_configured())
        return; /* nobody listening: the frame is lost, its seq used */
    if (!droppable) {
        /* Replies are never dropped on purpose: wait for room (the USB interrupt drains). */
        uint32_t start = board_cycles();
        while (!usb_cdc_write(out, n) && board_cycles() - start < BOARD_SYSCLK_HZ / 20u) /* 50 ms */
            ;
        return;
    }
    if (!usb_cdc_write(out, n))
        tx_overflowed = true;
}

static uint16_t range_status(void)
{
    return (uint16_t)(device_status(&dev) & ~(PROTO_ST_RUNNING | PROTO_ST_DONE | PROTO_ST_SLIP));
}

static void carry_out(device_action a)
{
    switch (a) {
    case DEVICE_ACTION_START:
        /* The interrupt does not touch sc until it sees RUN_START. */
        if (!sc_init(&sc, &dev.controller, table, dev.table_points, dev.loop)) {
            device_finished(&dev); /* cannot happen after device.c's checks; never run on bad parameters */
            break;
        }
        run_request = RUN_START;
        break;
    case DEVICE_ACTION_STOP:
        run_request = RUN_STOP;
        break;
    case DEVICE_ACTION_IMU: {
        imu_sample *back = &imu_buf[imu_front ^ 1u];
        *back = imu_buf[imu_front];
        back->error = !imu_configure(&dev.imu);
        imu_front ^= 1u;
        break;
    }
    case DEVICE_ACTION_TELEMETRY:
        telemetry_decimation = device_telemetry_decimation(&dev);
        stream_idle = dev.stream_idle;
        break;
    case DEVICE_ACTION_NONE:
        break;
    }
    base_status = range_status();
}

/* Bytes in, frames out on each 0x00 (PROTOCOL.md 2.1 resynchronisation). */
static void poll_commands(void)
{
    static uint8_t frame[PROTO_MAX_ENCODED];
    static size_t len;
    static bool discarding;
    uint8_t buf[64];
    size_t n = usb_cdc_read(buf, sizeof buf);
    for (size_t i = 0; i < n; i++) {
        uint8_t b = buf[i];
        if (b != 0x00) {
            if (discarding)
                continue;
            if (len == PROTO_MAX_ENCODED) {
                discarding = true; /* over 255 bytes without a terminator */
                len = 0;
                continue;
            }
            frame[len++] = b;
            continue;
        }
        if (discarding || len == 0) { /* resynchronised, or an empty frame */
            discarding = false;
            len = 0;
            continue;
        }
        proto_frame reply;
        device_action a = device_handle_frame(&dev, frame, len, &reply);
        len = 0;
        if (reply.msg_id != 0)
            send_frame(&reply, false);
        if (reply.msg_id == PROTO_ACK && reply.m.ack.acked_msg_id == PROTO_PROFILE_END)
            done_clear = 1; /* DeviceCore clears done on a new table; so does the telemetry */
        carry_out(a);
    }
}

static void poll_imu(void)
{
    static uint32_t last_tick, number;
    uint32_t period = (uint32_t)(1.0f / (dev.imu.odr_hz * TWIN_CONTROL_PERIOD_S) + 0.5f); /* 10 at 1 kHz */
    uint32_t now = tick;
    if (now - last_tick < period && now >= last_tick)
        return;
    last_tick = now;
    imu_sample *back = &imu_buf[imu_front ^ 1u];
    int16_t g[3], a[3];
    if (imu_read(g, a)) {
        memcpy(back->gyro, g, sizeof g);
        memcpy(back->accel, a, sizeof a);
        back->number = ++number;
        back->error = 0;
    } else {
        *back = imu_buf[imu_front]; /* stale counts, flagged */
        back->error = 1;
    }
    __asm__ volatile("dmb" ::: "memory");
    imu_front ^= 1u;
}

static void poll_telemetry(void)
{
    while (snap_tail != snap_head) {
        snapshot s = snaps[snap_tail % SNAP_RING];
        __asm__ volatile("dmb" ::: "memory");
        snap_tail++;
        tx_seq = (uint16_t)(tx_seq + s.drops_before); /* lost frames keep their seq numbers */
        proto_frame f;
        f.msg_id = PROTO_TELEMETRY;
        f.m.telemetry = s.t;
        if (tx_overflowed || s.drops_before)
            f.m.telemetry.status |= PROTO_ST_TX_OVERFLOW;
        tx_overflowed = false;
        send_frame(&f, true);
    }
}

int main(void)
{
    clock_init();
    board_cycle_counter_init();
    pwm_init(); /* bridge off (EN low) from here on */
    encoder_init();
    imu_init_bus();
    device_init(&dev, table, TABLE_CAPACITY);
    imu_buf[0].error = !imu_configure(&dev.imu);
    base_status = range_status();
    align_rotor();
    usb_cdc_init();
    control_timer_start();
    for (;;) {
        if (finished_event) {
            finished_event = 0;
            device_finished(&dev);
            slip_now = 0;
        }
        dev.slip = slip_now != 0;
        poll_commands();
        poll_imu();
        poll_telemetry();
    }
}
