/* Optional compiled kernel of FlexArmVectorEnv (backend="compiled").
 *
 * One sensor sample of N arms: the drive (servo PID, torque, or the ideal motor's prescribed path),
 * RK4 over the sample, the sensors, the strain and finiteness checks, then the reward and the
 * float32 observation. It is a transcription of the reference Python kernels, operation by
 * operation and in the same order:
 *
 *   flexarm_env/dynamics.py  coupling_torque, tip_acceleration (paper eq. 1), motor_acceleration,
 *                            _free_motor, _prescribed_motor, rk4, step_torque_components,
 *                            step_prescribed_stages, ideal_motor_torque, servo_torque
 *   flexarm_env/sensors.py   read_encoder, filter_rate, read_torque, clip
 *   flexarm_env/task.py      reward
 *
 * Those Python functions are the reference: tests/test_vector_env.py (both backends against single
 * envs) and tests/test_compiled.py (against the numpy backend) check that this kernel follows
 * them sample by sample. Built with -ffp-contract=off (no fused multiply-adds, so every rounding
 * is numpy's) and without -ffast-math (NaN and inf keep their IEEE meaning). The only intended
 * differences are cos and tanh: the arm loops are vectorized with OpenMP SIMD and call glibc's
 * libmvec (documented error <= 4 ulp) for cos and expm1 (tanh is computed from expm1) where
 * numpy calls its own routines.
 */
#include <math.h>
#include <stdint.h>

#if defined(__GNUC__) && defined(__x86_64__) && !defined(__clang__) && defined(FLEXARM_CLONES)
#define FLEXARM_TARGETS __attribute__((target_clones("arch=x86-64-v4", "arch=x86-64-v3", "default")))
#else
#define FLEXARM_TARGETS
#endif

#ifdef FLEXARM_LIBMVEC
#pragma omp declare simd notinbranch
double cos(double);
#pragma omp declare simd notinbranch
double expm1(double);
#endif

/* tanh z = -expm1(-2|z|) / (expm1(-2|z|) + 2), signed: libmvec's expm1 is about twice as fast as its tanh
 * and keeps the relative precision near 0 (tests/test_compiled.py measures the error against numpy). */
static inline __attribute__((always_inline)) double tanh_expm1(double z) {
    double e = expm1(-2.0 * fabs(z));
    return copysign(-e / (e + 2.0), z);
}

/* For the tests: tanh_expm1 of n values, in a loop vectorized as the kernel's are. */
FLEXARM_TARGETS
void flexarm_tanh(int64_t n, const double *restrict z, double *restrict out) {
#pragma omp simd
    for (int64_t i = 0; i < n; i++) out[i] = tanh_expm1(z[i]);
}

/* Must match flexarm_env/compiled.py:_Batch field for field (only int64, double and pointers). */
typedef struct {
    int64_t n, substeps, mode, quantize; /* mode 0: servo drive, 1: torque command, 2: ideal motor */
    double dt, stiffness, damping, gravity, length, length2;
    double inertia, viscous, coulomb, coulomb_velocity, torque_limit, kp, kd, ki;
    double encoder_resolution, torque_lsb, torque_full_scale, rate_alpha;
    double offset_limit, offset_step, strain_limit, noise_std;
    double w_tracking, w_vibration, w_effort, tracking_scale, vibration_scale;
    double obs_low[6], obs_high[6];
    double *x; /* 4 rows of n: theta_m, theta_m', theta_t, theta_t' (rad, rad/s) */
    double *mass, *integral, *motor_torque, *theta_read, *rate, *torque_read;
    const double *bias, *gripper;
    const double *ref; /* 3 rows of ref_len: angle, rate, acceleration of the reference */
    int64_t ref_len;
    const int64_t *base;
    int64_t *step;
    const double *noise; /* standard normals: sample i reads noise_std * noise[noise_offset[i] + cursor[i]] */
    const int64_t *noise_offset;
    int64_t *cursor;
    int64_t noise_advance; /* 1, or 0 without sensor noise (then noise is one 0.0) */
    float *scratch;        /* 6 rows of n: the observation by column, before it is interleaved */
    double *info;          /* 7 rows of n: time, payload, theta_t, theta_t', theta_m, torque_true, motor_torque */
    const double *stage;   /* ideal motor: 3 rows of stage_len, the reference at the RK4 stage times */
    int64_t stage_len;
    const int64_t *stage_base; /* ideal motor: arm i's sample k starts at stage_base[i] + k (3 substeps + 1) */
    double *offset;            /* the drive's command offset (rad), slewed towards a * offset_limit */
} Batch;

/* Checked by flexarm_env/compiled.py: a library built from another version of this file is refused. */
#define FLEXARM_KERNEL_VERSION 6
int64_t flexarm_kernel_version(void) { return FLEXARM_KERNEL_VERSION; }
int64_t flexarm_batch_size(void) { return (int64_t)sizeof(Batch); }

typedef struct {
    double d0, d1, d2, d3;
} Deriv;

/* dynamics._free_motor with motor_acceleration and tip_acceleration inlined. */
static inline __attribute__((always_inline)) Deriv free_motor(const Batch *b, double x0, double x1, double x2,
                                                              double x3, double u, double m) {
    Deriv d;
    double gamma = b->stiffness * (x0 - x2);
    double friction = b->viscous * x1 + b->coulomb * tanh_expm1(x1 / b->coulomb_velocity);
    d.d0 = x1;
    d.d1 = (u - gamma - friction) / b->inertia;
    d.d2 = x3;
    double gamma_t = b->stiffness * (x0 - x2);
    d.d3 = (gamma_t - b->damping * x3 - m * b->gravity * b->length * cos(x2)) / (m * b->length2);
    return d;
}

/* dynamics.tip_acceleration with the motor angle u prescribed (dynamics._prescribed_motor). */
static inline __attribute__((always_inline)) Deriv free_tip(const Batch *b, double u, double x2, double x3, double m) {
    Deriv d;
    d.d0 = 0.0;
    d.d1 = 0.0;
    d.d2 = x3;
    double gamma_t = b->stiffness * (u - x2);
    d.d3 = (gamma_t - b->damping * x3 - m * b->gravity * b->length * cos(x2)) / (m * b->length2);
    return d;
}

static inline __attribute__((always_inline)) double clip(double v, double low, double high) {
    /* np.minimum(np.maximum(v, low), high), NaN kept */
    v = (v < low) ? low : v;
    return (v > high) ? high : v;
}

/* dynamics.slew_offset: the offset moved towards a * offset_limit by at most offset_step (inf: at once). */
static inline __attribute__((always_inline)) double slew(const Batch *restrict b, int64_t i, double a) {
    double target = a * b->offset_limit;
    double off = b->offset[i];
    double step = b->offset_step;
    return (step == INFINITY) ? target : off + clip(target - off, -step, step);
}

/* dynamics.servo_torque (mode 0) on the slewed offset, or the torque command (mode 1): sets motor_torque[i],
 * integral[i] and, in mode 0, offset[i]. */
static inline __attribute__((always_inline)) void drive_one(const Batch *restrict b, int64_t i, double a) {
    const int64_t n = b->n;
    double x0 = b->x[i], x1 = b->x[n + i];
    double integral = b->integral[i];
    /* both modes evaluated and selected: keeps the loop branch-free */
    int64_t k = b->base[i] + b->step[i];
    double offset = slew(b, i, a);
    double command = b->ref[k] + offset;
    double error = command - x0;
    double raw = b->inertia * b->ref[2 * b->ref_len + k] + b->kp * error + b->kd * (b->ref[b->ref_len + k] - x1) +
                 b->ki * integral;
    double limit = b->torque_limit;
    double clipped = (raw > -limit) ? raw : -limit;
    clipped = (clipped < limit) ? clipped : limit;
    double saturated = ((raw - clipped) * error > 0) ? 1.0 : 0.0;
    double servo_integral = integral + (error * b->dt) * (1.0 - saturated);
    b->motor_torque[i] = (b->mode == 0) ? clipped : a * b->torque_limit;
    b->integral[i] = (b->mode == 0) ? servo_integral : integral;
    b->offset[i] = (b->mode == 0) ? offset : b->offset[i];
}

/* dynamics.rk4 of dynamics._free_motor over h (s), motor torque held. */
static inline __attribute__((always_inline)) void rk4_one(const Batch *restrict b, int64_t i, double h) {
    const int64_t n = b->n;
    double *x = b->x;
    double x0 = x[i], x1 = x[n + i], x2 = x[2 * n + i], x3 = x[3 * n + i];
    double m = b->mass[i], torque = b->motor_torque[i];
    double half = 0.5 * h;
    Deriv ka = free_motor(b, x0, x1, x2, x3, torque, m);
    Deriv kb = free_motor(b, x0 + half * ka.d0, x1 + half * ka.d1, x2 + half * ka.d2, x3 + half * ka.d3, torque, m);
    Deriv kc = free_motor(b, x0 + half * kb.d0, x1 + half * kb.d1, x2 + half * kb.d2, x3 + half * kb.d3, torque, m);
    Deriv kd = free_motor(b, x0 + h * kc.d0, x1 + h * kc.d1, x2 + h * kc.d2, x3 + h * kc.d3, torque, m);
    double sixth = h / 6.0;
    x[i] = x0 + sixth * (ka.d0 + 2.0 * kb.d0 + 2.0 * kc.d0 + kd.d0);
    x[n + i] = x1 + sixth * (ka.d1 + 2.0 * kb.d1 + 2.0 * kc.d1 + kd.d1);
    x[2 * n + i] = x2 + sixth * (ka.d2 + 2.0 * kb.d2 + 2.0 * kc.d2 + kd.d2);
    x[3 * n + i] = x3 + sixth * (ka.d3 + 2.0 * kb.d3 + 2.0 * kc.d3 + kd.d3);
}

/* Ideal motor, substep s: dynamics.rk4 of dynamics._prescribed_motor over h (s), the motor angle
 * prescribed at the stage times (dynamics.step_prescribed_stages); only the tip is integrated. */
static inline __attribute__((always_inline)) void prescribed_rk4_one(const Batch *restrict b, int64_t i, double a,
                                                                     int64_t s, double h) {
    const int64_t n = b->n;
    double *x = b->x;
    double x0 = x[i], x2 = x[2 * n + i], x3 = x[3 * n + i];
    double m = b->mass[i], offset = b->offset[i]; /* slewed by prescribed_slew_one before the substeps */
    int64_t j = b->stage_base[i] + b->step[i] * (3 * b->substeps + 1) + 3 * s;
    double u0 = b->stage[j] + offset, u_half = b->stage[j + 1] + offset, u1 = b->stage[j + 2] + offset;
    double half = 0.5 * h;
    /* The motor components have zero derivatives (dynamics._prescribed_motor); they are set at the end. */
    Deriv ka = free_tip(b, u0, x2, x3, m);
    Deriv kb = free_tip(b, u_half, x2 + half * ka.d2, x3 + half * ka.d3, m);
    Deriv kc = free_tip(b, u_half, x2 + half * kb.d2, x3 + half * kb.d3, m);
    Deriv kd = free_tip(b, u1, x2 + h * kc.d2, x3 + h * kc.d3, m);
    double sixth = h / 6.0;
    x[i] = x0;
    x[2 * n + i] = x2 + sixth * (ka.d2 + 2.0 * kb.d2 + 2.0 * kc.d2 + kd.d2);
    x[3 * n + i] = x3 + sixth * (ka.d3 + 2.0 * kb.d3 + 2.0 * kc.d3 + kd.d3);
}

/* Ideal motor, start of the sample: the offset slewed once (dynamics.slew_offset). */
static inline __attribute__((always_inline)) void prescribed_slew_one(const Batch *restrict b, int64_t i, double a) {
    b->offset[i] = slew(b, i, a);
}

/* Ideal motor, end of the sample: the motor on its path at t + dt, and the torque the path implies
 * (dynamics.ideal_motor_torque, with the reference acceleration at the next sample). */
static inline __attribute__((always_inline)) void prescribed_end_one(const Batch *restrict b, int64_t i, double a) {
    const int64_t n = b->n;
    double *x = b->x;
    int64_t end = b->stage_base[i] + b->step[i] * (3 * b->substeps + 1) + 3 * b->substeps;
    double theta_m = b->stage[end] + b->offset[i], theta_m_dot = b->stage[b->stage_len + end];
    x[i] = theta_m;
    x[n + i] = theta_m_dot;
    double gamma = b->stiffness * (theta_m - x[2 * n + i]);
    int64_t k = b->base[i] + b->step[i] + 1;
    b->motor_torque[i] = gamma + b->inertia * b->ref[2 * b->ref_len + k] + b->viscous * theta_m_dot +
                         b->coulomb * tanh_expm1(theta_m_dot / b->coulomb_velocity);
}

/* sensors.read_encoder, filter_rate and read_torque, and the sample counter. */
static inline __attribute__((always_inline)) void sense_one(const Batch *restrict b, int64_t i) {
    const int64_t n = b->n;
    double x0 = b->x[i], x2 = b->x[2 * n + i];
    double counts = b->encoder_resolution * floor(x0 / b->encoder_resolution + 0.5);
    double theta_read = b->quantize ? counts : x0;
    double rate = b->rate[i];
    b->rate[i] = rate + b->rate_alpha * ((theta_read - b->theta_read[i]) / b->dt - rate);
    b->theta_read[i] = theta_read;
    double gamma = b->stiffness * (x0 - x2);
    double value = gamma + b->bias[i] + b->noise_std * b->noise[b->noise_offset[i] + b->cursor[i]];
    b->cursor[i] += b->noise_advance;
    double lsb = b->torque_lsb * floor(value / b->torque_lsb + 0.5);
    b->torque_read[i] = clip(b->quantize ? lsb : value, -b->torque_full_scale, b->torque_full_scale);
    b->step[i] += 1;
}

/* The env's checks after a sample: a non-finite state, or the strain limit |Γ| > limit. */
static inline __attribute__((always_inline)) void check_one(const Batch *restrict b, int64_t i,
                                                            uint8_t *restrict nonfinite, uint8_t *restrict strained) {
    const int64_t n = b->n;
    double x0 = b->x[i], x2 = b->x[2 * n + i];
    int bad = !isfinite(x0 + b->x[n + i] + x2 + b->x[3 * n + i]);
    nonfinite[i] |= (uint8_t)bad;
    strained[i] |= (uint8_t)(!bad && fabs(b->stiffness * (x0 - x2)) > b->strain_limit);
}

/* Start an env step: action[i] = clip(given[i], -1, 1), the flags cleared. Returns the number of
 * non-finite given actions (nothing is written then), so that the env can refuse them unchanged. */
int64_t flexarm_start(const Batch *restrict batch, const double *restrict given, double *restrict action,
                      uint8_t *restrict nonfinite, uint8_t *restrict strained) {
    const int64_t n = batch->n;
    int64_t bad = 0;
    for (int64_t i = 0; i < n; i++) bad += !isfinite(given[i]);
    if (bad) return bad;
    for (int64_t i = 0; i < n; i++) {
        double a = (given[i] > -1.0) ? given[i] : -1.0; /* np.minimum(np.maximum(a, -1), 1) */
        action[i] = (a < 1.0) ? a : 1.0;
        nonfinite[i] = 0;
        strained[i] = 0;
    }
    return 0;
}

/* One sensor sample of every arm (live == NULL) or of the arms where live[i] != 0: drive, RK4
 * (substeps steps, dynamics.step_torque_components), sensors. The arm loops carry no branch, so
 * that they vectorize; the substeps loop is outside them. Returns the number of arms with a
 * nonfinite or strained flag after the sample. */
FLEXARM_TARGETS
int64_t flexarm_advance(const Batch *restrict batch, const double *restrict action, const uint8_t *restrict live,
                        uint8_t *restrict nonfinite, uint8_t *restrict strained) {
    /* A local copy: the arrays' stores cannot alias its scalars, so the loops see them as invariant. */
    const Batch local = *batch;
    const Batch *restrict b = &local;
    const int64_t n = b->n;
    const double h = b->dt / (double)b->substeps;
    if (b->mode == 2 && live == 0) {
#pragma omp simd
        for (int64_t i = 0; i < n; i++) prescribed_slew_one(b, i, action[i]);
        for (int64_t s = 0; s < b->substeps; s++) {
#pragma omp simd
            for (int64_t i = 0; i < n; i++) prescribed_rk4_one(b, i, action[i], s, h);
        }
#pragma omp simd
        for (int64_t i = 0; i < n; i++) prescribed_end_one(b, i, action[i]);
#pragma omp simd
        for (int64_t i = 0; i < n; i++) sense_one(b, i);
        for (int64_t i = 0; i < n; i++) check_one(b, i, nonfinite, strained);
    } else if (b->mode == 2) {
        for (int64_t i = 0; i < n; i++)
            if (live[i]) prescribed_slew_one(b, i, action[i]);
        for (int64_t s = 0; s < b->substeps; s++)
            for (int64_t i = 0; i < n; i++)
                if (live[i]) prescribed_rk4_one(b, i, action[i], s, h);
        for (int64_t i = 0; i < n; i++)
            if (live[i]) {
                prescribed_end_one(b, i, action[i]);
                sense_one(b, i);
                check_one(b, i, nonfinite, strained);
            }
    } else if (live == 0) {
#pragma omp simd
        for (int64_t i = 0; i < n; i++) drive_one(b, i, action[i]);
        for (int64_t s = 0; s < b->substeps; s++) {
#pragma omp simd
            for (int64_t i = 0; i < n; i++) rk4_one(b, i, h);
        }
#pragma omp simd
        for (int64_t i = 0; i < n; i++) sense_one(b, i);
        for (int64_t i = 0; i < n; i++) check_one(b, i, nonfinite, strained);
    } else {
        for (int64_t i = 0; i < n; i++)
            if (live[i]) drive_one(b, i, action[i]);
        for (int64_t s = 0; s < b->substeps; s++)
            for (int64_t i = 0; i < n; i++)
                if (live[i]) rk4_one(b, i, h);
        for (int64_t i = 0; i < n; i++)
            if (live[i]) {
                sense_one(b, i);
                check_one(b, i, nonfinite, strained);
            }
    }
    int64_t flagged = 0;
    for (int64_t i = 0; i < n; i++) flagged += nonfinite[i] | strained[i];
    return flagged;
}

/* env.reward, the clipped float32 observation and the float values of the info of every arm, at the arms'
 * current samples. */
static inline __attribute__((always_inline)) float observe(double value, double low, double high) {
    /* env._observations: NaN (only in a non-finite arm) read as 0, clipped to the bounds, float32 */
    return (float)clip(isnan(value) ? 0.0 : value, low, high);
}

FLEXARM_TARGETS
void flexarm_finish(const Batch *restrict batch, const double *restrict action, float *restrict obs,
                    double *restrict reward) {
    const Batch local = *batch;
    const Batch *restrict b = &local;
    const int64_t n = b->n, len = b->ref_len;
    const double *x = b->x;
    const double lo0 = b->obs_low[0], lo1 = b->obs_low[1], lo2 = b->obs_low[2], lo3 = b->obs_low[3],
                 lo4 = b->obs_low[4], lo5 = b->obs_low[5];
    const double hi0 = b->obs_high[0], hi1 = b->obs_high[1], hi2 = b->obs_high[2], hi3 = b->obs_high[3],
                 hi4 = b->obs_high[4], hi5 = b->obs_high[5];
    float *restrict column = b->scratch;
#pragma omp simd
    for (int64_t i = 0; i < n; i++) {
        int64_t k = b->base[i] + b->step[i];
        double e = (x[2 * n + i] - b->ref[k]) / b->tracking_scale;
        double v = (x[n + i] - x[3 * n + i]) / b->vibration_scale;
        double a = action[i];
        reward[i] = -(b->w_tracking * (e * e) + b->w_vibration * (v * v) + b->w_effort * (a * a));
        column[i] = observe(b->theta_read[i], lo0, hi0);
        column[n + i] = observe(b->rate[i], lo1, hi1);
        column[2 * n + i] = observe(b->torque_read[i], lo2, hi2);
        column[3 * n + i] = observe(b->ref[k], lo3, hi3);
        column[4 * n + i] = observe(b->ref[len + k], lo4, hi4);
        column[5 * n + i] = observe(b->gripper[i], lo5, hi5);
        double *info = b->info;
        info[i] = (double)b->step[i] * b->dt;
        info[n + i] = b->mass[i];
        info[2 * n + i] = x[2 * n + i];
        info[3 * n + i] = x[3 * n + i];
        info[4 * n + i] = x[i];
        info[5 * n + i] = b->stiffness * (x[i] - x[2 * n + i]);
        info[6 * n + i] = b->motor_torque[i];
    }
    for (int64_t i = 0; i < n; i++)
        for (int j = 0; j < 6; j++) obs[6 * i + j] = column[j * n + i];
}

/* flexarm_start, flexarm_advance of every arm and flexarm_finish in one call: an env step of one
 * sample with no reset and no event. Returns -1 (nothing changed) for a non-finite action, else the
 * number of flagged arms. */
int64_t flexarm_step(const Batch *restrict batch, const double *restrict given, double *restrict action,
                     uint8_t *restrict nonfinite, uint8_t *restrict strained, float *restrict obs,
                     double *restrict reward) {
    if (flexarm_start(batch, given, action, nonfinite, strained)) return -1;
    int64_t flagged = flexarm_advance(batch, action, 0, nonfinite, strained);
    flexarm_finish(batch, action, obs, reward);
    return flagged;
}
