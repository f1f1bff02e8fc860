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
 *   flexarm_env/beam.py      the beam with mass and the gear with backlash (see the beam's section)
 *   flexarm_env/sensors.py   read_encoder, filter_rate, read_torque, clip, TorqueChannel.read
 *   flexarm_env/task.py      reward
 *
 * Those Python functions are the reference: tests/test_vector_env.py (both backends against single
 * envs) and tests/test_compiled.py (against the numpy backend) check that this kernel follows
 * them sample by sample. Built with -ffp-contract=off (no fused multiply-adds, so every rounding
 * is numpy's) and without -ffast-math
 * (NaN and inf keep their IEEE meaning). The plants are vectorized across the arms (OpenMP SIMD), blocks of
 * arms at a time. Their cos, sin and tanh (the friction's, and the ideal motor's recorded torque) are
 * _elementary.h's: flexarm_env/elementary.py's operations in its order, which beam.py and dynamics.py call, so
 * they give numpy's bits and vectorize (no calls). The sensors' mains sine calls glibc's sin, numpy's np.sin.
 *
 * flexarm_env/_kernel_count.cpp compiles this file a second time, as C++ with every double a flop_t that counts
 * the operations done with it (flexarm_env/_flops.h): flexarm perf's flops of an arm-step. FLEXARM_COUNT_FLOPS
 * marks the little that build leaves out; this build is untouched by it.
 */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>

#if defined(__GNUC__) && defined(__x86_64__) && !defined(__clang__) && defined(FLEXARM_CLONES)
#define FLEXARM_TARGETS __attribute__((target_clones("arch=x86-64-v4", "arch=x86-64-v3", "default")))
#else
#define FLEXARM_TARGETS
#endif

/* glibc's scalar sin, numpy's np.sin, for the sensors' mains sine (its bits are numpy's). */
#ifndef FLEXARM_COUNT_FLOPS /* the counting build (_flops.h) defines its own, which counts */
double scalar_sin(double) __asm__("sin");
#endif

/* The arms a vectorized plant loop takes at a time (rig_sample_block, lumped_block). lumped_block runs each stage's
 * cos first, in a vectorized loop of its own over the block, into an array that the stage's loop reads;
 * rig_sample_block runs a whole RK4 substep of a lane in one loop, its cos, sin and expm1 inline. */
#define FLEXARM_BLOCK 64
#define AI __attribute__((always_inline))

#include "_elementary.h" /* fl_cos, fl_sin, fl_sincos, fl_expm1, fl_tanh: elementary.py's operations */

/* For the tests: the kernel's tanh (fl_tanh) of n values, in a loop vectorized as the kernel's are. */
FLEXARM_TARGETS
void flexarm_tanh(int64_t n, const double *restrict z, double *restrict out) {
#pragma omp simd
    for (int64_t i = 0; i < n; i++) out[i] = fl_tanh(z[i]);
}

/* For the tests: elementary.py's function `which` (0 sin, 1 cos, 2 expm1, 3 tanh) of n values, in a loop
 * vectorized as the kernel's are. */
FLEXARM_TARGETS
void flexarm_elementary(int64_t which, int64_t n, const double *restrict x, double *restrict out) {
    if (which == 0) {
#pragma omp simd
        for (int64_t i = 0; i < n; i++) out[i] = fl_sin(x[i]);
    } else if (which == 1) {
#pragma omp simd
        for (int64_t i = 0; i < n; i++) out[i] = fl_cos(x[i]);
    } else if (which == 2) {
#pragma omp simd
        for (int64_t i = 0; i < n; i++) out[i] = fl_expm1(x[i]);
    } else {
#pragma omp simd
        for (int64_t i = 0; i < n; i++) out[i] = fl_tanh(x[i]);
    }
}

/* Must match flexarm_env/compiled.py:_Batch field for field (only int64, double and pointers). */
typedef struct {
    int64_t n, substeps, mode, quantize; /* mode 0: servo drive, 1: torque command, 2: ideal motor */
    double dt, stiffness, damping, gravity, length, length2;
    double inertia, viscous, coulomb, coulomb_velocity, torque_limit, kp, kd, ki;
    double encoder_resolution, torque_lsb, torque_full_scale, rate_alpha;
    double offset_limit, offset_step, strain_limit, noise_std;
    double w_tracking, w_vibration, w_effort, tracking_scale, vibration_scale;
    double obs_low[7], obs_high[7];
    double *x; /* 4 rows of n: theta_m, theta_m', theta_t, theta_t' (rad, rad/s) */
    double *mass, *integral, *motor_torque, *theta_read, *rate, *torque_read;
    double *bias, *gripper; /* written by flexarm_reset only */
    const double *ref; /* 3 rows of ref_len: angle, rate, acceleration of the reference */
    int64_t ref_len;
    int64_t *base; /* written by flexarm_reset only */
    int64_t *step;
    const double *noise; /* standard normals: sample i reads noise_std * noise[noise_offset[i] + cursor[i]] */
    const int64_t *noise_offset;
    int64_t *cursor;
    int64_t noise_advance; /* 1, or 0 without sensor noise (then noise is one 0.0) */
    float *scratch;        /* 7 rows of n: the observation by column, before it is interleaved */
    double *info;          /* 7 rows of n: time, payload, theta_t, theta_t', theta_m, torque_true, motor_torque */
    const double *stage;   /* ideal motor: 3 rows of stage_len, the reference at the RK4 stage times */
    int64_t stage_len;
    const int64_t *stage_base; /* ideal motor: arm i's sample k starts at stage_base[i] + k (3 substeps + 1) */
    double *offset;            /* the drive's command offset (rad), slewed towards a * offset_limit */
    /* Version 7: the plant (lumped, or the beam and gear of flexarm_env/beam.py), the true gauge torque,
     * and the strain-gauge channel (the paper's, or the rig's of flexarm_env/sensors.py:TorqueChannel). */
    int64_t plant;                  /* 0: the lumped plant (dynamics.py), 1: beam.BeamModel */
    int64_t n_state, dofs, backlash; /* x has n_state rows; the link coordinates y = [θb, θt, r2 …] are dofs */
    int64_t base_row, mode_row;     /* rows of θb (0 without backlash) and of r2 */
    const int64_t *positions;       /* dofs: y[j] = x[2 positions[j]], y'[j] = x[2 positions[j] + 1] */
    const double *stiffness_matrix; /* dofs x dofs, BeamModel.stiffness_matrix */
    const double *damping_vector;   /* dofs */
    const double *gravity_scaled;   /* dofs: mbgl * BeamModel.gravity_vector */
    const double *mean_vector;      /* dofs */
    const double *base_column;      /* dofs - 1: BeamModel.base_mass[1:, 0] (a prescribed base) */
    const double *inertia_rows;     /* dofs */
    const double *mean;             /* dofs - 1: BeamModel.mean */
    double mbgl, ml2, half_backlash, gear_stiffness, gear_damping;
    double *tip;     /* n: tip masses M (kg) */
    double *inverse; /* (f x f) x n, f = dofs or dofs - 1 (a prescribed base): the inverse mass matrices */
    double *gamma;         /* n: the true gauge torque of the last sample (N·m) */
    int64_t channel;       /* 0: the paper's channel, 1: the rig's (drift, mains, low-pass, delay, faults) */
    int64_t noise_width;   /* draws per sample in the noise block: 0 (none), 1 (white), 2 (white, drift) */
    int64_t faults, ring, lag;
    double alpha, frac, omega, drift_scale;
    double *drift, *filtered, *history, *last, *held, *fresh, *stuck;
    const double *amplitude, *phase;
    const int64_t *stuck_until, *dropout_until;
} Batch;

/* Checked by flexarm_env/compiled.py against its KERNEL_VERSION, with the Batch's size: a library built from another
 * version is refused. It guards the Batch layout, the entry points and their arguments, and the numerics the tests
 * hold equal to numpy's (_elementary.h's functions). */
#define FLEXARM_KERNEL_VERSION 15
int64_t flexarm_kernel_version(void) { return FLEXARM_KERNEL_VERSION; }
int64_t flexarm_batch_size(void) { return (int64_t)sizeof(Batch); }

typedef struct {
    double d0, d1, d2, d3;
} Deriv;

/* dynamics._free_motor with motor_acceleration and tip_acceleration inlined, given cos_t = cos θt (of x2, from
 * the block's loop of cos, lumped_cos) and friction_tanh = tanh(θm'/ωc) (of x1). */
static inline __attribute__((always_inline)) Deriv free_motor(const Batch *b, double x0, double x1, double x2,
                                                              double x3, double cos_t, double friction_tanh,
                                                              double u, double m) {
    Deriv d;
    double gamma = b->stiffness * (x0 - x2);
    double friction = b->viscous * x1 + b->coulomb * friction_tanh;
    d.d0 = x1;
    d.d1 = (u - gamma - friction) / b->inertia;
    d.d2 = x3;
    double gamma_t = b->stiffness * (x0 - x2);
    d.d3 = (gamma_t - b->damping * x3 - m * b->gravity * b->length * cos_t) / (m * b->length2);
    return d;
}

/* dynamics.tip_acceleration with the motor angle u prescribed (dynamics._prescribed_motor); cos_t = cos θt (x2). */
static inline __attribute__((always_inline)) Deriv free_tip(const Batch *b, double u, double x2, double x3,
                                                            double cos_t, double m) {
    Deriv d;
    d.d0 = 0.0;
    d.d1 = 0.0;
    d.d2 = x3;
    double gamma_t = b->stiffness * (u - x2);
    d.d3 = (gamma_t - b->damping * x3 - m * b->gravity * b->length * cos_t) / (m * b->length2);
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
                         b->coulomb * fl_tanh(theta_m_dot / b->coulomb_velocity);
}

/* ---------------------------------------------------------------------------------------------------
 * The lumped plant's RK4 over a sample (dynamics.rk4 of _free_motor with the motor torque held, or of
 * _prescribed_motor for the ideal motor, dynamics.step_prescribed_stages) for the arms i0 … i0 + m − 1
 * (m <= FLEXARM_BLOCK), stage by stage over the block: first the stage's cos θt in a loop of its own
 * (lumped_cos: fl_cos, numpy's bits), then the stage's arithmetic, vectorized across the arms, in
 * dynamics.rk4's order (IEEE arithmetic without contraction, so every rounding is numpy's), the friction's tanh
 * (fl_tanh, dynamics' elementary.tanh) inline. The block's arrays are rows of FLEXARM_BLOCK lanes: θm, θm', θt, θt' (the ideal motor
 * integrates the tip only, rows 2 and 3).
 * --------------------------------------------------------------------------------------------------- */

/* cos θt of the block's states x: elementary.cos (fl_cos), numpy's bits, vectorized. */
static inline AI void lumped_cos(int64_t m, const double *restrict x, double *restrict cos_t) {
#pragma omp simd
    for (int64_t j = 0; j < m; j++) cos_t[j] = fl_cos(x[2 * FLEXARM_BLOCK + j]);
}

/* Entry q of an RK4 stage's rows, k its derivative: the accumulator k1 + 2 k2 + 2 k3 (in that order) and the
 * next stage's input t = x + half k1, x + half k2, x + h k3, or at stage 3 the new state x + sixth (acc + k4). */
static inline AI void rk4_update(const int stage, int64_t q, double k, double h, double half, double sixth, double *x,
                                 double *t, double *restrict acc) {
    if (stage == 0) {
        acc[q] = k;
        t[q] = x[q] + half * k;
    } else if (stage == 1) {
        acc[q] = acc[q] + 2.0 * k;
        t[q] = x[q] + half * k;
    } else if (stage == 2) {
        acc[q] = acc[q] + 2.0 * k;
        t[q] = x[q] + h * k;
    } else {
        x[q] = x[q] + sixth * (acc[q] + k);
    }
}

/* One RK4 stage of lane j (arm i) of the block with the motor driven by its torque: k = free_motor(in), in = x
 * (stage 0) or t, with the stage's cos θt (cos_t). */
static inline AI void lumped_stage(const Batch *restrict b, int64_t i, int64_t j, const int stage, double h,
                                   double half, double sixth, const double *in, const double *restrict cos_t,
                                   double *x, double *t, double *restrict acc) {
    const int64_t B = FLEXARM_BLOCK;
    const double x1 = in[B + j];
    Deriv d = free_motor(b, in[j], x1, in[2 * B + j], in[3 * B + j], cos_t[j], fl_tanh(x1 / b->coulomb_velocity),
                         b->motor_torque[i], b->mass[i]);
    rk4_update(stage, j, d.d0, h, half, sixth, x, t, acc);
    rk4_update(stage, B + j, d.d1, h, half, sixth, x, t, acc);
    rk4_update(stage, 2 * B + j, d.d2, h, half, sixth, x, t, acc);
    rk4_update(stage, 3 * B + j, d.d3, h, half, sixth, x, t, acc);
}

/* One RK4 stage of lane j (arm i) of the block with the motor on its path: k = free_tip(in) at the motor angle
 * u of the stage, with the stage's cos θt (cos_t); the motor's rows are left as they are. */
static inline AI void prescribed_stage(const Batch *restrict b, int64_t i, int64_t j, const int stage, double h,
                                       double half, double sixth, const double *in, const double *restrict cos_t,
                                       double u, double *x, double *t, double *restrict acc) {
    const int64_t B = FLEXARM_BLOCK;
    Deriv d = free_tip(b, u, in[2 * B + j], in[3 * B + j], cos_t[j], b->mass[i]);
    rk4_update(stage, 2 * B + j, d.d2, h, half, sixth, x, t, acc);
    rk4_update(stage, 3 * B + j, d.d3, h, half, sixth, x, t, acc);
}

/* The substeps of the sample of the block's arms: the motor driven by its torque (drive_one ran before), or on
 * its path (prescribed, prescribed_slew_one ran before; prescribed_end_one sets the motor after). With live, an
 * arm where live[i] == 0 is computed and its results dropped; it reads the ideal motor's path at its first
 * sample, within the path's bounds. */
static inline AI void lumped_block(const Batch *restrict b, int64_t i0, int64_t m, const uint8_t *restrict live,
                                   const int prescribed, double h) {
    const int64_t n = b->n, B = FLEXARM_BLOCK, width = 3 * b->substeps + 1;
    const int first = prescribed ? 2 : 0; /* the rows integrated */
    double x[4 * FLEXARM_BLOCK], t[4 * FLEXARM_BLOCK], acc[4 * FLEXARM_BLOCK], cos_t[FLEXARM_BLOCK],
        u[3 * FLEXARM_BLOCK];
    for (int r = first; r < 4; r++)
        for (int64_t j = 0; j < m; j++) x[r * B + j] = b->x[r * n + i0 + j];
    const double half = 0.5 * h, sixth = h / 6.0; /* once for the block */
    for (int64_t s = 0; s < b->substeps; s++) {
        if (prescribed) { /* the motor angle at the substep's start, middle and end (dynamics.step_prescribed_stages) */
#pragma omp simd
            for (int64_t j = 0; j < m; j++) {
                const int64_t i = i0 + j, step = (live == 0 || live[i]) ? b->step[i] : 0;
                const int64_t k = b->stage_base[i] + step * width + 3 * s;
                const double offset = b->offset[i];
                u[j] = b->stage[k] + offset;
                u[B + j] = b->stage[k + 1] + offset;
                u[2 * B + j] = b->stage[k + 2] + offset;
            }
        }
        lumped_cos(m, x, cos_t);
#pragma omp simd
        for (int64_t j = 0; j < m; j++) {
            if (prescribed)
                prescribed_stage(b, i0 + j, j, 0, h, half, sixth, x, cos_t, u[j], x, t, acc);
            else
                lumped_stage(b, i0 + j, j, 0, h, half, sixth, x, cos_t, x, t, acc);
        }
        lumped_cos(m, t, cos_t);
#pragma omp simd
        for (int64_t j = 0; j < m; j++) {
            if (prescribed)
                prescribed_stage(b, i0 + j, j, 1, h, half, sixth, t, cos_t, u[B + j], x, t, acc);
            else
                lumped_stage(b, i0 + j, j, 1, h, half, sixth, t, cos_t, x, t, acc);
        }
        lumped_cos(m, t, cos_t);
#pragma omp simd
        for (int64_t j = 0; j < m; j++) {
            if (prescribed)
                prescribed_stage(b, i0 + j, j, 2, h, half, sixth, t, cos_t, u[B + j], x, t, acc);
            else
                lumped_stage(b, i0 + j, j, 2, h, half, sixth, t, cos_t, x, t, acc);
        }
        lumped_cos(m, t, cos_t);
#pragma omp simd
        for (int64_t j = 0; j < m; j++) {
            if (prescribed)
                prescribed_stage(b, i0 + j, j, 3, h, half, sixth, t, cos_t, u[2 * B + j], x, t, acc);
            else
                lumped_stage(b, i0 + j, j, 3, h, half, sixth, t, cos_t, x, t, acc);
        }
    }
    for (int64_t j = 0; j < m; j++) {
        if (live != 0 && !live[i0 + j]) continue;
        for (int r = first; r < 4; r++) b->x[r * n + i0 + j] = x[r * B + j];
    }
}

/* lumped_block over all the arms, a block at a time. */
static inline AI void lumped_advance(const Batch *restrict b, const uint8_t *restrict live, const int prescribed,
                                     double h) {
    for (int64_t i0 = 0; i0 < b->n; i0 += FLEXARM_BLOCK) {
        const int64_t m = (b->n - i0 < FLEXARM_BLOCK) ? b->n - i0 : FLEXARM_BLOCK;
        if (prescribed)
            lumped_block(b, i0, m, live, 1, h);
        else
            lumped_block(b, i0, m, live, 0, h);
    }
}

/* The paper channel's reading (sensors.read_torque) of arm i's true torque gamma with the noise stream's standard
 * normal w: gamma + bias + noise_std w, through the ADC. */
static inline __attribute__((always_inline)) double paper_read(const Batch *restrict b, int64_t i, double gamma,
                                                               double w) {
    double value = gamma + b->bias[i] + b->noise_std * w;
    double lsb = b->torque_lsb * floor(value / b->torque_lsb + 0.5);
    return clip(b->quantize ? lsb : value, -b->torque_full_scale, b->torque_full_scale);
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
    b->gamma[i] = gamma;
    b->torque_read[i] = paper_read(b, i, gamma, b->noise[b->noise_offset[i] + b->cursor[i] * b->noise_width]);
    b->cursor[i] += b->noise_advance;
    b->step[i] += 1;
}

/* The env's checks after a sample: a non-finite state, or the strain limit |Γ| > limit. */
static inline __attribute__((always_inline)) void check_one(const Batch *restrict b, int64_t i,
                                                            uint8_t *restrict nonfinite, uint8_t *restrict strained) {
    const int64_t n = b->n;
    /* the env's sum(x[1:], x[0]) in its order: a sum that overflows is non-finite there too */
    double sum = b->x[i];
    for (int64_t r = 1; r < b->n_state; r++) sum += b->x[r * n + i];
    int bad = !isfinite(sum);
    nonfinite[i] |= (uint8_t)bad;
    strained[i] |= (uint8_t)(!bad && fabs(b->gamma[i]) > b->strain_limit);
}

/* ---------------------------------------------------------------------------------------------------
 * The beam with mass and the gear with backlash (flexarm_env/beam.py), and the rig's gauge channel
 * (flexarm_env/sensors.py:TorqueChannel). Transcribed in numpy's order of operations:
 *
 *   beam._link_forces, gear_torque, _friction, derivatives, _solve, rk4_step, gauge_torque
 *   plant.BeamPlant.step and gauge, vector_env._advance
 *   sensors.TorqueChannel.read (its faults are applied by the env before the sample, as read does first)
 *
 * The products with BeamModel's stiffness matrix and mean vector are sums in order in beam.py
 * (_stiffness_product, _mean_deflection: not BLAS, whose order depends on the batch size and the build)
 * and here, and so is the product with the inverse mass matrix (_solve, not einsum).
 * --------------------------------------------------------------------------------------------------- */
#define FLEXARM_MAX_DOFS 9  /* params.MAX_MODES + 1 */
#define FLEXARM_MAX_STATE 20 /* 2 (MAX_MODES + 1) + 2 */

/* beam._tanh (elementary.tanh): the beam's friction in numpy's bits. */
static inline AI double beam_tanh(double z) { return fl_tanh(z); }

/* np.sign */
static inline AI double sign_of(double v) { return (v > 0.0) ? 1.0 : ((v < 0.0) ? -1.0 : ((v == 0.0) ? 0.0 : v)); }

/* np.maximum(v, 0.0): NaN kept */
static inline AI double max0(double v) { return (v >= 0.0 || v != v) ? v : 0.0; }

/* beam.gear_torque: the teeth's torque on the hub at deflection delta = θm − θb and its rate. */
static inline AI double gear_torque(const Batch *restrict b, double delta, double delta_rate) {
    double s = sign_of(delta);
    double penetration = fabs(delta) - b->half_backlash;
    double force = b->gear_stiffness * penetration + b->gear_damping * s * delta_rate;
    return s * max0(force) * ((penetration > 0.0) ? 1.0 : 0.0);
}

/* beam.derivatives of the state xs (n_state values) of arm i with D link coordinates: the motor driven by
 * torque (prescribed == 0), or prescribed on the path (p0, p1, p2) (angle, rate, acceleration). */
static inline AI void beam_derivatives(const Batch *restrict b, const int64_t D, const int64_t backlash,
                                       const int64_t prescribed, const int64_t massive, const int64_t *restrict positions,
                                       const double *restrict trig, const double *restrict xs, double tip,
                                       const double *restrict inv, double torque, double p0, double p1, double p2,
                                       double *restrict dx) {
    const int64_t n = b->n, S = 2 * D + (backlash ? 2 : 0);
    const int64_t base_prescribed = prescribed && !backlash;
    double y[FLEXARM_MAX_DOFS], v[FLEXARM_MAX_DOFS], f[FLEXARM_MAX_DOFS];
    for (int64_t j = 0; j < D; j++) {
        int64_t q = backlash ? positions[j] : j;
        y[j] = xs[2 * q];
        v[j] = xs[2 * q + 1];
    }
    if (base_prescribed) y[0] = p0;
    /* _link_forces */
    if (massive) { /* the rig's layout (rig_layout): K's nonzero entries are K00, K01, K10, K11, K22, K33 */
        const double *K = b->stiffness_matrix;
        f[0] = -(K[0] * y[0] + K[1] * y[1]) - b->damping_vector[0] * v[0];
        f[1] = -(K[4] * y[0] + K[5] * y[1]) - b->damping_vector[1] * v[1];
        f[2] = -(K[10] * y[2]) - b->damping_vector[2] * v[2];
        f[3] = -(K[15] * y[3]) - b->damping_vector[3] * v[3];
    } else
    for (int64_t r = 0; r < D; r++) { /* beam._stiffness_product: K's nonzero entries of the row, in order */
        double acc = 0.0;
        int64_t any = 0;
        for (int64_t c = 0; c < D; c++) {
            double k = b->stiffness_matrix[r * D + c];
            if (k != 0.0) {
                acc = any ? acc + k * y[c] : k * y[c];
                any = 1;
            }
        }
        f[r] = -acc - b->damping_vector[r] * v[r];
    }
    f[1] = f[1] - tip * b->gravity * b->length * (trig ? trig[0] : fl_cos(y[1]));
    if (massive || b->mbgl != 0.0) { /* massive: the rig's layout, mbgl != 0 (no branch in a vectorized loop) */
        double cos_b = trig ? trig[1] : fl_cos(y[0]);
        for (int64_t r = 0; r < D; r++) f[r] = f[r] - b->gravity_scaled[r] * cos_b;
        double w = b->mean_vector[0] * y[0]; /* beam._mean_deflection */
        for (int64_t c = 1; c < D; c++) w = w + b->mean_vector[c] * y[c];
        f[0] = f[0] + b->mbgl * (trig ? trig[2] : fl_sin(y[0])) * w;
    }
    /* derivatives */
    for (int64_t r = 0; r < S; r += 2) dx[r] = xs[r + 1];
    if (!prescribed) {
        const double z = trig ? trig[4] : xs[1] / b->coulomb_velocity;
        const double tanh_z = trig ? copysign(-trig[3] / (trig[3] + 2.0), z) : beam_tanh(z); /* beam_tanh */
        double friction = b->viscous * xs[1] + b->coulomb * tanh_z; /* beam._friction */
        if (backlash) {
            double tau = gear_torque(b, xs[0] - xs[4], xs[1] - xs[5]);
            dx[1] = (torque - friction - tau) / b->inertia;
            f[0] = f[0] + tau;
        } else {
            f[0] = f[0] + (torque - friction);
        }
    } else {
        dx[0] = p1;
        dx[1] = p2;
        if (backlash) f[0] = f[0] + gear_torque(b, p0 - xs[4], p1 - xs[5]);
    }
    if (base_prescribed) { /* the free coordinates [θt, r …], driven by the base's acceleration */
        const int64_t F = D - 1;
        double g[FLEXARM_MAX_DOFS];
        for (int64_t r = 0; r < F; r++) g[r] = f[r + 1] - b->base_column[r] * p2;
        for (int64_t r = 0; r < F; r++) { /* beam._solve */
            double acc = inv[r * F * n] * g[0];
            for (int64_t c = 1; c < F; c++) acc = acc + inv[(r * F + c) * n] * g[c];
            dx[2 * (r + 1) + 1] = acc; /* acceleration_rows[1:] without backlash */
        }
        return;
    }
    for (int64_t r = 0; r < D; r++) { /* beam._solve */
        double acc = inv[r * D * n] * f[0];
        for (int64_t c = 1; c < D; c++) acc = acc + inv[(r * D + c) * n] * f[c];
        dx[2 * (backlash ? positions[r] : r) + 1] = acc; /* acceleration_rows */
    }
}

/* beam.gauge_torque: the base bending moment at the state xs with its derivative dx. */
static inline AI double beam_gauge(const Batch *restrict b, const int64_t D, const int64_t backlash,
                                   const int64_t massive, const double *restrict trig, const double *restrict xs,
                                   const double *restrict dx, double tip) {
    const int64_t base = backlash ? 4 : 0, mode = backlash ? 6 : 4;
    double acc[FLEXARM_MAX_DOFS];
    acc[0] = dx[base + 1];
    acc[1] = dx[3];
    for (int64_t k = 0; k < D - 2; k++) acc[k + 2] = dx[mode + 2 * k + 1];
    double theta_b = xs[base], theta_t = xs[2];
    double gamma = tip * (b->length2) * acc[1] + tip * b->gravity * b->length * (trig ? trig[0] : fl_cos(theta_t));
    gamma = gamma + b->damping * xs[3];
    if (massive || b->ml2 != 0.0) {
        double inertial = b->inertia_rows[0] * acc[0];
        for (int64_t k = 1; k < D; k++) inertial = inertial + b->inertia_rows[k] * acc[k];
        double w_bar = b->mean[0] * (theta_t - theta_b);
        for (int64_t k = 0; k < D - 2; k++) w_bar = w_bar + b->mean[k + 1] * xs[mode + 2 * k];
        double weight = 0.5 * (trig ? trig[1] : fl_cos(theta_b)) - (trig ? trig[2] : fl_sin(theta_b)) * w_bar;
        gamma = gamma + b->ml2 * inertial + b->mbgl * weight;
    }
    return gamma;
}

/* One sample of arm i on the beam: RK4 (beam.rk4_step) over the substeps with the drive's torque held
 * (drive_one ran before) or on the ideal motor's path (prescribed_slew_one ran before), then the true gauge
 * torque (plant.BeamPlant.gauge) and, for the ideal motor, the torque its path implies. */
static inline AI void beam_sample_one(const Batch *restrict b, int64_t i, const int64_t D, const int64_t backlash,
                                      const int64_t prescribed, double h) {
    const int64_t n = b->n, S = 2 * D + (backlash ? 2 : 0);
    double xs[FLEXARM_MAX_STATE], k1[FLEXARM_MAX_STATE], k2[FLEXARM_MAX_STATE], k3[FLEXARM_MAX_STATE],
        k4[FLEXARM_MAX_STATE], t[FLEXARM_MAX_STATE];
    for (int64_t r = 0; r < S; r++) xs[r] = b->x[r * n + i];
    const double tip = b->tip[i], torque = b->motor_torque[i], offset = b->offset[i];
    const double *inv = b->inverse + i;
    const double half = 0.5 * h, sixth = h / 6.0;
    const int64_t width = 3 * b->substeps + 1, len = b->stage_len;
    const int64_t first = prescribed ? b->stage_base[i] + b->step[i] * width : 0;
    for (int64_t s = 0; s < b->substeps; s++) {
        double a0 = 0.0, a1 = 0.0, a2 = 0.0, m0 = 0.0, m1 = 0.0, m2 = 0.0, e0 = 0.0, e1 = 0.0, e2 = 0.0;
        if (prescribed) {
            int64_t j = first + 3 * s;
            a0 = b->stage[j] + offset, a1 = b->stage[len + j], a2 = b->stage[2 * len + j];
            m0 = b->stage[j + 1] + offset, m1 = b->stage[len + j + 1], m2 = b->stage[2 * len + j + 1];
            e0 = b->stage[j + 2] + offset, e1 = b->stage[len + j + 2], e2 = b->stage[2 * len + j + 2];
        }
        beam_derivatives(b, D, backlash, prescribed, 0, b->positions, 0, xs, tip, inv, torque, a0, a1, a2, k1);
        for (int64_t r = 0; r < S; r++) t[r] = xs[r] + half * k1[r];
        beam_derivatives(b, D, backlash, prescribed, 0, b->positions, 0, t, tip, inv, torque, m0, m1, m2, k2);
        for (int64_t r = 0; r < S; r++) t[r] = xs[r] + half * k2[r];
        beam_derivatives(b, D, backlash, prescribed, 0, b->positions, 0, t, tip, inv, torque, m0, m1, m2, k3);
        for (int64_t r = 0; r < S; r++) t[r] = xs[r] + h * k3[r];
        beam_derivatives(b, D, backlash, prescribed, 0, b->positions, 0, t, tip, inv, torque, e0, e1, e2, k4);
        for (int64_t r = 0; r < S; r++) xs[r] = xs[r] + sixth * (k1[r] + 2.0 * k2[r] + 2.0 * k3[r] + k4[r]);
    }
    double gamma;
    if (prescribed) {
        int64_t end = first + 3 * b->substeps;
        double p0 = b->stage[end] + offset, p1 = b->stage[len + end], p2 = b->stage[2 * len + end];
        xs[0] = p0;
        xs[1] = p1;
        beam_derivatives(b, D, backlash, prescribed, 0, b->positions, 0, xs, tip, inv, 0.0, p0, p1, p2, k1);
        gamma = beam_gauge(b, D, backlash, 0, 0, xs, k1, tip);
        /* dynamics.ideal_motor_torque with the reference acceleration at the next sample */
        int64_t k = b->base[i] + b->step[i] + 1;
        b->motor_torque[i] = gamma + b->inertia * b->ref[2 * b->ref_len + k] + b->viscous * p1 +
                             b->coulomb * fl_tanh(p1 / b->coulomb_velocity);
    } else {
        beam_derivatives(b, D, backlash, prescribed, 0, b->positions, 0, xs, tip, inv, torque, 0.0, 0.0, 0.0, k1);
        gamma = beam_gauge(b, D, backlash, 0, 0, xs, k1, tip);
    }
    for (int64_t r = 0; r < S; r++) b->x[r * n + i] = xs[r];
    b->gamma[i] = gamma;
}

/* The rig's beam (4 link coordinates y = [θb, θt, r2, r3] at state positions 2, 1, 3, 4, the gear with
 * backlash, the motor driven by its torque) for the arms i0 … i0 + m − 1 (m <= FLEXARM_BLOCK), vectorized
 * across the arms: beam_sample_one's operations in its order, so every bit is the same (IEEE arithmetic
 * without contraction). One vectorized loop over the block's lanes runs a whole RK4 substep of each lane
 * (RIG_LANES lanes an iteration), its four stages one after the other, each stage's cos, sin and expm1
 * (_elementary.h's, numpy's bits; rig_trig) inline before its derivatives; the stage's input, derivative and
 * accumulator are the lane's own local arrays, so that nothing but the block's state crosses the loop's
 * iterations and no pointer into the stages' arrays is left to alias. A second loop takes the true gauge torque
 * and the env's checks at the new state. With live, an arm where live[i] == 0 is computed and its results
 * dropped. */
static const int64_t RIG_POSITIONS[4] = {2, 1, 3, 4};

/* cos θt, cos θb, sin θb, the friction's expm1(−2|z|) and z = θm'/v_c of one lane's state xs. */
static inline AI void rig_trig(const Batch *restrict b, const double *restrict xs, double *restrict tg) {
    tg[0] = fl_cos(xs[2]);
    fl_sincos(xs[4], &tg[2], &tg[1]);
    const double z = xs[1] / b->coulomb_velocity;
    tg[3] = fl_expm1(-2.0 * fabs(z));
    tg[4] = z;
}

/* k = f(in) of arm i at the lane's state in, with its trig (rig_trig). */
static inline AI void rig_derivatives(const Batch *restrict b, int64_t i, const double *restrict in,
                                      double *restrict tg, double *restrict k) {
    rig_trig(b, in, tg);
    beam_derivatives(b, 4, 1, 0, 1, RIG_POSITIONS, tg, in, b->tip[i], b->inverse + i, b->motor_torque[i], 0.0, 0.0,
                     0.0, k);
}

/* The independent lanes one iteration of the rig's vectorized substep loop runs, interleaved stage by stage: a
 * stage's chain of dependent operations (trig, derivatives, update) is long, and a second vector of lanes gives the
 * core independent work to overlap it with. */
#define RIG_LANES 2

/* One RK4 substep of the arms i[l] from the lanes' states xs[l] (updated in place), l < lanes, each lane's
 * stages in order: k1 … k4, the accumulator k1 + 2 k2 + 2 k3 (in that order), the stages' inputs xs + half k1,
 * xs + half k2, xs + h k3, then the new state xs + sixth (acc + k4). */
static inline AI void rig_substep(const Batch *restrict b, const int lanes, const int64_t *restrict i, double h,
                                  double half, double sixth, double (*restrict xs)[10]) {
    double k[RIG_LANES][10], t[RIG_LANES][10], acc[RIG_LANES][10], tg[RIG_LANES][5];
#pragma GCC unroll 8
    for (int l = 0; l < lanes; l++) rig_derivatives(b, i[l], xs[l], tg[l], k[l]);
#pragma GCC unroll 8
    for (int l = 0; l < lanes; l++)
        for (int r = 0; r < 10; r++) {
            acc[l][r] = k[l][r];
            t[l][r] = xs[l][r] + half * k[l][r];
        }
#pragma GCC unroll 8
    for (int l = 0; l < lanes; l++) rig_derivatives(b, i[l], t[l], tg[l], k[l]);
#pragma GCC unroll 8
    for (int l = 0; l < lanes; l++)
        for (int r = 0; r < 10; r++) {
            acc[l][r] = acc[l][r] + 2.0 * k[l][r];
            t[l][r] = xs[l][r] + half * k[l][r];
        }
#pragma GCC unroll 8
    for (int l = 0; l < lanes; l++) rig_derivatives(b, i[l], t[l], tg[l], k[l]);
#pragma GCC unroll 8
    for (int l = 0; l < lanes; l++)
        for (int r = 0; r < 10; r++) {
            acc[l][r] = acc[l][r] + 2.0 * k[l][r];
            t[l][r] = xs[l][r] + h * k[l][r];
        }
#pragma GCC unroll 8
    for (int l = 0; l < lanes; l++) rig_derivatives(b, i[l], t[l], tg[l], k[l]);
#pragma GCC unroll 8
    for (int l = 0; l < lanes; l++)
        for (int r = 0; r < 10; r++) xs[l][r] = xs[l][r] + sixth * (acc[l][r] + k[l][r]);
}

/* rig_substep of the lanes j, j + stride … (lanes <= RIG_LANES of them) of the block's states x (rows of lanes), in
 * place. Its arrays are declared here, not in the vectorized loop's body: there the simd lowering would make them
 * arrays of lanes in memory. */
static inline AI void rig_lane_substep(const Batch *restrict b, const int lanes, int64_t i0, int64_t j,
                                       int64_t stride, double h, double half, double sixth, double *restrict x) {
    double xs[RIG_LANES][10];
    int64_t i[RIG_LANES];
#pragma GCC unroll 8
    for (int l = 0; l < lanes; l++) {
        i[l] = i0 + j + l * stride;
        for (int r = 0; r < 10; r++) xs[l][r] = x[r * FLEXARM_BLOCK + j + l * stride];
    }
    rig_substep(b, lanes, i, h, half, sixth, xs);
#pragma GCC unroll 8
    for (int l = 0; l < lanes; l++)
        for (int r = 0; r < 10; r++) x[r * FLEXARM_BLOCK + j + l * stride] = xs[l][r];
}

/* The true gauge torque (beam_gauge) of lane j at the block's state x. */
static inline AI double rig_lane_gauge(const Batch *restrict b, int64_t i0, int64_t j, const double *restrict x) {
    const int64_t i = i0 + j;
    double xs[10], k[10], tg[5];
    for (int r = 0; r < 10; r++) xs[r] = x[r * FLEXARM_BLOCK + j];
    rig_derivatives(b, i, xs, tg, k);
    return beam_gauge(b, 4, 1, 1, tg, xs, k, b->tip[i]);
}

/* check_one of lane j at the block's state x and gauge torque gamma: bit 0 non-finite, bit 1 strained. */
static inline AI int rig_lane_check(const Batch *restrict b, int64_t j, const double *restrict x, double gamma) {
    double sum = x[j]; /* the env's sum(x[1:], x[0]) in its order */
    for (int r = 1; r < 10; r++) sum += x[r * FLEXARM_BLOCK + j];
    const int bad = !isfinite(sum);
    return bad | ((!bad && fabs(gamma) > b->strain_limit) << 1);
}

/* The sample of the block's arms (drive_one ran before): the substeps, the true gauge torque and the env's checks
 * (check_one's, vectorized here; beam_sense_one, after, changes neither the state nor the torque). */
static inline AI void rig_sample_block(const Batch *restrict b, int64_t i0, int64_t m, const uint8_t *restrict live,
                                       uint8_t *restrict nonfinite, uint8_t *restrict strained, double h) {
    const int64_t n = b->n;
    double x[10 * FLEXARM_BLOCK], gamma[FLEXARM_BLOCK];
    int flags[FLEXARM_BLOCK];
    for (int r = 0; r < 10; r++)
        for (int64_t j = 0; j < m; j++) x[r * FLEXARM_BLOCK + j] = b->x[r * n + i0 + j];
    const double half = 0.5 * h, sixth = h / 6.0; /* beam_sample_one's, once for the block */
    for (int64_t s = 0; s < b->substeps; s++) {
        /* the block's lanes RIG_LANES at a time, stride apart; those left over (m not a multiple of RIG_LANES)
         * one at a time */
        const int64_t stride = m / RIG_LANES;
#pragma omp simd
        for (int64_t j = 0; j < stride; j++) rig_lane_substep(b, RIG_LANES, i0, j, stride, h, half, sixth, x);
        for (int64_t j = RIG_LANES * stride; j < m; j++) rig_lane_substep(b, 1, i0, j, 0, h, half, sixth, x);
    }
#pragma omp simd
    for (int64_t j = 0; j < m; j++) { /* at the new state */
        gamma[j] = rig_lane_gauge(b, i0, j, x);
        flags[j] = rig_lane_check(b, j, x, gamma[j]);
    }
    for (int64_t j = 0; j < m; j++) {
        const int64_t i = i0 + j;
        if (live != 0 && !live[i]) continue;
        for (int r = 0; r < 10; r++) b->x[r * n + i] = x[r * FLEXARM_BLOCK + j];
        b->gamma[i] = gamma[j];
        nonfinite[i] |= (uint8_t)(flags[j] & 1);
        strained[i] |= (uint8_t)(flags[j] >> 1);
    }
}

/* True if the stiffness matrix's nonzero entries are exactly K00, K01, K10, K11, K22 and K33. */
static inline AI int rig_stiffness(const Batch *restrict b) {
    const double *K = b->stiffness_matrix;
    for (int r = 0; r < 4; r++)
        for (int c = 0; c < 4; c++) {
            int nonzero = (r < 2 && c < 2) || (r == c);
            if ((K[4 * r + c] != 0.0) != nonzero) return 0;
        }
    return 1;
}

/* True if the beam is the rig's layout that rig_sample_block is written for. */
static inline AI int rig_layout(const Batch *restrict b, const int64_t D, const int64_t backlash,
                                const int64_t prescribed) {
    return D == 4 && backlash && !prescribed && b->n_state == 10 && b->positions[0] == 2 && b->positions[1] == 1 &&
           b->positions[2] == 3 && b->positions[3] == 4 && b->mbgl != 0.0 && b->ml2 != 0.0 && rig_stiffness(b);
}

/* Python's k % m (m > 0): never negative. */
static inline AI int64_t modulo(int64_t k, int64_t m) {
    int64_t r = k % m;
    return (r < 0) ? r + m : r;
}

/* The rig channel's reading (sensors.TorqueChannel.read) of sample k of arm i from its true torque gamma, its
 * noise-stream draws at noise[draw] (white noise, then the drift's increment), updating the channel's state:
 * 1. drift (a random walk), 2. bias, drift and mains through the low-pass, 3. the delay, 4. white noise and
 * the ADC, 5. faults (their schedule applied by the env before the sample). */
static inline AI double rig_read(const Batch *restrict b, int64_t i, int64_t k, double gamma, int64_t draw) {
    double drift = (b->noise_width > 1) ? b->drift[i] + b->drift_scale * b->noise[draw + 1] : b->drift[i];
    double u = gamma + b->bias[i] + drift + b->amplitude[i] * scalar_sin(b->omega * ((double)k * b->dt) + b->phase[i]);
    double filtered = b->filtered[i] + b->alpha * (u - b->filtered[i]);
    double *history = b->history + i * b->ring;
    history[modulo(k, b->ring)] = filtered;
    double delayed = history[modulo(k - b->lag, b->ring)];
    if (b->frac != 0.0) delayed = (1.0 - b->frac) * delayed + b->frac * history[modulo(k - b->lag - 1, b->ring)];
    double white = (b->noise_width > 0) ? b->noise_std * b->noise[draw] : 0.0;
    double value = delayed + 0.0 + white;
    double lsb = b->torque_lsb * floor(value / b->torque_lsb + 0.5);
    value = clip(b->quantize ? lsb : value, -b->torque_full_scale, b->torque_full_scale);
    double held = value, fresh = 1.0;
    if (b->faults) {
        value = (k < b->stuck_until[i]) ? b->stuck[i] : value;
        int dropout = k < b->dropout_until[i];
        value = dropout ? NAN : value;
        held = dropout ? b->held[i] : value;
        fresh = dropout ? 0.0 : 1.0;
    }
    b->drift[i] = drift;
    b->filtered[i] = filtered;
    b->last[i] = value;
    b->held[i] = held;
    b->fresh[i] = fresh;
    return value;
}

/* sensors.read_encoder and filter_rate on the link base, the gauge channel's reading of the true torque
 * gamma[i] (the paper's: read_torque; the rig's: TorqueChannel.read), and the sample counter. */
static inline AI void beam_sense_one(const Batch *restrict b, int64_t i) {
    const int64_t n = b->n;
    double xb = b->x[b->base_row * n + i];
    double counts = b->encoder_resolution * floor(xb / b->encoder_resolution + 0.5);
    double theta_read = b->quantize ? counts : xb;
    double rate = b->rate[i];
    b->rate[i] = rate + b->rate_alpha * ((theta_read - b->theta_read[i]) / b->dt - rate);
    b->theta_read[i] = theta_read;
    const int64_t draw = b->noise_offset[i] + b->cursor[i] * b->noise_width; /* 0 in the one-value stand-in */
    b->cursor[i] += b->noise_advance;
    const int64_t k = b->step[i] + 1;
    b->torque_read[i] = (b->channel == 0) ? paper_read(b, i, b->gamma[i], b->noise[draw])
                                          : rig_read(b, i, k, b->gamma[i], draw);
    b->step[i] = k;
}

/* One sample of the live arms on the beam plant: drive, RK4, gauge, sensors, checks. */
static inline AI void beam_advance(const Batch *restrict b, const double *restrict action,
                                   const uint8_t *restrict live, uint8_t *restrict nonfinite,
                                   uint8_t *restrict strained, const int64_t D, const int64_t backlash) {
    const int64_t n = b->n;
    const double h = b->dt / (double)b->substeps;
    const int64_t prescribed = b->mode == 2;
    if (live == 0) {
        if (prescribed) {
#pragma omp simd
            for (int64_t i = 0; i < n; i++) prescribed_slew_one(b, i, action[i]);
        } else {
#pragma omp simd
            for (int64_t i = 0; i < n; i++) drive_one(b, i, action[i]);
        }
        if (rig_layout(b, D, backlash, prescribed)) { /* the checks in rig_sample_block */
            for (int64_t i0 = 0; i0 < n; i0 += FLEXARM_BLOCK)
                rig_sample_block(b, i0, (n - i0 < FLEXARM_BLOCK) ? n - i0 : FLEXARM_BLOCK, 0, nonfinite, strained,
                                 h);
            for (int64_t i = 0; i < n; i++) beam_sense_one(b, i);
        } else {
            for (int64_t i = 0; i < n; i++) beam_sample_one(b, i, D, backlash, prescribed, h);
            for (int64_t i = 0; i < n; i++) beam_sense_one(b, i);
            for (int64_t i = 0; i < n; i++) check_one(b, i, nonfinite, strained);
        }
    } else if (rig_layout(b, D, backlash, prescribed)) { /* the same, the arms that do not run left as they are */
        for (int64_t i = 0; i < n; i++)
            if (live[i]) drive_one(b, i, action[i]);
        for (int64_t i0 = 0; i0 < n; i0 += FLEXARM_BLOCK)
            rig_sample_block(b, i0, (n - i0 < FLEXARM_BLOCK) ? n - i0 : FLEXARM_BLOCK, live, nonfinite, strained, h);
        for (int64_t i = 0; i < n; i++)
            if (live[i]) beam_sense_one(b, i);
    } else {
        for (int64_t i = 0; i < n; i++)
            if (live[i]) {
                if (prescribed)
                    prescribed_slew_one(b, i, action[i]);
                else
                    drive_one(b, i, action[i]);
                beam_sample_one(b, i, D, backlash, prescribed, h);
                beam_sense_one(b, i);
                check_one(b, i, nonfinite, strained);
            }
    }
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

int64_t flexarm_advance(const Batch *restrict batch, const double *restrict action, const uint8_t *restrict live,
                        uint8_t *restrict nonfinite, uint8_t *restrict strained);

#ifndef FLEXARM_COUNT_FLOPS
/* A masked sample of the lumped plant with most arms live (a step that autoresets a few arms): every arm
 * runs through the vectorized loops of live == NULL and the arms held out get back what the sample wrote
 * (state, drive, sensors, channel, counters, flags). A held-out arm runs from its first sample (its step
 * counter is 0 meanwhile), so that it reads its tables within their bounds, as the numpy backend's arms
 * outside `live` do. Returns 0 and changes nothing where it does not apply (too many arms held out, no
 * memory): the masked loops run then. */
static int advance_held_out(const Batch *restrict b, const double *restrict action, const uint8_t *restrict live,
                            uint8_t *restrict nonfinite, uint8_t *restrict strained, int64_t *restrict flagged) {
    const int64_t n = b->n, S = b->n_state, ring = (b->channel == 1) ? b->ring : 0;
    int64_t held = 0;
    for (int64_t i = 0; i < n; i++) held += !live[i];
    if (3 * held > n) return 0; /* the masked loops cost the live arms only: cheaper with a third held out */
    const int64_t floats = S + 7 + ((b->channel == 1) ? 5 + ring : 0);
    int64_t *held_index = (int64_t *)malloc((size_t)(held ? held : 1) * 4 * sizeof(int64_t));
    double *saved = (double *)malloc((size_t)(held ? held : 1) * (size_t)floats * sizeof(double));
    if (held_index == 0 || saved == 0) {
        free(held_index);
        free(saved);
        return 0;
    }
    int64_t *ints = held_index + held; /* step, cursor, nonfinite | strained << 1 per held-out arm */
    double *const out[] = {b->integral, b->motor_torque, b->theta_read, b->rate, b->torque_read, b->offset,
                           b->gamma};
    double *const channel[] = {b->drift, b->filtered, b->last, b->held, b->fresh};
    for (int64_t i = 0, j = 0; i < n; i++) {
        if (live[i]) continue;
        double *row = saved + j * floats;
        for (int64_t r = 0; r < S; r++) row[r] = b->x[r * n + i];
        for (int64_t r = 0; r < 7; r++) row[S + r] = out[r][i];
        if (b->channel == 1) {
            for (int64_t r = 0; r < 5; r++) row[S + 7 + r] = channel[r][i];
            for (int64_t r = 0; r < ring; r++) row[S + 12 + r] = b->history[i * ring + r];
        }
        held_index[j] = i;
        ints[3 * j] = b->step[i];
        ints[3 * j + 1] = b->cursor[i];
        ints[3 * j + 2] = nonfinite[i] | (strained[i] << 1);
        b->step[i] = 0;
        j++;
    }
    flexarm_advance(b, action, 0, nonfinite, strained);
    for (int64_t j = 0; j < held; j++) {
        const int64_t i = held_index[j];
        const double *row = saved + j * floats;
        for (int64_t r = 0; r < S; r++) b->x[r * n + i] = row[r];
        for (int64_t r = 0; r < 7; r++) out[r][i] = row[S + r];
        if (b->channel == 1) {
            for (int64_t r = 0; r < 5; r++) channel[r][i] = row[S + 7 + r];
            for (int64_t r = 0; r < ring; r++) b->history[i * ring + r] = row[S + 12 + r];
        }
        b->step[i] = ints[3 * j];
        b->cursor[i] = ints[3 * j + 1];
        nonfinite[i] = (uint8_t)(ints[3 * j + 2] & 1);
        strained[i] = (uint8_t)(ints[3 * j + 2] >> 1);
    }
    free(held_index);
    free(saved);
    int64_t count = 0;
    for (int64_t i = 0; i < n; i++) count += nonfinite[i] | strained[i];
    *flagged = count;
    return 1;
}
#endif

/* One sensor sample of every arm (live == NULL) or of the arms where live[i] != 0: drive, RK4
 * (substeps steps, dynamics.step_torque_components), sensors. The arm loops of live == NULL carry no
 * branch, so that they vectorize; the plants' RK4 runs a block of arms at a time (lumped_block,
 * rig_sample_block), vectorized with or without live. Returns the number of arms with a nonfinite or
 * strained flag after the sample. */
FLEXARM_TARGETS
int64_t flexarm_advance(const Batch *restrict batch, const double *restrict action, const uint8_t *restrict live,
                        uint8_t *restrict nonfinite, uint8_t *restrict strained) {
#ifndef FLEXARM_COUNT_FLOPS
    int64_t held_out_flagged = 0;
    if (live != 0 && batch->plant == 0 && advance_held_out(batch, action, live, nonfinite, strained, &held_out_flagged))
        return held_out_flagged;
#endif
    /* A local copy: the arrays' stores cannot alias its scalars, so the loops see them as invariant. */
    const Batch local = *batch;
    const Batch *restrict b = &local;
    const int64_t n = b->n;
    const double h = b->dt / (double)b->substeps;
    if (b->plant == 1) {
        /* the rig's beam (3 modes) with backlash with its sizes known to the compiler; any other beam generic */
        if (b->dofs == 4 && b->backlash)
            beam_advance(b, action, live, nonfinite, strained, 4, 1);
        else
            beam_advance(b, action, live, nonfinite, strained, b->dofs, b->backlash);
    } else if (b->mode == 2 && live == 0) {
#pragma omp simd
        for (int64_t i = 0; i < n; i++) prescribed_slew_one(b, i, action[i]);
        lumped_advance(b, 0, 1, h);
#pragma omp simd
        for (int64_t i = 0; i < n; i++) prescribed_end_one(b, i, action[i]);
#pragma omp simd
        for (int64_t i = 0; i < n; i++) sense_one(b, i);
        for (int64_t i = 0; i < n; i++) check_one(b, i, nonfinite, strained);
    } else if (b->mode == 2) {
        for (int64_t i = 0; i < n; i++)
            if (live[i]) prescribed_slew_one(b, i, action[i]);
        lumped_advance(b, live, 1, h);
        for (int64_t i = 0; i < n; i++)
            if (live[i]) {
                prescribed_end_one(b, i, action[i]);
                sense_one(b, i);
                check_one(b, i, nonfinite, strained);
            }
    } else if (live == 0) {
#pragma omp simd
        for (int64_t i = 0; i < n; i++) drive_one(b, i, action[i]);
        lumped_advance(b, 0, 0, h);
#pragma omp simd
        for (int64_t i = 0; i < n; i++) sense_one(b, i);
        for (int64_t i = 0; i < n; i++) check_one(b, i, nonfinite, strained);
    } else {
        for (int64_t i = 0; i < n; i++)
            if (live[i]) drive_one(b, i, action[i]);
        lumped_advance(b, live, 0, h);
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

/* `count` samples of every arm (flexarm_advance with live == NULL), stopping after the first that leaves an
 * arm flagged: the samples of an env step with frame_skip > 1 in one call, where the env knows that no event,
 * fault, noise refill or episode end falls among them. Returns the samples run; *flagged gets the number of
 * flagged arms after the last. */
int64_t flexarm_advance_run(const Batch *restrict batch, const double *restrict action, uint8_t *restrict nonfinite,
                            uint8_t *restrict strained, int64_t count, int64_t *restrict flagged) {
    int64_t done = 0, f = 0;
    while (done < count) {
        f = flexarm_advance(batch, action, 0, nonfinite, strained);
        done++;
        if (f) break;
    }
    *flagged = f;
    return done;
}

/* env.reward, the clipped float32 observation and the float values of the info of every arm, at the arms'
 * current samples. */
static inline __attribute__((always_inline)) float observe(double value, int bad, double low, double high) {
    /* env._observations: NaN read as 0 in a non-finite arm (bad), clipped to the bounds (NaN kept), float32 */
    return (float)clip((bad && isnan(value)) ? 0.0 : value, low, high);
}

FLEXARM_TARGETS
void flexarm_finish(const Batch *restrict batch, const double *restrict action, const uint8_t *restrict nonfinite,
                    float *restrict obs, double *restrict reward) {
    const Batch local = *batch;
    const Batch *restrict b = &local;
    const int64_t n = b->n, len = b->ref_len;
    const double *x = b->x;
    const double lo0 = b->obs_low[0], lo1 = b->obs_low[1], lo2 = b->obs_low[2], lo3 = b->obs_low[3],
                 lo4 = b->obs_low[4], lo5 = b->obs_low[5];
    const double hi0 = b->obs_high[0], hi1 = b->obs_high[1], hi2 = b->obs_high[2], hi3 = b->obs_high[3],
                 hi4 = b->obs_high[4], hi5 = b->obs_high[5];
    const double lo6 = b->obs_low[6], hi6 = b->obs_high[6];
    const int64_t base = b->base_row * n; /* the link base θb: the encoder's and the deflection rate's */
    float *restrict column = b->scratch;
#pragma omp simd
    for (int64_t i = 0; i < n; i++) {
        int64_t k = b->base[i] + b->step[i];
        double e = (x[2 * n + i] - b->ref[k]) / b->tracking_scale;
        double v = (x[base + n + i] - x[3 * n + i]) / b->vibration_scale;
        double a = action[i];
        reward[i] = -(b->w_tracking * (e * e) + b->w_vibration * (v * v) + b->w_effort * (a * a));
        int bad = nonfinite[i];
        column[i] = observe(b->theta_read[i], bad, lo0, hi0);
        column[n + i] = observe(b->rate[i], bad, lo1, hi1);
        column[2 * n + i] = observe(b->held[i], bad, lo2, hi2); /* the gauge through the sample-and-hold */
        column[3 * n + i] = observe(b->ref[k], bad, lo3, hi3);
        column[4 * n + i] = observe(b->ref[len + k], bad, lo4, hi4);
        column[5 * n + i] = observe(b->gripper[i], bad, lo5, hi5);
        column[6 * n + i] = observe(b->fresh[i], bad, lo6, hi6);
        double *info = b->info;
        info[i] = (double)b->step[i] * b->dt;
        info[n + i] = b->mass[i];
        info[2 * n + i] = x[2 * n + i];
        info[3 * n + i] = x[3 * n + i];
        info[4 * n + i] = x[base + i];
        info[5 * n + i] = b->gamma[i];
        info[6 * n + i] = b->motor_torque[i];
    }
    for (int64_t i = 0; i < n; i++)
        for (int j = 0; j < 7; j++) obs[7 * i + j] = column[j * n + i];
}

/* The free block's size of the beam's inverse mass matrix (0 on the lumped plant). */
static int64_t reset_free(const Batch *restrict b) {
    return (b->plant == 1) ? b->dofs - ((b->mode == 2 && !b->backlash) ? 1 : 0) : 0;
}

/* One arm's start (flexarm_reset's, below). */
static void reset_arm(const Batch *restrict b, int64_t i, const double *restrict start, int64_t base, double bias_std,
                      int64_t free) {
    const int64_t n = b->n, S = b->n_state;
    const double integral = start[S], torque = start[S + 1], theta_read = start[S + 2], gamma = start[S + 3],
                 payload = start[S + 4];
    for (int64_t r = 0; r < S; r++) b->x[r * n + i] = start[r];
    b->mass[i] = payload;
    b->integral[i] = integral;
    b->motor_torque[i] = torque;
    b->theta_read[i] = theta_read;
    b->rate[i] = 0.0;
    b->gamma[i] = gamma;
    b->gripper[i] = 0.0;
    b->offset[i] = 0.0;
    b->step[i] = 0;
    b->base[i] = base;
    if (b->plant == 1) {
        b->tip[i] = start[S + 5];
        for (int64_t e = 0; e < free * free; e++) b->inverse[e * n + i] = start[S + 6 + e];
    }
    const int64_t first = b->noise_offset[i] + b->cursor[i] * b->noise_width; /* 0 in the stand-in */
    const int64_t second = first + b->noise_width;
    b->cursor[i] += 2 * b->noise_advance;
    b->bias[i] = b->bias[i] + bias_std * b->noise[first];
    if (b->channel == 0) {
        b->torque_read[i] = paper_read(b, i, gamma, b->noise[second]);
    } else {
        const double u = gamma + b->bias[i] + b->amplitude[i] * scalar_sin(b->phase[i]); /* prime */
        b->filtered[i] = u;
        for (int64_t r = 0; r < b->ring; r++) b->history[i * b->ring + r] = u;
        b->torque_read[i] = rig_read(b, i, 0, gamma, second);
    }
}

/* The start of an episode for the m arms index[0 … m − 1], all from one template (vector_env._EpisodeStart):
 * what vector_env._start_episodes writes, in one pass, for the arms whose episode draws nothing but its noise
 * (the env has run the channel's start, TorqueChannel.start's draws from the episode generators, before).
 * start holds the rest state (n_state values), the integral, the motor torque, the encoder's reading, the true
 * gauge torque and the payload, then on the beam the tip mass and the inverse mass matrix (f x f); base is the
 * reference table's offset (the env writes the ideal motor's stage_base). Each arm takes two samples of its noise stream (the env has
 * checked that every block holds them): the first's first value times bias_std is its tare bias, the second
 * is the first reading's, at sample 0, with the channel primed at rest (TorqueChannel.prime). */
void flexarm_reset(const Batch *restrict b, const int64_t *restrict index, int64_t m, const double *restrict start,
                   int64_t base, double bias_std) {
    const int64_t free = reset_free(b);
    for (int64_t j = 0; j < m; j++) reset_arm(b, index[j], start, base, bias_std, free);
}

/* flexarm_start, `samples` flexarm_advance of every arm (live == NULL) or of the arms where live[i] != 0 (the
 * others were reset before, or are reset here) and flexarm_finish in one call: an env step with no event, fault,
 * noise refill or leak in it. After a sample that flags an arm or ends an arm's episode (n_steps), the arms
 * still running are written to mask (n) and only they run on, as in vector_env's loop.
 * With reset (not NULL), the arms where reset[i] != 0 first start an episode from start and base, as
 * flexarm_reset starts them, after the paper channel's start (their bias cleared): the env's autoresets of the
 * step, when they all start alike on the paper's channel (the env holds them out of live). The arms outside
 * live get a reward of 0, those whose state became non-finite -1e3 (the env's penalty). Then the episodes' ends
 * from n_steps (the env's samples after which arm i is truncated): truncated[i] and ends[0 … 1] as written
 * below. Returns -1 (nothing changed) for a non-finite action, else the number of flagged arms. */
int64_t flexarm_step(const Batch *restrict batch, const double *restrict given, double *restrict action,
                     const uint8_t *restrict live, uint8_t *restrict nonfinite, uint8_t *restrict strained,
                     float *restrict obs, double *restrict reward, const uint8_t *restrict reset,
                     const double *restrict start, int64_t base, double bias_std, const int64_t *restrict n_steps,
                     uint8_t *restrict truncated, int64_t *restrict ends, int64_t samples, uint8_t *restrict mask) {
    if (flexarm_start(batch, given, action, nonfinite, strained)) return -1;
    if (reset) { /* the autoresets of the step, after the actions were checked (the env holds them out of live) */
        const int64_t n = batch->n, free = reset_free(batch);
        for (int64_t i = 0; i < n; i++) {
            if (!reset[i]) continue;
            batch->bias[i] = 0.0; /* the paper channel's start (vector_env: the only channel reset here) */
            reset_arm(batch, i, start, base, bias_std, free);
        }
    }
    const int64_t n = batch->n;
    const uint8_t *running = live;
    int64_t flagged = 0;
    for (int64_t s = 0; s < samples; s++) {
        if (s > 0) { /* vector_env's loop: the arms flagged, or at their episode's end, sit the step's rest out */
            int64_t count = 0;
            for (int64_t i = 0; i < n; i++) {
                const uint8_t run = (running == NULL || running[i]) & !nonfinite[i] & !strained[i] &
                                    (batch->step[i] < n_steps[i]);
                mask[i] = run;
                count += run;
            }
            if (count == 0) break;
            if (running != NULL || count < n) running = mask; /* (every arm runs: the unmasked loops) */
        }
        flagged = flexarm_advance(batch, action, running, nonfinite, strained);
    }
    flexarm_finish(batch, action, nonfinite, obs, reward);
    for (int64_t i = 0; i < n; i++) { /* the env's rewards of flagged and held-out arms (vector_env._end_step's) */
        if (nonfinite[i]) reward[i] = -1e3; /* a diverged arm */
        if (live && !live[i]) reward[i] = 0.0; /* held out (reset before this sample, or here): no reward */
    }
    /* The episode ends: truncated where an arm that ran and was not flagged reached its last sample; ends[0] counts
     * them, ends[1] is the fewest samples any arm has left (n_steps[i] - step[i]). */
    int64_t count = 0, fewest = INT64_MAX;
    for (int64_t i = 0; i < n; i++) {
        const int64_t left = n_steps[i] - batch->step[i];
        const uint8_t ended = (left <= 0) & !nonfinite[i] & !strained[i] & (live == NULL || live[i] != 0);
        truncated[i] = ended;
        count += ended;
        fewest = left < fewest ? left : fewest;
    }
    ends[0] = count;
    ends[1] = fewest;
    return flagged;
}

#ifndef FLEXARM_COUNT_FLOPS
/* ---------------------------------------------------------------------------------------------------
 * The machine's peak for one core (flexarm_env.compiled.fma_peak, flexarm perf's roofline): `iterations`
 * rounds of FLEXARM_FMA_CHAINS independent fused multiply-add chains, x = x * multiplier + addend, enough
 * chains to hide the FMA's latency on two pipes. On x86-64 with AVX2 and FMA (the kernel's x86-64-v3 clone)
 * each chain is 4 doubles wide; elsewhere it is scalar fma(). Sets *flops (an FMA is 2) and returns the
 * chains' sum, so that nothing is optimized away.
 * --------------------------------------------------------------------------------------------------- */
#define FLEXARM_FMA_CHAINS 12
#define FLEXARM_FMA_EACH(X) X(0) X(1) X(2) X(3) X(4) X(5) X(6) X(7) X(8) X(9) X(10) X(11)

static double fma_loop_scalar(int64_t iterations, double multiplier, double addend) {
#define FLEXARM_FMA_START(j) double r##j = 1.0 + 0.001 * j;
#define FLEXARM_FMA_STEP(j) r##j = fma(r##j, multiplier, addend);
#define FLEXARM_FMA_SUM(j) sum += r##j;
    FLEXARM_FMA_EACH(FLEXARM_FMA_START)
    for (int64_t k = 0; k < iterations; k++) {
        FLEXARM_FMA_EACH(FLEXARM_FMA_STEP)
    }
    double sum = 0.0;
    FLEXARM_FMA_EACH(FLEXARM_FMA_SUM)
    return sum;
}

#if defined(__GNUC__) && defined(__x86_64__)
#include <immintrin.h>
#define FLEXARM_FMA_AVX2 1
__attribute__((target("avx2,fma"))) static double fma_loop_avx2(int64_t iterations, double multiplier,
                                                                 double addend) {
#define FLEXARM_FMA_START4(j) __m256d r##j = _mm256_set1_pd(1.0 + 0.001 * j);
#define FLEXARM_FMA_STEP4(j) r##j = _mm256_fmadd_pd(r##j, m, a);
#define FLEXARM_FMA_SUM4(j) total = _mm256_add_pd(total, r##j);
    const __m256d m = _mm256_set1_pd(multiplier), a = _mm256_set1_pd(addend);
    FLEXARM_FMA_EACH(FLEXARM_FMA_START4)
    for (int64_t k = 0; k < iterations; k++) {
        FLEXARM_FMA_EACH(FLEXARM_FMA_STEP4)
    }
    __m256d total = _mm256_setzero_pd();
    FLEXARM_FMA_EACH(FLEXARM_FMA_SUM4)
    double lanes[4];
    _mm256_storeu_pd(lanes, total);
    return lanes[0] + lanes[1] + lanes[2] + lanes[3];
}
#endif

double flexarm_fma_loop(int64_t iterations, double multiplier, double addend, int64_t *flops) {
#ifdef FLEXARM_FMA_AVX2
    __builtin_cpu_init();
    if (__builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma")) {
        *flops = 2 * 4 * FLEXARM_FMA_CHAINS * iterations;
        return fma_loop_avx2(iterations, multiplier, addend);
    }
#endif
    *flops = 2 * FLEXARM_FMA_CHAINS * iterations;
    return fma_loop_scalar(iterations, multiplier, addend);
}
#endif
