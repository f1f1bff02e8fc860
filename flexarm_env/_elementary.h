/* cos, sin and expm1 of the compiled kernel in plain IEEE arithmetic: flexarm_env/elementary.py's operations in
 * its order, so that numpy and this kernel give the same bits by construction (no fused multiply-adds: the kernel
 * is built with -ffp-contract=off, and numpy never contracts). Inlined and free of calls and branches, they
 * vectorize in the kernel's loops across the arms.
 *
 * FreeBSD msun's (fdlibm's) algorithms and coefficients, written without branches (every case computed, one
 * selected); elementary.py documents them. Accuracy (tests/test_elementary.py, against glibc's):
 *   fl_sincos, fl_sin, fl_cos   within 1 ulp for |x| < 2^19 π/2; NaN and ±inf give NaN
 *   fl_expm1                    within 1 ulp for x <= 0 (x < −40 taken as −40: −1); not for x > 0
 *   fl_tanh                     −e / (e + 2), e = fl_expm1(−2|z|), signed: within 3 ulp of numpy's tanh
 *
 * Included by _kernel.c, and through it by the counting build (_kernel_count.cpp), where double is _flops.h's
 * counting flop_t: there 2^k is std::ldexp on the value (counted with the exact operations) instead of bits.
 */
#ifndef FLEXARM_ELEMENTARY_H
#define FLEXARM_ELEMENTARY_H

#ifndef FLEXARM_COUNT_FLOPS
#include <string.h>
#endif

#define FL_INLINE static inline __attribute__((always_inline))

/* (v + FL_ROUNDER) − FL_ROUNDER is rint(v) for |v| < 2^51 (round to nearest even), in any vector width. */
#define FL_ROUNDER 0x1.8p52
#define FL_INV_PIO2 0x1.45f306dc9c883p-1 /* 2/π */
#define FL_PIO2_1 0x1.921fb54400000p+0   /* π/2's first 33 bits: n · FL_PIO2_1 exact for |n| < 2^20 */
#define FL_PIO2_2 0x1.0b4611a600000p-34  /* the next 33 bits */
#define FL_PIO2_2T 0x1.3198a2e037073p-69 /* π/2 − FL_PIO2_1 − FL_PIO2_2, rounded */
/* __kernel_sin on |r| <= π/4 */
#define FL_S1 -0x1.5555555555549p-3
#define FL_S2 0x1.111111110f8a6p-7
#define FL_S3 -0x1.a01a019c161d5p-13
#define FL_S4 0x1.71de357b1fe7dp-19
#define FL_S5 -0x1.ae5e68a2b9cebp-26
#define FL_S6 0x1.5d93a5acfd57cp-33
/* __kernel_cos on |r| <= π/4 */
#define FL_C1 0x1.555555555554cp-5
#define FL_C2 -0x1.6c16c16c15177p-10
#define FL_C3 0x1.a01a019cb1590p-16
#define FL_C4 -0x1.27e4f809c52adp-22
#define FL_C5 0x1.1ee9ebdb4b1c4p-29
#define FL_C6 -0x1.8fae9be8838d4p-37
#define FL_INV_LN2 0x1.71547652b82fep+0 /* 1/ln 2 */
#define FL_LN2_HI 0x1.62e42fee00000p-1  /* ln 2's first 32 bits: k · FL_LN2_HI exact for |k| < 2^21 */
#define FL_LN2_LO 0x1.a39ef35793c76p-33 /* ln 2 − FL_LN2_HI, rounded */
/* expm1's rational approximation on |r| <= ln 2 / 2 */
#define FL_Q1 -0x1.11111111110f4p-5
#define FL_Q2 0x1.a01a019fe5585p-10
#define FL_Q3 -0x1.4ce199eaadbb7p-14
#define FL_Q4 0x1.0cfca86e65239p-18
#define FL_Q5 -0x1.afdb76e09c32dp-23
#define FL_EXPM1_LOW -40.0           /* below it expm1 rounds to −1 */
#define FL_POW2_BIAS 4503599627371519.0 /* 2^52 + 1023: k + FL_POW2_BIAS holds k + 1023 in its low bits */

/* sin x and cos x (x in rad): elementary.sincos. x = n π/2 + y0 + y1, the quadrant q = n − 4 rint(n/4) in
 * {−2 … 2} (a double, so that the selects compare doubles). */
FL_INLINE void fl_sincos(double x, double *restrict sin_x, double *restrict cos_x) {
    /* elementary._reduce */
    const double fn = (x * FL_INV_PIO2 + FL_ROUNDER) - FL_ROUNDER;
    const double r0 = x - fn * FL_PIO2_1;
    double w = fn * FL_PIO2_2;
    const double r = r0 - w;
    w = fn * FL_PIO2_2T - ((r0 - r) - w);
    const double y0 = r - w;
    const double y1 = (r - y0) - w;
    const double q = fn - 4.0 * ((fn * 0.25 + FL_ROUNDER) - FL_ROUNDER);
    /* elementary._kernel_sin */
    const double z = y0 * y0;
    const double zz = z * z;
    const double rs = FL_S2 + z * (FL_S3 + z * FL_S4) + z * zz * (FL_S5 + z * FL_S6);
    const double v = z * y0;
    const double s = y0 - ((z * (0.5 * y1 - v * rs) - y1) - v * FL_S1);
    /* elementary._kernel_cos */
    const double rc = z * (FL_C1 + z * (FL_C2 + z * FL_C3)) + zz * zz * (FL_C4 + z * (FL_C5 + z * FL_C6));
    const double hz = 0.5 * z;
    const double wc = 1.0 - hz;
    const double c = wc + (((1.0 - wc) - hz) + (z * rc - y0 * y1));
    /* the quadrant: every comparison and negation done, then selected (the same operations for every x) */
    const int odd = (q == 1.0) | (q == -1.0);
    const int negative_sin = (q < -0.5) | (q > 1.5), negative_cos = (q > 0.5) | (q < -1.5);
    const double sin_r = odd ? c : s, cos_r = odd ? s : c;
    const double minus_sin = -sin_r, minus_cos = -cos_r;
    *sin_x = negative_sin ? minus_sin : sin_r;
    *cos_x = negative_cos ? minus_cos : cos_r;
}

/* sin x (x in rad): elementary.sin */
FL_INLINE double fl_sin(double x) {
    double s, c;
    fl_sincos(x, &s, &c);
    return s;
}

/* cos x (x in rad): elementary.cos */
FL_INLINE double fl_cos(double x) {
    double s, c;
    fl_sincos(x, &s, &c);
    return c;
}

/* 2^k for whole k in [−1022, 0], exactly: elementary._pow2 (k + 1023 moved into a double's exponent field). */
FL_INLINE double fl_pow2(double k) {
#ifdef FLEXARM_COUNT_FLOPS
    flop_counts[FLOP_FLOOR]++;
    return flop_t(std::ldexp(1.0, (int)k.v));
#else
    const double biased = k + FL_POW2_BIAS;
    uint64_t bits;
    memcpy(&bits, &biased, sizeof bits);
    bits <<= 52;
    double p;
    memcpy(&p, &bits, sizeof p);
    return p;
#endif
}

/* exp(x) − 1 for x <= 0: elementary.expm1 */
FL_INLINE double fl_expm1(double x) {
    x = (x < FL_EXPM1_LOW) ? FL_EXPM1_LOW : x; /* NaN kept */
    const double k = (x * FL_INV_LN2 + FL_ROUNDER) - FL_ROUNDER;
    const double hi = x - k * FL_LN2_HI;
    const double lo = k * FL_LN2_LO;
    const double r = hi - lo;
    const double c = (hi - r) - lo;
    const double hfx = 0.5 * r;
    const double hxs = r * hfx;
    const double r1 = 1.0 + hxs * (FL_Q1 + hxs * (FL_Q2 + hxs * (FL_Q3 + hxs * (FL_Q4 + hxs * FL_Q5))));
    const double t = 3.0 - r1 * hfx;
    double e = hxs * ((r1 - t) / (6.0 - r * t));
    const double near = r - (r * e - hxs); /* k = 0: c = 0 */
    e = (r * (e - c) - c) - hxs;
    const double first = 0.5 * (r - e) - 0.5;                  /* k = −1 */
    const double far = (1.0 - (e - r)) * fl_pow2(k) - 1.0; /* k <= −2 */
    const int k0 = k == 0.0, k1 = k == -1.0; /* both compared for every x */
    return k0 ? near : (k1 ? first : far);
}

/* tanh z: elementary.tanh (−e / (e + 2), e = expm1(−2|z|), with the sign of z) */
FL_INLINE double fl_tanh(double z) {
    const double e = fl_expm1(-2.0 * fabs(z));
    return copysign(-e / (e + 2.0), z);
}

#endif
