/* The twin's 10 kHz loop in C: encoder -> controller -> driver gain -> mj_step -> record.
 *
 * A float64 transcription of twin/rig/encoder.py (Encoder.counts/read),
 * twin/rig/controller.py (SequenceController.step, Algorithms 1-2 with the
 * documented deviations) and twin/rig/loop.py (run_loop, CommandPlayback).
 * The Python port stays the reference: every expression below repeats the
 * Python one operation for operation, in the same order, in double precision,
 * so the two paths agree to the last bit (tests/test_fastloop.py holds them
 * to it). It is built with -ffp-contract=off so that the compiler cannot fuse
 * a multiply and an add into an FMA, which would round differently from Python.
 *
 * No MuJoCo header is needed: twin/rig/fastloop.py passes the mj_step entry point
 * of the libmujoco the Python bindings loaded, the mjModel / mjData addresses,
 * and the addresses of the qpos, qvel, ctrl and sensordata arrays inside mjData.
 * The loop runs one chunk [k, k_end) per call so that Python can report
 * progress, refill encoder noise, and stream long runs to disk between chunks.
 */
#include <math.h>
#include <setjmp.h>
#include <stdint.h>
#include <string.h>

typedef void (*mj_step_fn)(const void *m, void *d);
typedef void (*mj_error_fn)(const char *msg);

/* Mirrors of the Python objects' state; twin/rig/fastloop.py declares the same
 * layouts with ctypes and copies the state back into the Python objects. */
typedef struct {
    /* ControllerParams, as SequenceController uses them */
    double dt, step_period, er_th, v_th, limit;
    int64_t sq_th, vel_cycles, n_speeds, n, loop;
    const double *speeds, *kp, *ki, *tps; /* kp, ki already scaled by mu1, mu2 (and dt) */
    /* SequenceController state */
    int64_t cs, apd, has_prv_cp, cycles, laps, saturated_cycles, done;
    double integral, rps, prv_cp, error, mc, tkp, tki;
    /* open loop (CommandPlayback): playback != NULL replaces the controller */
    const double *playback;
    int64_t n_playback;
    /* tps holds table entries [tps_base, ...): a long run's window (SequenceController.slide) */
    int64_t tps_base;
} controller_t;

typedef struct {
    double per_step, step, noise, inl, inl_phase;
    int64_t n, half;
} encoder_t;

typedef struct {
    mj_step_fn mj_step;
    const void *model;
    void *data;
    double *qpos, *qvel, *ctrl;
    const double *sensordata;
    int64_t nsensordata, trace_every;
    double gain, timestep;
    /* libmujoco's global mju_user_error: while a chunk runs it points at
     * on_mujoco_error, so that a fatal engine error (mju_error) comes back to
     * twin_loop_chunk instead of ending the process (MuJoCo's default when no
     * handler is set: the bindings set theirs only around their own calls). */
    mj_error_fn *user_error;
} loop_t;

/* Where on_mujoco_error jumps to and the message it keeps; per thread, so
 * that loops in several threads each get their own error back. */
static _Thread_local jmp_buf *error_jump;
static _Thread_local char error_message[1000];

static void on_mujoco_error(const char *msg)
{
    strncpy(error_message, msg, sizeof error_message - 1);
    error_message[sizeof error_message - 1] = '\0';
    longjmp(*error_jump, 1);
}

/* The message of the last fatal MuJoCo error in this thread's loop. */
const char *twin_last_error(void)
{
    return error_message;
}

/* Encoder.read: INL, noise (one value per reading), rounding, wrap to [-pi, pi). */
static double encoder_read(const encoder_t *e, double angle, const double *noise, int64_t i)
{
    double x = angle;
    if (e->inl != 0.0)
        x += e->inl * sin(angle + e->inl_phase);
    if (e->noise != 0.0)
        x += e->noise * noise[i];
    /* Python's floor(...) % n is never negative: take the C remainder back into [0, n). */
    int64_t c = (int64_t)floor(x * e->per_step + 0.5) % e->n;
    if (c < 0)
        c += e->n;
    return (double)(c >= e->half ? c - e->n : c) * e->step;
}

/* SequenceController.gains_at: interpolation on |speed|, clamped to the table. */
static void gains_at(const controller_t *c, double speed, double *kp, double *ki)
{
    double v = fabs(speed);
    const double *s = c->speeds;
    int64_t last = c->n_speeds - 1;
    if (v <= s[0]) {
        *kp = c->kp[0];
        *ki = c->ki[0];
        return;
    }
    if (v >= s[last]) {
        *kp = c->kp[last];
        *ki = c->ki[last];
        return;
    }
    int64_t i = 1; /* bisect_right: first index with s[i] > v */
    while (s[i] <= v)
        i++;
    double f = (v - s[i - 1]) / (s[i] - s[i - 1]);
    *kp = c->kp[i - 1] + f * (c->kp[i] - c->kp[i - 1]);
    *ki = c->ki[i - 1] + f * (c->ki[i] - c->ki[i - 1]);
}

/* SequenceController.step. */
static double controller_step(controller_t *c, double cp)
{
    double error = c->tps[c->cs - c->tps_base] - cp;
    if (error <= c->er_th && c->apd >= c->sq_th) { /* line 17, signed as printed */
        c->cs += 1;
        c->apd = 0;
        c->integral = 0.0;
    }
    double integral = c->integral + error;
    if (c->apd % c->vel_cycles == 0) {
        if (c->has_prv_cp)
            c->rps = (cp - c->prv_cp) / ((double)c->vel_cycles * c->dt);
        c->prv_cp = cp;
        c->has_prv_cp = 1;
        /* update_pi_parameter; Python's max(a, b) keeps a when they are equal */
        double a = c->step_period - (double)c->apd * c->dt;
        double remaining = a >= c->dt ? a : c->dt;
        double slope = (c->tps[c->cs - c->tps_base] - cp) / remaining;
        if (fabs(slope - c->rps) > c->v_th)
            gains_at(c, slope, &c->tkp, &c->tki);
    }
    double mc = c->tkp * error + c->tki * integral;
    double limit = c->limit;
    if (mc > limit || mc < -limit) {
        mc = mc > 0 ? limit : -limit;
        c->saturated_cycles += 1;
        if ((error > 0) == (mc > 0))
            integral = c->integral;
    }
    c->integral = integral;
    c->error = error;
    c->mc = mc;
    c->apd += 1;
    c->cycles += 1;
    if (c->cs >= c->n - 1 && c->apd >= c->sq_th) {
        if (c->loop) {
            c->cs = 0;
            c->apd = 0;
            c->laps += 1;
        } else {
            c->done = 1;
        }
    }
    return mc;
}

/* run_loop's body for cycles k0 .. k_end-1 (or until done).
 * noise: the encoder's next values, one per cycle of this chunk (NULL when off).
 * sens: nsensordata doubles per cycle of this chunk; rec: 7 doubles per traced
 * cycle, *n_rec set to the rows written. Returns the cycle index reached, or
 * -1 after a fatal MuJoCo error in mj_step (message: twin_last_error(); *n_rec
 * and *k_failed then say how far the chunk got; the mjData is as MuJoCo left it). */
int64_t twin_loop_chunk(const loop_t *L, controller_t *c, const encoder_t *e, const double *noise,
                        int64_t k0, int64_t k_end, double *sens, double *rec, int64_t *n_rec, int64_t *k_failed)
{
    const int64_t nsd = L->nsensordata;
    const size_t row = (size_t)nsd * sizeof(double);
    /* volatile: their values must survive the longjmp out of mj_step */
    volatile int64_t k = k0, j = 0;
    jmp_buf jump;
    mj_error_fn previous = *L->user_error;
    error_jump = &jump;
    if (setjmp(jump)) {
        *L->user_error = previous;
        error_jump = NULL;
        *n_rec = j;
        *k_failed = k;
        return -1;
    }
    *L->user_error = on_mujoco_error;
    while (k < k_end && !c->done) {
        double angle = L->qpos[0];
        double cp = encoder_read(e, angle, noise, k - k0);
        double mc, target, cs;
        if (c->playback) { /* CommandPlayback.step */
            mc = c->playback[k];
            c->done = k + 1 >= c->n_playback;
            target = NAN;
            cs = -1.0;
        } else {
            mc = controller_step(c, cp);
            target = c->tps[c->cs - c->tps_base];
            cs = (double)c->cs;
        }
        L->ctrl[0] = mc * L->gain;
        if (k % L->trace_every == 0) {
            double *r = rec + 7 * j;
            r[0] = (double)k * L->timestep;
            r[1] = target;
            r[2] = cs;
            r[3] = cp;
            r[4] = angle;
            r[5] = L->qvel[0];
            r[6] = mc;
            j++;
        }
        L->mj_step(L->model, L->data);
        memcpy(sens + (size_t)(k - k0) * (size_t)nsd, L->sensordata, row);
        k++;
    }
    *L->user_error = previous;
    error_jump = NULL;
    *n_rec = j;
    *k_failed = -1;
    return k;
}
