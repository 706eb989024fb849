/* amb_biquad: direct-form-1 second-order section, 32-bit data, 64-bit accumulator.
 *
 * The arithmetic contract is documented once, in amb_ctrl.h. This header holds the primitive
 * operations (floor shift, saturation) and the section kernel, as static inline functions so
 * that the controller step compiles to straight-line code: on the Cortex-M4 each tap is one
 * SMLAL into an accumulator pre-loaded with the rounding constant.
 */
#ifndef AMB_BIQUAD_H
#define AMB_BIQUAD_H

#ifndef AMB_CTRL_H
#error "include amb_ctrl.h, not amb_biquad.h"
#endif

#include <stdint.h>

/* Branch hint for the rare paths (saturation), where the compiler has one. */
#if defined(__GNUC__)
#define AMB_UNLIKELY(x) __builtin_expect(!!(x), 0)
#define AMB_LIKELY(x) __builtin_expect(!!(x), 1)
#define AMB_INLINE static inline __attribute__((always_inline))
/* AMB_OPAQUE(x): the compiler forgets what it knows of the value of x (a pointer or an int32 in a
 * register; an empty asm with x as operand, no instruction). For a pointer, the loads through
 * it that follow are issued anew instead of being kept live in registers (or spilled to the
 * stack) from an earlier use; for a constant, it stays a multiplier in a register (one SMLAL)
 * instead of being turned into shifts and adds. */
#define AMB_OPAQUE(x) __asm__("" : "+r"(x))
#else
#define AMB_UNLIKELY(x) (x)
#define AMB_LIKELY(x) (x)
#define AMB_INLINE static inline
#define AMB_OPAQUE(x) ((void)0)
#endif

/* Coefficients of one section. b2 is b0 by construction (symmetric notch numerator: b0 is
 * quantized once and used for both taps). The denominator is stored negated,
 * na1 = -a1, na2 = -a2 (scipy's sign: H = (b0 + b1 z^-1 + b0 z^-2) / (1 + a1 z^-1 + a2 z^-2)),
 * so every tap is a multiply-accumulate. */
typedef struct {
    int32_t b0;
    int32_t b1;
    int32_t na1;
    int32_t na2;
} amb_biquad_coef_t;

/* floor(v / 2^f), 1 <= f <= 62. An arithmetic right shift where the compiler implements >> of
 * a negative value that way (implementation-defined in C99, never undefined; GCC, Clang, IAR
 * and Arm Compiler document it; detected below by the preprocessor, or forced with
 * -DAMB_ARITHMETIC_SHIFT=0), else computed on uint64 with a 2^63 bias, which never shifts a
 * negative value. Both give the same result. Rounding (half up) is the caller's pre-load of
 * 2^(f-1) into the accumulator: amb_half(f). */
#ifndef AMB_ARITHMETIC_SHIFT
#if ((-1) >> 1) == -1 && ((-8) >> 2) == -2
#define AMB_ARITHMETIC_SHIFT 1
#else
#define AMB_ARITHMETIC_SHIFT 0
#endif
#endif

static inline int64_t amb_floor_shift(int64_t v, unsigned f)
{
#if AMB_ARITHMETIC_SHIFT
    return v >> f;
#else
    const uint64_t u = (uint64_t)v + UINT64_C(0x8000000000000000);
    return (int64_t)(u >> f) - (INT64_C(1) << (63u - f));
#endif
}

/* The rounding pre-load 2^(f-1): floor((v + 2^(f-1)) / 2^f) is v / 2^f rounded half up. */
static inline int64_t amb_half(unsigned f)
{
    return INT64_C(1) << (f - 1u);
}

/* Saturate to the int32 range [-2^31, 2^31 - 1]. */
static inline int32_t amb_sat32(int64_t v)
{
    if (v > (int64_t)INT32_MAX) {
        return INT32_MAX;
    }
    if (v < (int64_t)INT32_MIN) {
        return INT32_MIN;
    }
    return (int32_t)v;
}

/* uint32 bit pattern -> int32 (two's complement), portably: no implementation-defined
 * conversion; compilers reduce it to nothing. */
static inline int32_t amb_s32(uint32_t u)
{
    return (u <= (uint32_t)INT32_MAX) ? (int32_t)u : -(int32_t)(~u) - 1;
}

/* AMB_SSAT(x, n): the int32 x saturated to [-2^(n-1), 2^(n-1) - 1], n an integer constant
 * expression in 1..31. One SSAT where the compiler offers the ACLE builtin (gcc finds SSAT in
 * the plain C clamp only while the bounds are immediates, not once it has hoisted them into a
 * register because the clamp occurs several times in a function); else the C clamp. */
static inline int32_t amb_ssat_c(int32_t x, unsigned n)
{
    const int32_t hi = (int32_t)((UINT32_C(1) << (n - 1u)) - 1u);
    return (x > hi) ? hi : ((x < -hi - 1) ? -hi - 1 : x);
}
#if defined(__GNUC__) && defined(__ARM_FEATURE_SAT)
#define AMB_SSAT(x, n) ((int32_t)__builtin_arm_ssat((x), (n)))
#else
#define AMB_SSAT(x, n) amb_ssat_c((x), (unsigned)(n))
#endif

#if AMB_NOTCH_SECTIONS > 0
/* A section's node output from its accumulator, f = AMB_NOTCH_FRAC_BITS: the high word h is
 * saturated to [-2^(AMB_NODE_BITS + f - 32), 2^(AMB_NODE_BITS + f - 32) - 1] (one SSAT) and the
 * result is bits f..f+31 of the saturated accumulator, assembled from the two words in 32-bit
 * arithmetic (h 2^(32-f) cannot overflow: |h| <= 2^(AMB_NODE_BITS + f - 32); no shift of a
 * negative value). While floor(acc / 2^f) is in the node range this is floor(acc / 2^f)
 * exactly; beyond it the result lies within 2^(32-f) - 1 of the range's end it crossed, inside
 * the node range ("high-word saturation": three instructions instead of a range test and a
 * select). */
static inline int32_t amb_node_out(int64_t acc)
{
    const uint64_t u = (uint64_t)acc;
    const int32_t h = AMB_SSAT(amb_s32((uint32_t)(u >> 32)),
                               AMB_NODE_BITS + AMB_NOTCH_FRAC_BITS - 31);
    return h * (INT32_C(1) << (32 - AMB_NOTCH_FRAC_BITS))
           + (int32_t)((uint32_t)u >> AMB_NOTCH_FRAC_BITS);
}

/* One DF1 section (coefficients with f = AMB_NOTCH_FRAC_BITS fraction bits). x1, x2: input
 * history x[n-1], x[n-2] (updated here); y1, y2: output history y[n-1], y[n-2] (the next
 * node's input history, updated by whoever owns that node). Output first, state update
 * after. */
static inline int32_t amb_biquad_step(const amb_biquad_coef_t *c, int32_t x, int32_t *x1,
                                      int32_t *x2, int32_t y1, int32_t y2)
{
    int64_t acc = amb_half((unsigned)AMB_NOTCH_FRAC_BITS);
    acc += (int64_t)c->b0 * x;
    acc += (int64_t)c->b1 * *x1;
    acc += (int64_t)c->b0 * *x2;
    acc += (int64_t)c->na1 * y1;
    acc += (int64_t)c->na2 * y2;
    *x2 = *x1;
    *x1 = x;
    return amb_node_out(acc);
}
#endif

/* Zero n node histories of a cascade. */
void amb_biquad_reset(int32_t *z1, int32_t *z2, uint32_t n_nodes);

#endif /* AMB_BIQUAD_H */
