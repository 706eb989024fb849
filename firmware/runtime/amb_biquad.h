/* amb_biquad: direct-form-1 second-order section, 32-bit data, 64-bit accumulator.
 *
 * The arithmetic contract is documented once, in amb_ctrl.h. This header holds the primitive
 * operations (floor shift, saturation) and the section kernel, as static inline functions so
 * that the controller step compiles to straight-line code: on the Cortex-M4 each tap is one
 * SMLAL into an accumulator pre-loaded with the rounding constant.
 */
#ifndef AMB_BIQUAD_H
#define AMB_BIQUAD_H

#include <stdint.h>

/* Node range of the 32-bit data (every notch section output): [-2^30, 2^30 - 1]. */
#define AMB_NODE_BITS 30
#define AMB_NODE_MAX ((INT32_C(1) << AMB_NODE_BITS) - 1)
#define AMB_NODE_MIN (-(INT32_C(1) << AMB_NODE_BITS))

/* Branch hint for the rare paths (saturation), where the compiler has one. */
#if defined(__GNUC__)
#define AMB_UNLIKELY(x) __builtin_expect(!!(x), 0)
#define AMB_INLINE static inline __attribute__((always_inline))
#else
#define AMB_UNLIKELY(x) (x)
#define AMB_INLINE static inline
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

/* floor(acc / 2^f) saturated to the node range, 2 <= f <= 31. The range test reads the
 * accumulator's high word h only (two's complement bits, taken on uint64: no signed
 * conversion): the result is in range iff acc is in [-2^(AMB_NODE_BITS + f),
 * 2^(AMB_NODE_BITS + f)), i.e. (for AMB_NODE_BITS + f >= 33) iff
 * h + 2^(AMB_NODE_BITS + f - 32) < 2^(AMB_NODE_BITS + f - 31) modulo 2^32. In range, the
 * result is bits f..f+31 of acc, assembled from the two words in 32-bit arithmetic (a floor
 * without shifting a negative value). */
static inline int32_t amb_node_out(int64_t acc, unsigned f)
{
    const uint64_t u = (uint64_t)acc;
    const uint32_t h = (uint32_t)(u >> 32);
    uint32_t r = (h << (32u - f)) + ((uint32_t)u >> f);                 /* in range */
    if (h + (UINT32_C(1) << ((unsigned)AMB_NODE_BITS + f - 32u))
            >= (UINT32_C(1) << ((unsigned)AMB_NODE_BITS + f - 31u))) {
        r = (uint32_t)AMB_NODE_MAX ^ (0u - (h >> 31));                  /* MAX or MIN */
    }
    return amb_s32(r);
}

/* One DF1 section. xh: input history {x[n-1], x[n-2]} (updated here), yh: output history
 * {y[n-1], y[n-2]} (read only: it is the next node's input history, updated by whoever owns
 * that node). Output first, state update after. f: fraction bits of the coefficients. */
static inline int32_t amb_biquad_step(const amb_biquad_coef_t *c, int32_t x, int32_t xh[2],
                                      const int32_t yh[2], unsigned f)
{
    int64_t acc = amb_half(f);
    acc += (int64_t)c->b0 * x;
    acc += (int64_t)c->b1 * xh[0];
    acc += (int64_t)c->b0 * xh[1];
    acc += (int64_t)c->na1 * yh[0];
    acc += (int64_t)c->na2 * yh[1];
    xh[1] = xh[0];
    xh[0] = x;
    return amb_node_out(acc, f);
}

/* Zero n node histories of a cascade. */
void amb_biquad_reset(int32_t (*z)[2], uint32_t n_nodes);

#endif /* AMB_BIQUAD_H */
