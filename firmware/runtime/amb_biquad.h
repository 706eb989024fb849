/* amb_biquad: direct-form-1 second-order section, 32-bit data, 64-bit accumulator.
 *
 * The arithmetic contract is documented once, in amb_ctrl.h. This header holds the two
 * primitive operations (rounding shift and saturation) and the section kernel, as static
 * inline functions so that the controller step compiles to straight-line code.
 */
#ifndef AMB_BIQUAD_H
#define AMB_BIQUAD_H

#include <stdint.h>

#define AMB_INT32_SAT INT32_C(2147483647) /* symmetric saturation: +-(2^31 - 1) */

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

/* Round half away from zero of v / 2^f, 1 <= f <= 62:
 *     rround(v, f) = floor((v + 2^(f-1) - (v < 0)) / 2^f).
 * The floor is an arithmetic right shift where the compiler implements >> of a negative value
 * that way (implementation-defined in C99, never undefined; GCC, Clang, IAR and Arm Compiler
 * document it; detected below by the preprocessor, or forced with -DAMB_ARITHMETIC_SHIFT=0), else it is computed on uint64 with a 2^63
 * bias, which never shifts a negative value. Both give the same result.
 * Requires |v| + 2^(f-1) < 2^63 (guaranteed by the formats chosen in codegen.quantize). */
#ifndef AMB_ARITHMETIC_SHIFT
#if ((-1) >> 1) == -1 && ((-8) >> 2) == -2
#define AMB_ARITHMETIC_SHIFT 1
#else
#define AMB_ARITHMETIC_SHIFT 0
#endif
#endif

static inline int64_t amb_rround(int64_t v, unsigned f)
{
    const int64_t t = v + (INT64_C(1) << (f - 1u)) - (int64_t)(v < 0);
#if AMB_ARITHMETIC_SHIFT
    return t >> f;
#else
    const uint64_t u = (uint64_t)t + UINT64_C(0x8000000000000000);
    return (int64_t)(u >> f) - (INT64_C(1) << (63u - f));
#endif
}

/* Saturate to +-(2^31 - 1). */
static inline int32_t amb_sat32(int64_t v)
{
    if (v > (int64_t)AMB_INT32_SAT) {
        return AMB_INT32_SAT;
    }
    if (v < -(int64_t)AMB_INT32_SAT) {
        return -AMB_INT32_SAT;
    }
    return (int32_t)v;
}

/* One DF1 section. xh: input history {x[n-1], x[n-2]} (updated here), yh: output history
 * {y[n-1], y[n-2]} (read only: it is the next node's input history, updated by whoever owns
 * that node). Output first, state update after. f: fraction bits of the coefficients. */
static inline int32_t amb_biquad_step(const amb_biquad_coef_t *c, int32_t x, int32_t xh[2],
                                      const int32_t yh[2], unsigned f)
{
    int64_t acc = (int64_t)c->b0 * x;
    acc += (int64_t)c->b1 * xh[0];
    acc += (int64_t)c->b0 * xh[1];
    acc += (int64_t)c->na1 * yh[0];
    acc += (int64_t)c->na2 * yh[1];
    xh[1] = xh[0];
    xh[0] = x;
    return amb_sat32(amb_rround(acc, f));
}

/* Zero n node histories of a cascade. */
void amb_biquad_reset(int32_t (*z)[2], uint32_t n_nodes);

#endif /* AMB_BIQUAD_H */
