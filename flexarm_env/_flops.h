/* The counting build of _kernel.c (flexarm_env/_kernel_count.cpp, built by setup.py as flexarm_env._kernel_count).
 *
 * C++ only: `double` becomes flop_t, a double whose arithmetic operators and math functions count themselves, so
 * that the kernel's own source, unchanged, counts the floating-point operations it executes. The normal build of
 * _kernel.c never sees this file (zero cost there). Counted, in the order of FLEXARM_FLOP_NAMES:
 *
 *   add, sub, mul, div, fma    the arithmetic: the flops (an fma is 2; the kernel has none: -ffp-contract=off)
 *   sqrt, cos, sin, expm1, tanh   calls of the math functions, named, not in the flops
 *   neg, cmp, fabs, copysign, floor   sign flips, comparisons (isfinite and isnan included), and the exact
 *                                     operations on bits or to whole numbers, not in the flops
 *
 * The counting build is compiled without vectorization and calls glibc's scalar math functions: it counts the
 * operations of the source, not the instructions of the vectorized build.
 */
#ifndef FLEXARM_FLOPS_H
#define FLEXARM_FLOPS_H
#ifndef __cplusplus
#error "_flops.h is the counting build's, compiled as C++ (flexarm_env/_kernel_count.cpp)"
#endif
#include <math.h>
#include <stdint.h>

#include <cmath>

enum {
    FLOP_ADD,
    FLOP_SUB,
    FLOP_MUL,
    FLOP_DIV,
    FLOP_FMA,
    FLOP_SQRT,
    FLOP_COS,
    FLOP_SIN,
    FLOP_EXPM1,
    FLOP_TANH,
    FLOP_NEG,
    FLOP_CMP,
    FLOP_FABS,
    FLOP_COPYSIGN,
    FLOP_FLOOR,
    FLOP_KINDS
};
#define FLEXARM_FLOP_NAMES "add,sub,mul,div,fma,sqrt,cos,sin,expm1,tanh,neg,cmp,fabs,copysign,floor"

static int64_t flop_counts[FLOP_KINDS];

/* A double that counts what is done with it; layout-compatible with double (the Batch struct keeps its layout). */
struct flop_t {
    double v;
    flop_t() = default;
    flop_t(double x) : v(x) {}
    explicit operator float() const { return (float)v; }
    friend flop_t operator+(flop_t a, flop_t b) { return flop_counts[FLOP_ADD]++, flop_t(a.v + b.v); }
    friend flop_t operator-(flop_t a, flop_t b) { return flop_counts[FLOP_SUB]++, flop_t(a.v - b.v); }
    friend flop_t operator*(flop_t a, flop_t b) { return flop_counts[FLOP_MUL]++, flop_t(a.v * b.v); }
    friend flop_t operator/(flop_t a, flop_t b) { return flop_counts[FLOP_DIV]++, flop_t(a.v / b.v); }
    friend flop_t operator-(flop_t a) { return flop_counts[FLOP_NEG]++, flop_t(-a.v); }
    friend flop_t operator+(flop_t a) { return a; }
    flop_t &operator+=(flop_t b) { return *this = *this + b; }
    flop_t &operator-=(flop_t b) { return *this = *this - b; }
    flop_t &operator*=(flop_t b) { return *this = *this * b; }
    flop_t &operator/=(flop_t b) { return *this = *this / b; }
    friend bool operator<(flop_t a, flop_t b) { return flop_counts[FLOP_CMP]++, a.v < b.v; }
    friend bool operator>(flop_t a, flop_t b) { return flop_counts[FLOP_CMP]++, a.v > b.v; }
    friend bool operator<=(flop_t a, flop_t b) { return flop_counts[FLOP_CMP]++, a.v <= b.v; }
    friend bool operator>=(flop_t a, flop_t b) { return flop_counts[FLOP_CMP]++, a.v >= b.v; }
    friend bool operator==(flop_t a, flop_t b) { return flop_counts[FLOP_CMP]++, a.v == b.v; }
    friend bool operator!=(flop_t a, flop_t b) { return flop_counts[FLOP_CMP]++, a.v != b.v; }
};
static_assert(sizeof(flop_t) == sizeof(double) && alignof(flop_t) == alignof(double), "flop_t must be a double");

static inline flop_t fma(flop_t a, flop_t b, flop_t c) { return flop_counts[FLOP_FMA]++, flop_t(std::fma(a.v, b.v, c.v)); }
static inline flop_t sqrt(flop_t a) { return flop_counts[FLOP_SQRT]++, flop_t(std::sqrt(a.v)); }
static inline flop_t cos(flop_t a) { return flop_counts[FLOP_COS]++, flop_t(std::cos(a.v)); }
static inline flop_t sin(flop_t a) { return flop_counts[FLOP_SIN]++, flop_t(std::sin(a.v)); }
static inline flop_t expm1(flop_t a) { return flop_counts[FLOP_EXPM1]++, flop_t(std::expm1(a.v)); }
static inline flop_t tanh(flop_t a) { return flop_counts[FLOP_TANH]++, flop_t(std::tanh(a.v)); }
static inline flop_t fabs(flop_t a) { return flop_counts[FLOP_FABS]++, flop_t(std::fabs(a.v)); }
static inline flop_t floor(flop_t a) { return flop_counts[FLOP_FLOOR]++, flop_t(std::floor(a.v)); }
static inline flop_t copysign(flop_t a, flop_t b) {
    return flop_counts[FLOP_COPYSIGN]++, flop_t(std::copysign(a.v, b.v));
}
static inline bool isfinite(flop_t a) { return flop_counts[FLOP_CMP]++, std::isfinite(a.v); }
static inline bool isnan(flop_t a) { return flop_counts[FLOP_CMP]++, std::isnan(a.v); }
/* The beam's calls of glibc's scalar functions (declared with __asm__ names in the normal build). */
static inline flop_t scalar_sin(flop_t a) { return sin(a); }

extern "C" {
/* The counters' names, comma-separated, in the order of flexarm_flop_counts. */
const char *flexarm_flop_names(void) { return FLEXARM_FLOP_NAMES; }
/* Copy the FLOP_KINDS counters into out, and zero them when reset != 0. */
void flexarm_flop_counts(int64_t *out, int64_t reset) {
    for (int k = 0; k < FLOP_KINDS; k++) {
        out[k] = flop_counts[k];
        if (reset) flop_counts[k] = 0;
    }
}
}

#define restrict __restrict__
#define double flop_t
#endif
